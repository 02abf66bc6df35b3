"""The geometric handoff: the 3D target projected into a body camera through the kinematics.

It is the baseline of the handoff (the paper: "projecting the target from the mast cameras to
the hazard cameras can theoretically provide accuracy within several pixels"; with a 1 deg /
2 cm error of the logged mast-to-body extrinsic it is off by 10-20 px at 1 m) and the prior of
the image-based handoff: the centre of its search window, whose size comes from the
prediction's covariance (:func:`~rovertrack.pointing.predict_pixel`: target, pose) plus the
extrinsic calibration's uncertainty (:func:`calibration_covariance`), which the kinematic
prediction does not know about.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.geometry import skew
from rovertrack.pointing import Prediction, predict_pixel

__all__ = ["calibration_covariance", "geometric_handoff", "search_half_size"]

#: Default 1-sigma uncertainty of a body camera's logged extrinsic (rotation, translation).
EXTRINSIC_SIGMA_RAD = math.radians(1.0)
EXTRINSIC_SIGMA_M = 0.02


def calibration_covariance(
    model_rover: CameraModel,
    point_rover: ArrayLike,
    *,
    sigma_rad: float = EXTRINSIC_SIGMA_RAD,
    sigma_m: float = EXTRINSIC_SIGMA_M,
) -> FloatArray:
    """Pixel covariance (px^2) of a point from an isotropic error of the camera's extrinsic.

    The camera is moved by a small rotation ``phi`` about its centre ``c`` and a translation
    ``t``, each isotropic with the given standard deviations; a point ``p`` then appears at
    ``p - t - phi x (p - c)`` in the logged frame, so
    ``cov = J (sigma_m^2 I + sigma_rad^2 [p - c]_x [p - c]_x^T) J^T``.

    Parameters
    ----------
    model_rover : CameraModel
        The camera's model in the frame of ``point_rover``.
    point_rover : (3,) array_like, metres
    sigma_rad, sigma_m : float
        Standard deviation of the rotation (rad, per axis) and translation (m, per axis).

    Returns
    -------
    (2, 2) ndarray of float64, px^2
        NaN when the point does not project.

    Examples
    --------
    >>> from rovertrack.calib.cahv import CAHV
    >>> K = np.array([[500.0, 0, 99.5], [0, 500.0, 99.5], [0, 0, 1]])
    >>> cam = CAHV.from_intrinsics(K, np.eye(4), width=200, height=200)
    >>> cov = calibration_covariance(cam, [0.0, 0.0, 1.0], sigma_rad=0.01, sigma_m=0.0)
    >>> np.round(np.sqrt(np.diag(cov)), 3).tolist()  # 500 px/rad * 0.01 rad
    [5.0, 5.0]
    """
    p = np.asarray(point_rover, dtype=np.float64).reshape(3)
    W, H = model_rover.image_size
    o, _ = model_rover.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
    _, J = model_rover.project_jacobian(p)
    S = skew(p - np.asarray(o))
    C = sigma_m**2 * np.eye(3) + sigma_rad**2 * (S @ S.T)
    out: FloatArray = J @ C @ J.T
    return 0.5 * (out + out.T)


def geometric_handoff(
    rig: Rig,
    camera: str,
    target_world: ArrayLike,
    T_world_from_rover: ArrayLike,
    *,
    target_cov: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
    extrinsic_sigma_rad: float = EXTRINSIC_SIGMA_RAD,
    extrinsic_sigma_m: float = EXTRINSIC_SIGMA_M,
) -> Prediction:
    """The target's pixel in a body camera from the kinematics, with its covariance.

    :func:`~rovertrack.pointing.predict_pixel` (target and pose covariances) plus
    :func:`calibration_covariance` for the camera's logged extrinsic.

    Parameters
    ----------
    rig : Rig
        The logged rig (the body camera's model and extrinsic as the rover knows them).
    camera : str
        A body camera of the rig.
    target_world : (3,) array_like, metres
    T_world_from_rover : (4, 4) array_like
        The estimated pose of the rover at the body image.
    target_cov : (3, 3) array_like, optional
        m^2, world frame.
    pose_cov : (6, 6) array_like, optional
        See :func:`~rovertrack.pointing.predict_pixel`.
    extrinsic_sigma_rad, extrinsic_sigma_m : float
        The extrinsic's uncertainty; 0 and 0 give the bare kinematic prediction.

    Returns
    -------
    Prediction
    """
    pred = predict_pixel(
        rig,
        camera,
        target_world,
        T_world_from_rover,
        None,
        pose_cov=pose_cov,
        target_cov=target_cov,
    )
    return with_calibration(pred, rig, camera, target_world, T_world_from_rover,
                            sigma_rad=extrinsic_sigma_rad, sigma_m=extrinsic_sigma_m)  # fmt: skip


def with_calibration(
    pred: Prediction,
    rig: Rig,
    camera: str,
    target_world: ArrayLike,
    T_world_from_rover: ArrayLike,
    *,
    sigma_rad: float = EXTRINSIC_SIGMA_RAD,
    sigma_m: float = EXTRINSIC_SIGMA_M,
) -> Prediction:
    """``pred`` with the extrinsic's :func:`calibration_covariance` added (unchanged if it
    does not project or both sigmas are 0)."""
    if not np.all(np.isfinite(pred.pixel)) or (sigma_rad == 0 and sigma_m == 0):
        return pred
    T = np.asarray(T_world_from_rover, dtype=np.float64)
    X = np.asarray(target_world, dtype=np.float64)
    p_r = T[:3, :3].T @ (X - T[:3, 3])
    model = rig.camera_in(camera)
    cov = calibration_covariance(model, p_r, sigma_rad=sigma_rad, sigma_m=sigma_m)
    if not np.all(np.isfinite(cov)):
        return pred
    return Prediction(pred.status, pred.reason, pred.pixel, pred.cov_px + cov, pred.camera)


def search_half_size(
    pred: Prediction, *, n_sigma: float = 3.0, min_px: float = 8.0, max_px: float = 200.0
) -> tuple[float, float]:
    """Half width and height of the search window of a prior, clamped to ``[min_px, max_px]``.

    Examples
    --------
    >>> p = Prediction("ok", "", np.array([10.0, 20.0]), np.diag([25.0, 1e6]), "cam")
    >>> search_half_size(p)
    (15.0, 200.0)
    """
    hu, hv = pred.search_half_size(n_sigma=n_sigma, min_px=min_px)
    return tuple(  # type: ignore[return-value]
        max_px if not math.isfinite(h) else float(min(max(h, min_px), max_px)) for h in (hu, hv)
    )
