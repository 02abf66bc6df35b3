"""ROS messages to rovertrack values: stamps, grey images, camera models, poses, covariances.

Pure functions on deserialised messages (as ``rosbags`` gives them, ROS 1 or ROS 2 field names
alike); each raises :class:`~rovertrack.errors.DatasetError` with what it expected, and the
caller prefixes the bag, topic and message index. Frames (``docs/conventions.md``): ROS bodies
are FLU (x forward, y left, z up) and worlds ENU (REP 103); rovertrack's rover is FRD and its
world NED-like (x north, y east, z down). Camera optical frames (x right, y down, z forward)
are the same in both. ROS quaternions are ``q_xyzw``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import CalibrationError, DatasetError
from rovertrack.geometry import R_from_q_wxyz, make_T, q_wxyz_from_q_xyzw

__all__ = [
    "R_FLU_FROM_FRD",
    "R_NED_FROM_ENU",
    "camera_model",
    "cov_right_from_ros",
    "cov_ros_from_right",
    "grey_image",
    "pose_T",
    "stamp_ns",
    "transform_T",
    "world_pose",
]

#: Rotation from rovertrack's rover frame (FRD) to a ROS body frame (FLU); its own inverse.
R_FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])
#: Rotation from a ROS world (ENU) to rovertrack's world (x north, y east, z down).
R_NED_FROM_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

# ROS Bayer patterns -> OpenCV's codes (OpenCV names a pattern by its second row's first pair).
_BAYER = {"rggb": "BayerBG", "bggr": "BayerRG", "gbrg": "BayerGR", "grbg": "BayerGB"}
_COLOUR = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "rgb16": 3, "bgr16": 3}


def stamp_ns(msg: Any) -> int:
    """A message's ``header.stamp`` as integer nanoseconds."""
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))


def _field(msg: Any, *names: str) -> Any:
    """The first of ``names`` the message has (ROS 1 CameraInfo says K, ROS 2 k)."""
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    msg_ = f"no field {names[0]!r}"
    raise DatasetError(msg_)


def grey_image(msg: Any, *, compressed: bool) -> NDArray[Any]:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` as a 2-D uint8 / uint16 array.

    mono8, mono16, 8UC1, 16UC1 as they are; bayer_{rggb,bggr,gbrg,grbg}{8,16} demosaicked and
    colour (rgb8, bgr8, rgba8, bgra8, rgb16, bgr16, or a colour PNG / JPEG) converted to grey
    with the BT.601 luma weights (``cv2.cvtColor``), as the format reads colour files.

    Raises
    ------
    DatasetError
        For an unknown encoding, a data size that does not match width, height and step, or a
        compressed image that does not decode.
    """
    import cv2

    if compressed:
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower().replace(" ", ""):
            msg_ = f"format {fmt!r}: compressedDepth images are depth, not camera images"
            raise DatasetError(msg_)
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            msg_ = f"format {fmt!r}: the data ({buf.size} bytes) does not decode as an image"
            raise DatasetError(msg_)
        if img.ndim == 3:
            code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            img = cv2.cvtColor(img, code)
        return np.ascontiguousarray(img)
    enc = str(msg.encoding)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    e = enc.lower()
    dtype: np.dtype[Any]
    if e in ("mono8", "8uc1"):
        dtype, channels = np.dtype(np.uint8), 1
    elif e in ("mono16", "16uc1"):
        dtype, channels = np.dtype(np.uint16), 1
    elif e.startswith("bayer_") and e[6:10] in _BAYER and e[10:] in ("8", "16"):
        dtype, channels = np.dtype(np.uint8 if e[10:] == "8" else np.uint16), 1
    elif e in _COLOUR:
        dtype, channels = np.dtype(np.uint16 if e.endswith("16") else np.uint8), _COLOUR[e]
    else:
        msg_ = (
            f"encoding {enc!r}: expected mono8, mono16, 8UC1, 16UC1, bayer_*8/16, rgb8, bgr8, "
            "rgba8, bgra8, rgb16 or bgr16"
        )
        raise DatasetError(msg_)
    row = w * channels * dtype.itemsize
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if h <= 0 or w <= 0 or step < row or data.size != h * step:
        msg_ = (
            f"{enc} {w}x{h}, step {step}: expected {h} rows of at least {row} bytes "
            f"({h * max(step, row)} bytes), got {data.size} bytes"
        )
        raise DatasetError(msg_)
    rows = data.reshape(h, step)[:, :row]
    wire = dtype.newbyteorder(">" if int(getattr(msg, "is_bigendian", 0)) else "<")
    arr = np.ascontiguousarray(rows).view(wire).astype(dtype)
    arr = arr.reshape(h, w, channels) if channels > 1 else arr.reshape(h, w)
    if e.startswith("bayer_"):
        code = getattr(cv2, f"COLOR_{_BAYER[e[6:10]]}2GRAY")
        return np.ascontiguousarray(cv2.cvtColor(arr, code))
    if channels > 1:
        rgb = e.startswith("rgb")
        code = {
            (3, True): cv2.COLOR_RGB2GRAY, (3, False): cv2.COLOR_BGR2GRAY,
            (4, True): cv2.COLOR_RGBA2GRAY, (4, False): cv2.COLOR_BGRA2GRAY,
        }[(channels, rgb)]  # fmt: skip
        return np.ascontiguousarray(cv2.cvtColor(arr, code))
    return arr


def camera_model(msg: Any, *, frame: str) -> CameraModel:
    """A ``sensor_msgs/CameraInfo`` as a camera model in the camera's own frame ``frame``.

    plumb_bob and rational_polynomial give a :class:`~rovertrack.calib.PinholeModel`,
    equidistant a :class:`~rovertrack.calib.FisheyeModel`. ``K`` is the raw camera's matrix;
    ``R`` and ``P`` (the rectified view) are not used. Binning and a region of interest
    other than the full image are refused (the images would not be the model's pixels).

    Raises
    ------
    DatasetError
        For an unknown distortion model, a wrong number of coefficients, a bad camera matrix,
        binning or an ROI.
    """
    from rovertrack.calib import FisheyeModel, PinholeModel

    w, h = int(msg.width), int(msg.height)
    K = np.asarray(_field(msg, "k", "K"), dtype=np.float64).reshape(-1)
    D = np.asarray(_field(msg, "d", "D"), dtype=np.float64).reshape(-1)
    name = str(msg.distortion_model)
    bx, by = int(getattr(msg, "binning_x", 0)), int(getattr(msg, "binning_y", 0))
    if bx > 1 or by > 1:
        msg_ = f"binning {bx}x{by}: expected none (0 or 1); bin the model, not the import"
        raise DatasetError(msg_)
    roi = getattr(msg, "roi", None)
    if roi is not None and (int(roi.width), int(roi.height)) not in ((0, 0), (w, h)):
        msg_ = f"roi {int(roi.width)}x{int(roi.height)}: expected the full image ({w}x{h})"
        raise DatasetError(msg_)
    if K.size != 9 or K[3] != 0.0 or K[6] != 0.0 or K[7] != 0.0 or K[8] != 1.0:
        msg_ = f"K: expected [fx, s, cx, 0, fy, cy, 0, 0, 1], got {K.tolist()}"
        raise DatasetError(msg_)
    allowed = {"plumb_bob": (0, 4, 5), "rational_polynomial": (8, 12, 14), "equidistant": (4,)}
    if name not in allowed:
        msg_ = f"distortion_model {name!r}: expected plumb_bob, rational_polynomial or equidistant"
        raise DatasetError(msg_)
    if D.size not in allowed[name]:
        counts = ", ".join(map(str, allowed[name]))
        msg_ = f"D: {name} takes {counts} coefficients, got {D.size}"
        raise DatasetError(msg_)
    cls = FisheyeModel if name == "equidistant" else PinholeModel
    try:
        return cls(
            float(K[0]), float(K[4]), float(K[2]), float(K[5]), skew=float(K[1]),
            distortion=D, width=w, height=h, frame=frame,
        )  # fmt: skip
    except CalibrationError as err:
        raise DatasetError(str(err)) from err


def transform_T(tf: Any) -> FloatArray:
    """A ``geometry_msgs/Transform`` (translation, rotation ``q_xyzw``) as a 4x4 transform."""
    t, q = tf.translation, tf.rotation
    return _T(q, np.array([t.x, t.y, t.z], dtype=np.float64))


def pose_T(pose: Any) -> FloatArray:
    """A ``geometry_msgs/Pose`` (position, orientation ``q_xyzw``) as a 4x4 transform."""
    p, q = pose.position, pose.orientation
    return _T(q, np.array([p.x, p.y, p.z], dtype=np.float64))


def _T(q: Any, t: FloatArray) -> FloatArray:
    qv = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    n = float(np.linalg.norm(qv))
    if not np.all(np.isfinite(qv)) or abs(n - 1.0) > 1e-3:
        msg = f"quaternion (x, y, z, w) {qv.tolist()}: expected a unit quaternion"
        raise DatasetError(msg)
    if not np.all(np.isfinite(t)):
        msg = f"translation {t.tolist()}: expected finite numbers"
        raise DatasetError(msg)
    return make_T(R_from_q_wxyz(q_wxyz_from_q_xyzw(qv / n)), t)


def world_pose(T_enu_from_flu: FloatArray) -> FloatArray:
    """``T_world_from_rover`` (NED-like world, FRD rover) of a ROS pose (ENU world, FLU body)."""
    A, B = np.eye(4), np.eye(4)
    A[:3, :3], B[:3, :3] = R_NED_FROM_ENU, R_FLU_FROM_FRD
    out: FloatArray = A @ T_enu_from_flu @ B
    return out


def _cov_map(R_enu_from_frd: FloatArray) -> FloatArray:
    """The 6x6 map from a ROS pose perturbation to the format's right perturbation."""
    M = np.zeros((6, 6))
    M[:3, :3] = M[3:, 3:] = R_enu_from_frd.T
    return M


def cov_right_from_ros(cov_ros: Any, T_enu_from_flu: FloatArray) -> FloatArray:
    """Re-express a ROS pose covariance as the format's right-perturbation covariance.

    A ROS ``PoseWithCovariance`` covariance (row-major 6x6, x, y, z, rot x, rot y, rot z) is
    of errors in the parent (world, ENU) frame, about the pose: ``t_true = t + rho_w`` and
    ``R_true = exp(phi_w) R``. The format's is ``T_true = T exp(delta)`` in the rover frame,
    translation first, which to first order is ``rho_w = R rho`` and ``phi_w = R phi`` with
    ``R = R_enu_from_frd``: so ``cov = M cov_ros M^T`` with ``M = diag(R^T, R^T)``.

    Parameters
    ----------
    cov_ros : 36 numbers
    T_enu_from_flu : (4, 4) ndarray, the ROS pose

    Raises
    ------
    DatasetError
        If there are not 36 finite numbers.
    """
    c = np.asarray(cov_ros, dtype=np.float64).reshape(-1)
    if c.size != 36 or not np.all(np.isfinite(c)):
        msg = f"covariance: expected 36 finite numbers, got {c.size}"
        raise DatasetError(msg)
    M = _cov_map(T_enu_from_flu[:3, :3] @ R_FLU_FROM_FRD)
    out: FloatArray = M @ c.reshape(6, 6) @ M.T
    return 0.5 * (out + out.T)


def cov_ros_from_right(cov: FloatArray, T_world_from_rover: FloatArray) -> FloatArray:
    """The inverse of :func:`cov_right_from_ros`: a ROS covariance (6x6, ENU world frame)."""
    R_enu_from_frd = R_NED_FROM_ENU.T @ T_world_from_rover[:3, :3]
    M = _cov_map(R_enu_from_frd)
    out: FloatArray = M.T @ np.asarray(cov, dtype=np.float64) @ M
    return 0.5 * (out + out.T)
