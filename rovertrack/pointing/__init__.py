"""Pointing: designation (pixel -> 3D), exact mast pointing, prediction with uncertainty.

* :func:`designate` / :func:`designate_from_disparity`: a pixel of the left mast image -> the
  3D target in the rover and world frames with its covariance (epipolar NCC match, sub-pixel
  refinement, triangulation); :func:`with_joint_uncertainty` adds the mast head's pointing
  accuracy to its covariance.
* Without a stereo partner, :mod:`rovertrack.pointing.range_sources` places the pixel on its
  ray at a range from the capture's range map, a terrain mesh or DEM, or a stated range (same
  result type, ``method`` naming the source); :mod:`rovertrack.pointing.one_camera` picks and
  reads the source for a traverse's capture.
* :func:`point_camera`: the pan and tilt that put a 3D point exactly on a pixel of a mast
  camera (closed form through the real camera model); :func:`point_camera_naive` is the
  aim-the-head baseline it replaces.
* :func:`predict_pixel`: where a 3D target appears in any camera, with the 2x2 covariance from
  the pose, target and joint uncertainties, which sizes the tracker's search window.
"""

from rovertrack.pointing.designation import Designation3D, designate, designate_from_disparity
from rovertrack.pointing.exact import PointingResult, PointingSolution, point_camera
from rovertrack.pointing.joints import joint_jacobian, with_joint_uncertainty
from rovertrack.pointing.naive import point_camera_naive
from rovertrack.pointing.prediction import (
    Prediction,
    n_sigma_for_probability,
    predict_pixel,
    probability_within,
)

__all__ = [
    "Designation3D",
    "PointingResult",
    "PointingSolution",
    "Prediction",
    "designate",
    "designate_from_disparity",
    "joint_jacobian",
    "n_sigma_for_probability",
    "point_camera",
    "point_camera_naive",
    "predict_pixel",
    "probability_within",
    "with_joint_uncertainty",
]
