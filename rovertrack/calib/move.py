"""Move a camera model between frames: through a rig's kinematics, a given transform, or into
the camera's own frame.

A model file names the frame its vectors are in (``model.frame``); a traverse wants each rig
camera's model in the camera's **own** frame (C at the origin, A along +z), while flight products
give it in the rover frame at the capture's joint angles. :func:`move_in_rig` re-expresses a model
in another frame of a :class:`~rovertrack.calib.rig.Rig` for given joint angles,
:func:`move_to_own_frame` puts it in its own camera frame and returns that frame's pose (what
the rig's ``frames`` entry of the camera needs), and :func:`parse_transform` reads a transform
typed on a command line (16 numbers, or ``x y z roll pitch yaw``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.cahv import CAHV, JplLinearPart
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.calib.rig import Rig
from rovertrack.errors import CalibrationError, FrameGraphError, ShapeError
from rovertrack.geometry import R_from_rpy, check_T, invert

__all__ = [
    "camera_pose",
    "linear_part",
    "move_in_rig",
    "move_to_own_frame",
    "parse_joint_values",
    "parse_transform",
]

_SPLIT = re.compile(r"[\s,;\[\]]+")


def parse_transform(text: str, *, name: str = "transform") -> FloatArray:
    """A rigid transform from 16 numbers (row-major 4x4) or 6 (``x y z`` m, ``roll pitch yaw`` rad).

    The 6-number form is URDF's: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, then the translation.
    Numbers may be separated by spaces, commas or semicolons, and bracketed.

    Raises
    ------
    CalibrationError
        Naming ``name``, for another count of numbers, a non-number, or a non-rigid matrix.
    """
    parts = [p for p in _SPLIT.split(text.strip()) if p]
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError as err:
        msg = f"{name}: expected numbers, got {text!r}"
        raise CalibrationError(msg) from err
    if values.size == 6:
        T = np.eye(4)
        T[:3, :3] = R_from_rpy(values[3:])
        T[:3, 3] = values[:3]
    elif values.size == 16:
        T = values.reshape(4, 4)
    else:
        msg = (
            f"{name}: expected 16 numbers (a row-major 4x4 matrix) or 6 (x y z in m, "
            f"roll pitch yaw in rad), got {values.size}"
        )
        raise CalibrationError(msg)
    try:
        return np.array(check_T(T, name), dtype=np.float64)
    except ShapeError as err:
        raise CalibrationError(str(err)) from err


def parse_joint_values(items: Iterable[str], *, name: str = "joints") -> dict[str, float]:
    """Joint angles from ``"pan=0.1,tilt=-0.3"`` items (radians), as a name -> value mapping.

    Raises
    ------
    CalibrationError
        For an item that is not ``NAME=NUMBER``, a non-finite value or a joint given twice.
    """
    out: dict[str, float] = {}
    for item in items:
        for part in (p.strip() for p in item.split(",")):
            if not part:
                continue
            key, eq, value = part.partition("=")
            try:
                angle = float(value) if eq and key.strip() else float("nan")
            except ValueError:
                angle = float("nan")
            if not np.isfinite(angle):
                msg = f"{name}: expected NAME=RADIANS (e.g. pan=0.1,tilt=-0.3), got {part!r}"
                raise CalibrationError(msg)
            if key.strip() in out:
                msg = f"{name}: joint {key.strip()!r} given twice"
                raise CalibrationError(msg)
            out[key.strip()] = angle
    return out


def camera_pose(model: CameraModel) -> FloatArray:
    """``T_<model.frame>_from_cam``: the pose of the camera frame the model defines.

    The camera frame is x right, y down, z along the optical axis: for a JPL model, C at the
    origin, A along z and the horizontal direction of H' along x (its linear part's
    :meth:`~rovertrack.calib.cahv.CAHV.intrinsics`); for a pinhole model, its ``T_frame_from_cam``.

    Raises
    ------
    CalibrationError
        For a model without a linear part (or a mirrored one).
    """
    if isinstance(model, PinholeModel):
        return np.array(model.T_frame_from_cam, dtype=np.float64)
    return linear_part(model).intrinsics()[1]


def linear_part(model: CameraModel) -> CAHV:
    """The CAHV model of a JPL model's C, A, H, V (its distortion left out).

    Raises
    ------
    CalibrationError
        For a model that is not of the CAHV family.
    """
    if isinstance(model, CAHV):
        return model
    c = getattr(model, "c", None)
    if not (isinstance(model, JplLinearPart) and isinstance(c, np.ndarray)):
        msg = f"{model.kind} model: no linear part (C, A, H, V) to define its camera frame"
        raise CalibrationError(msg)
    return CAHV(c, model.a, model.h, model.v, width=model.width, height=model.height)


def move_to_own_frame(model: CameraModel, frame: str | None) -> tuple[CameraModel, FloatArray]:
    """The model in its own camera frame (named ``frame``) and that frame's pose.

    Returns
    -------
    model : CameraModel
        C at the origin, A along +z (a pinhole: identity pose).
    T_old_from_cam : (4, 4) ndarray
        The camera frame's pose in the model's former frame (``model.frame``).
    """
    T_old_from_cam = camera_pose(model)
    return model.transformed(invert(T_old_from_cam), frame=frame), T_old_from_cam


def move_in_rig(
    model: CameraModel,
    rig: Rig,
    to_frame: str,
    *,
    from_frame: str | None = None,
    joints: Mapping[str, float] | None = None,
) -> tuple[CameraModel, FloatArray]:
    """Re-express ``model`` in another frame of ``rig``, for the joint angles on the way.

    Parameters
    ----------
    model : CameraModel
    rig : Rig
    to_frame : str
        A frame of ``rig.graph``.
    from_frame : str, optional
        The frame the model is in now (default ``model.frame``).
    joints : mapping of str to float, radians
        Angles of the joints between the two frames.

    Returns
    -------
    model : CameraModel
        The same camera, its ``frame`` named ``to_frame``.
    T_to_from_from : (4, 4) ndarray

    Raises
    ------
    CalibrationError
        For a frame the rig does not have (listing its frames), a model without a named frame
        and no ``from_frame``, or a joint on the path without an angle (naming it).
    """
    source = from_frame if from_frame is not None else model.frame
    frames = list(rig.graph.frames)
    if source is None:
        msg = f"the model names no frame; name the rig frame it is in (--from-frame): {frames}"
        raise CalibrationError(msg)
    if source not in rig.graph:
        what = "from_frame" if from_frame is not None else "the model's frame"
        hint = "" if from_frame is not None else "; name the rig frame it is in (--from-frame)"
        msg = f"{what} {source!r} is not a frame of the rig{hint}; frames: {frames}"
        raise CalibrationError(msg)
    if to_frame not in rig.graph:
        msg = f"to_frame {to_frame!r} is not a frame of the rig; frames: {frames}"
        raise CalibrationError(msg)
    try:
        T = rig.graph.transform(to_frame, source, joints=dict(joints or {}))
    except FrameGraphError as err:
        raise CalibrationError(str(err)) from err
    return model.transformed(T, frame=to_frame), np.asarray(T, dtype=np.float64)
