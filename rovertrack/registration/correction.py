"""Apply a registration to the camera whose cloud it moved: the corrected body camera.

Frames, for the handoff (``docs/conventions.md`` names):

* ``rover``: the rover frame the mast cloud is in (the mast cameras are trusted);
* ``rover'``: the rover frame *as the logged body extrinsic puts it*: the body stereo cloud
  triangulated with the logged ``T_rover_from_body`` (or unprojected through the logged body
  model in the rover frame) lies in ``rover'``; with a perfect extrinsic ``rover' = rover``.

``register(body_cloud, mast_cloud)`` (source = body, target = mast, prior identity) returns
``T_target_from_source = T_rover_from_rover'``. The logged body model is a model in ``rover'``
(numerically, it is the model the rover file calls "rover"), so the corrected model is

    ``model_rover = model_logged.transformed(T_rover_from_rover')``

and the corrected extrinsic ``T_rover_from_body = T_rover_from_rover' @ T_rover'_from_body``,
where ``T_rover'_from_body`` is the logged ``T_rover_from_body``. Projecting the target's
rover-frame point through ``model_rover`` gives its pixel in the body image.

When the clouds were registered the other way round (source = mast, target = body),
``T_target_from_source = T_rover'_from_rover`` and its inverse is applied:
pass ``body_is="target"``.
"""

from __future__ import annotations

from typing import Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ConfigError
from rovertrack.geometry.se3 import check_T, invert
from rovertrack.registration.result import RegistrationResult

__all__ = ["corrected_extrinsic", "corrected_model", "correction"]

M = TypeVar("M", bound=CameraModel)
BodyIs = Literal["source", "target"]


def correction(result: RegistrationResult, *, body_is: BodyIs = "source") -> FloatArray:
    """``T_rover_from_rover'``: the transform that moves the body camera where it belongs.

    Parameters
    ----------
    result : RegistrationResult
        The registration of the body cloud (in ``rover'``) and the mast cloud (in ``rover``).
    body_is : {"source", "target"}
        Which cloud of the registration the body cloud was.

    Returns
    -------
    T_rover_from_roverp : (4, 4) ndarray of float64

    Examples
    --------
    >>> from rovertrack.geometry.se3 import T_from_rotvec_t
    >>> r = RegistrationResult(T_from_rotvec_t([0, 0, 0], [0.05, 0, 0]), 1.0, 0.0, 10,
    ...                        "point_to_plane", "ok")
    >>> (correction(r, body_is="target")[:3, 3] + 0.0).tolist()  # + 0.0: no -0.0
    [-0.05, 0.0, 0.0]
    """
    if body_is not in ("source", "target"):
        msg = f"body_is: expected 'source' or 'target', got {body_is!r}"
        raise ConfigError(msg)
    T = np.array(result.T_target_from_source, dtype=np.float64)
    return T if body_is == "source" else invert(T)


def corrected_model(model: M, result: RegistrationResult, *, body_is: BodyIs = "source") -> M:
    """The body camera model moved by the registration's correction.

    Parameters
    ----------
    model : CameraModel
        The logged body camera model, in ``rover'`` (the frame its cloud was computed in).
    result : RegistrationResult
        As for :func:`correction`. A ``"failed"`` result carries the prior; apply a
        correction only from a result whose status you accept (usually ``"ok"``).
    body_is : {"source", "target"}

    Returns
    -------
    CameraModel
        Of the same type, ``model.transformed(T_rover_from_rover')``, keeping ``model.frame``.
    """
    return model.transformed(correction(result, body_is=body_is), frame=model.frame)


def corrected_extrinsic(
    T_rover_from_body_logged: ArrayLike, result: RegistrationResult, *, body_is: BodyIs = "source"
) -> FloatArray:
    """The corrected ``T_rover_from_body = T_rover_from_rover' @ T_rover'_from_body``.

    Parameters
    ----------
    T_rover_from_body_logged : (4, 4) array_like
        The logged extrinsic, i.e. ``T_rover'_from_body``.
    result : RegistrationResult
    body_is : {"source", "target"}

    Returns
    -------
    T_rover_from_body : (4, 4) ndarray of float64
    """
    T = check_T(T_rover_from_body_logged, "T_rover_from_body_logged")
    return np.asarray(correction(result, body_is=body_is) @ T, dtype=np.float64)
