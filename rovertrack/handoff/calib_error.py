"""A view of a traverse whose logged body-camera extrinsic is wrong (injected calibration error).

The simulator renders every image with the true rig; :func:`with_body_extrinsic_error`
returns a :class:`~rovertrack.datasets.Traverse` whose *logged* rig (``tr.rig``, what the
tracker and the handoff read, and ``camera_model(..., which="estimated")``) has every body
camera moved by one rigid error ``T_err`` (the body pairs stay rigid: the mast-to-body
extrinsic is off, not the pair's own calibration), while ``camera_model(..., which="true")``
still gives the models the images were rendered with. Nothing is written: the traverse's
folder is only read.

``T_err`` acts in the rover frame about each camera's centre: the logged camera is the true
one rotated by ``angle_rad`` about ``axis`` (through its centre) and shifted by
``translation_m``.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.datasets import Capture, Traverse

__all__ = ["BodyExtrinsicError", "with_body_extrinsic_error"]


def _rotation(axis: FloatArray, angle: float) -> FloatArray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    R: FloatArray = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)
    return R


class BodyExtrinsicError(Traverse):
    """A traverse whose logged body cameras are off by a rigid error (see the module).

    Attributes
    ----------
    true_traverse : Traverse
        The traverse as opened (true rig).
    T_rover_err : (4, 4) ndarray of float64
        The error applied to the body cameras, in the rover frame about the body pair's
        mean centre: ``model_logged = model_true.transformed(T_rover_err)``.
    """

    def __init__(
        self,
        base: Traverse,
        *,
        angle_rad: float,
        translation_m: ArrayLike,
        axis: ArrayLike = (0.0, 0.0, 1.0),
    ) -> None:
        self.__dict__.update(base.__dict__)
        self._models = {}
        self.true_traverse = base
        body = list(base.rig.body_cameras)
        centres = []
        for name in body:
            m = base.rig.camera_in(name)
            W, H = m.image_size
            o, _ = m.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
            centres.append(np.asarray(o))
        c = np.mean(centres, axis=0) if centres else np.zeros(3)
        R = _rotation(np.asarray(axis, dtype=np.float64), float(angle_rad))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ c + np.asarray(translation_m, dtype=np.float64)
        self.T_rover_err: FloatArray = T
        cams: dict[str, CameraModel] = {}
        for name in body:
            T_rc = base.rig.T_from_camera(name)
            T_cam = np.linalg.inv(T_rc) @ T @ T_rc  # the error in the camera's own frame
            cams[name] = base.rig.cameras[name].transformed(
                T_cam, frame=base.rig.cameras[name].frame
            )
        self.rig = base.rig.with_cameras(cams)

    def camera_model(
        self,
        capture: Capture,
        frame: Literal["rover", "world"] = "rover",
        which: Literal["estimated", "true"] = "estimated",
    ) -> CameraModel:
        """As :meth:`Traverse.camera_model`; ``which="true"`` gives the unperturbed model."""
        if which == "true":
            return self.true_traverse.camera_model(capture, frame, which)
        return super().camera_model(capture, frame, which)

    def __repr__(self) -> str:
        return f"<BodyExtrinsicError of {self.true_traverse!r}>"


def with_body_extrinsic_error(
    traverse: Traverse,
    *,
    angle_deg: float = 1.0,
    translation_m: float = 0.02,
    seed: int | None = None,
    **kw: Any,
) -> BodyExtrinsicError:
    """The traverse with its body cameras' logged extrinsic off by ``angle_deg`` and
    ``translation_m`` (random unit axis and direction from ``seed``; default the rover's z
    axis and its y direction).

    Examples
    --------
    >>> import inspect
    >>> "angle_deg" in inspect.signature(with_body_extrinsic_error).parameters
    True
    """
    if seed is None:
        axis, direction = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    else:
        rng = np.random.default_rng(seed)
        axis = rng.normal(size=3)
        direction = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        direction /= np.linalg.norm(direction)
    return BodyExtrinsicError(
        traverse,
        angle_rad=float(np.radians(angle_deg)),
        translation_m=float(translation_m) * direction,
        axis=axis,
        **kw,
    )
