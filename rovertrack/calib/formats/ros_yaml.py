"""ROS ``camera_info`` YAML calibration files, as ``camera_calibration_parsers`` writes them.

::

    image_width: 640
    image_height: 480
    camera_name: narrow_stereo
    camera_matrix:
      rows: 3
      cols: 3
      data: [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0]
    distortion_model: plumb_bob
    distortion_coefficients:
      rows: 1
      cols: 5
      data: [-0.3, 0.1, 0.0, 0.0, -0.02]
    rectification_matrix:
      rows: 3
      cols: 3
      data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    projection_matrix:
      rows: 3
      cols: 4
      data: [466.1, 0.0, 319.5, 0.0, 0.0, 466.1, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]

The distortion models are OpenCV's: ``plumb_bob`` (k1, k2, p1, p2, k3) and
``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5, k6; 12 or 14 coefficients with thin-prism
and tilt terms are accepted too). ``equidistant`` (k1, k2, k3, k4) is OpenCV's fisheye model,
read as a :class:`~rovertrack.calib.fisheye.FisheyeModel`. ``rectification_matrix`` and
``projection_matrix`` describe the rectified image, not the raw camera: they are checked, not
used. A camera_info has no pose, so the model read has the identity pose and no frame, and
writing drops both.
"""

from __future__ import annotations

import contextlib
import json
import re

import numpy as np

from rovertrack import __version__
from rovertrack.calib.base import FloatArray
from rovertrack.calib.fisheye import FisheyeModel
from rovertrack.calib.formats.opencv_yaml import (
    _build,
    _camera_matrix,
    _flow,
    _get,
    _int,
    _load_mapping,
    _matrix,
)
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError

__all__ = ["format_ros_camera_info", "looks_like_ros_camera_info", "parse_ros_camera_info"]

# Coefficient counts each ROS distortion model allows (an empty D means no distortion).
_MODELS = {"plumb_bob": (0, 4, 5), "rational_polynomial": (8, 12, 14), "equidistant": (4,)}
_UNSUPPORTED = {
    "fisheye": "not a ROS name: OpenCV's fisheye model is 'equidistant' in camera_info",
}
_TOP_KEY = re.compile(r"^(camera_matrix|distortion_model)\s*:", re.MULTILINE)
_PLAIN_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


def looks_like_ros_camera_info(text: str) -> bool:
    """True when ``text`` has the top-level ``camera_matrix`` and ``distortion_model`` keys.

    OpenCV FileStorage text (``%YAML:`` header or ``!!opencv-matrix``) is not camera_info.
    """
    if text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text:
        return False
    return {m.group(1) for m in _TOP_KEY.finditer(text)} == {"camera_matrix", "distortion_model"}


def parse_ros_camera_info(text: str, *, source: str) -> PinholeModel | FisheyeModel:
    """Read a pinhole (or, for ``equidistant``, a fisheye) camera from ROS camera_info YAML.

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Name of the file, used in error messages.

    Raises
    ------
    CalibrationError
        For any malformed input or an unsupported distortion model; the message starts with
        ``source`` and names the key or line.

    Examples
    --------
    >>> text = format_ros_camera_info(PinholeModel(
    ...     500.0, 500.0, 319.5, 239.5, distortion=(-0.3, 0.1, 0.0, 0.0, -0.02),
    ...     width=640, height=480))
    >>> parse_ros_camera_info(text, source="cam.yaml").K.tolist()
    [[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]]
    >>> parse_ros_camera_info(text.replace("plumb_bob", "equidistant"), source="cam.yaml")
    Traceback (most recent call last):
    ...
    rovertrack.errors.CalibrationError: cam.yaml: distortion_coefficients.data: equidistant ...
    """
    doc = _load_mapping(text, source=source)
    width = _int(
        _get(doc, ("image_width",), source=source), "image_width", source=source, minimum=1
    )
    height = _int(
        _get(doc, ("image_height",), source=source), "image_height", source=source, minimum=1
    )
    name = doc.get("camera_name")
    if name is not None and not isinstance(name, str | int | float):
        msg = f"{source}: camera_name: expected a name, got {type(name).__name__}"
        raise CalibrationError(msg)
    K = _matrix(
        _get(doc, ("camera_matrix",), source=source),
        "camera_matrix",
        source=source,
        shape=(3, 3),
        tagged=False,
    )
    fx, fy, cx, cy, skew = _camera_matrix(K, "camera_matrix", source=source)
    model_name = _get(doc, ("distortion_model",), source=source)
    if not isinstance(model_name, str):
        msg = f"{source}: distortion_model: expected a model name, got {model_name!r}"
        raise CalibrationError(msg)
    if model_name in _UNSUPPORTED:
        why = _UNSUPPORTED[model_name]
        msg = f"{source}: distortion_model: {model_name!r} is unsupported ({why})"
        raise CalibrationError(msg)
    if model_name not in _MODELS:
        msg = (
            f"{source}: distortion_model: unknown model {model_name!r}"
            " (expected plumb_bob, rational_polynomial or equidistant)"
        )
        raise CalibrationError(msg)
    dist = _matrix(
        _get(doc, ("distortion_coefficients",), source=source),
        "distortion_coefficients",
        source=source,
        tagged=False,
    )
    if dist.size and min(dist.shape) != 1:
        rows, cols = dist.shape
        msg = f"{source}: distortion_coefficients: expected 1xN or Nx1, got {rows}x{cols}"
        raise CalibrationError(msg)
    allowed = _MODELS[model_name]
    if dist.size not in allowed:
        counts = ", ".join(str(n) for n in allowed)
        msg = (
            f"{source}: distortion_coefficients.data: {model_name} takes {counts}"
            f" coefficients, got {dist.size}"
        )
        raise CalibrationError(msg)
    for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
        if key in doc:
            _matrix(doc[key], key, source=source, shape=shape, tagged=False)
    return _build(
        source,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        skew=skew,
        distortion=dist.ravel(),
        width=width,
        height=height,
        fisheye=model_name == "equidistant",
    )


def _block(key: str, m: FloatArray) -> str:
    rows, cols = m.shape
    data = _flow(m).replace("[ ", "[").replace(" ]", "]") if m.size else "[]"
    return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: {data}\n"


def format_ros_camera_info(
    model: PinholeModel | FisheyeModel, *, camera_name: str = "camera"
) -> str:
    """ROS camera_info YAML text of a pinhole model.

    Up to five coefficients are written as ``plumb_bob`` (padded to five), eight as
    ``rational_polynomial``; 12 or 14 (thin prism, tilt) as ``rational_polynomial`` too, with
    all coefficients, or trimmed to eight when the extra ones are zero. The rectification
    matrix is the identity and the projection matrix that of :meth:`PinholeModel.linearized`
    (no invalid pixels), as ROS's monocular calibrator writes (``K`` where there is none).
    A :class:`FisheyeModel` is written as ``equidistant`` (k1..k4).
    The pose and frame are not written (camera_info has none).
    """
    d = model.distortion_coefficients
    if isinstance(model, FisheyeModel):
        name, coeffs = "equidistant", d
    elif d.size <= 5:
        name, coeffs = "plumb_bob", np.pad(d, (0, 5 - d.size))
    elif not np.any(d[8:] != 0.0):
        name, coeffs = "rational_polynomial", d[:8]
    else:
        name, coeffs = "rational_polynomial", d
    P = np.zeros((3, 4))
    P[:, :3] = model.K
    if model.has_distortion:
        # A model without an undistorted view (axis outside the image) keeps K.
        with contextlib.suppress(CalibrationError):
            P[:, :3] = model.linearized().K
    cam_name = camera_name if _PLAIN_NAME.match(camera_name) else json.dumps(camera_name)
    return "".join(
        [
            f"# camera_info written by rovertrack {__version__}\n",
            f"image_width: {model.width}\nimage_height: {model.height}\n",
            f"camera_name: {cam_name}\n",
            _block("camera_matrix", model.K),
            f"distortion_model: {name}\n",
            _block("distortion_coefficients", coeffs.reshape(1, -1)),
            _block("rectification_matrix", np.eye(3)),
            _block("projection_matrix", P),
        ]
    )
