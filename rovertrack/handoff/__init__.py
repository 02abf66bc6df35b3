"""Handoff: the target handed over from the mast cameras to a body camera (paper, section 4).

In the order a handoff runs them:

* :mod:`~rovertrack.handoff.stereo`: dense stereo of the mast pair (region of interest around
  the target, OpenCV SGBM 3-way with its left border padded, left-right check, speckle filter)
  -> a coloured cloud in the rover frame (:func:`dense_stereo` -> :class:`StereoCloud`); the
  target's disparity from it, refused when its neighbourhood does not share it
  (:mod:`~rovertrack.handoff.disparity`);
* :mod:`~rovertrack.handoff.geometric`: the baseline and prior: the 3D target projected into
  the body camera, with the extrinsic calibration's uncertainty (:func:`geometric_handoff`);
* :mod:`~rovertrack.handoff.reproject`: the cloud rendered into the body camera through its
  exact model (CAHVORE included) with a z-buffer and small-hole filling
  (:func:`render_points` -> :class:`Rendering`: synthetic image and data mask);
* :mod:`~rovertrack.handoff.match`: masked NCC then masked affine Lucas-Kanade of the
  synthetic view against the real image (:func:`match_synthetic` -> :class:`MatchResult`);
* :mod:`~rovertrack.handoff.core`: those stages on arrays (:func:`image_handoff`) and the
  registration alternative (:func:`registration_model`, :mod:`rovertrack.registration`);
* :mod:`~rovertrack.handoff.handoff`: at one stop of a traverse, every method
  (:func:`handoff` -> :class:`HandoffResult`);
* :mod:`~rovertrack.handoff.calib_error`: a traverse view with an injected body-extrinsic
  error (benchmarks and tests); :mod:`~rovertrack.handoff.overlay`: pictures for the CLI.

The tracker starts its body-camera streams with it (:mod:`rovertrack.tracking.handoff_start`).
The traverse-level function is ``rovertrack.handoff.handoff.handoff``; it is not re-exported
here, so that ``rovertrack.handoff.handoff`` stays the module (a function of the same name
would shadow it).
"""

from rovertrack.handoff.calib_error import BodyExtrinsicError, with_body_extrinsic_error
from rovertrack.handoff.core import ImageHandoff, image_handoff, move_points, registration_model
from rovertrack.handoff.disparity import disparity_support
from rovertrack.handoff.geometric import calibration_covariance, geometric_handoff, search_half_size
from rovertrack.handoff.handoff import (
    METHODS,
    HandoffParams,
    HandoffResult,
    scaled_params,
    stereo_for_target,
)
from rovertrack.handoff.match import MatchParams, MatchResult, match_synthetic
from rovertrack.handoff.reproject import Rendering, render_points
from rovertrack.handoff.stereo import (
    StereoCloud,
    StereoParams,
    dense_stereo,
    plane_disparity,
    sgbm_disparity,
)

__all__ = [
    "METHODS",
    "BodyExtrinsicError",
    "HandoffParams",
    "HandoffResult",
    "ImageHandoff",
    "MatchParams",
    "MatchResult",
    "Rendering",
    "StereoCloud",
    "StereoParams",
    "calibration_covariance",
    "dense_stereo",
    "disparity_support",
    "geometric_handoff",
    "image_handoff",
    "match_synthetic",
    "move_points",
    "plane_disparity",
    "registration_model",
    "render_points",
    "scaled_params",
    "search_half_size",
    "sgbm_disparity",
    "stereo_for_target",
    "with_body_extrinsic_error",
]
