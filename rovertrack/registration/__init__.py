"""Registration: the body cameras' terrain cloud aligned with the mast's (Deans et al. 2003).

The paper's suggested improvement of the handoff: instead of (or beside) matching a
reprojected image, register the point clouds of the two stereo pairs and correct the body
camera's extrinsic with the result.

* :mod:`~rovertrack.registration.clouds`: checked clouds (NaN rows dropped), clouds from range
  maps (:func:`points_from_range`), crops; pure numpy.
* :mod:`~rovertrack.registration.register`: :func:`register`: point-to-plane ICP, colored ICP,
  FPFH + RANSAC with ICP refinement, ``"auto"``; returns a :class:`RegistrationResult`.
* :mod:`~rovertrack.registration.result`: :class:`RegistrationResult` (transform, fitness,
  inlier RMSE, status ok / poor / failed and a reason).
* :mod:`~rovertrack.registration.correction`: the corrected body camera model and extrinsic
  (frames spelled out there).

This is the only package that imports Open3D for registration, and only inside functions, so
``import rovertrack.registration`` is cheap.
"""

from rovertrack.registration.clouds import as_cloud, box_mask, points_from_range
from rovertrack.registration.correction import corrected_extrinsic, corrected_model, correction
from rovertrack.registration.register import METHODS, Method, register
from rovertrack.registration.result import (
    REGISTRATION_STATUSES,
    RegistrationResult,
    RegistrationStatus,
)

__all__ = [
    "METHODS",
    "REGISTRATION_STATUSES",
    "Method",
    "RegistrationResult",
    "RegistrationStatus",
    "as_cloud",
    "box_mask",
    "corrected_extrinsic",
    "corrected_model",
    "correction",
    "points_from_range",
    "register",
]
