"""Tracking: the designated target followed from image to image (the paper's section 3).

Stages, in the order the tracker runs them on each new image:

* :mod:`~rovertrack.tracking.pyramid`: the image pyramid with validity masks (saturated,
  masked and non-finite pixels never leak into valid ones), built once per image and shared
  by every stage; :func:`to_level` / :func:`from_level` map pixels between levels.
* :mod:`~rovertrack.tracking.ncc`: the coarse, global search: masked zero-mean NCC of a large
  template at a low pyramid level over the window the prediction's uncertainty gives
  (:func:`ncc_search` -> :class:`NccMatch`).
* :mod:`~rovertrack.tracking.lk`: the refinement: pyramidal affine Lucas-Kanade (inverse
  compositional, gain and bias) of the ORIGINAL template, with the per-level step limit
  (:func:`make_template` once per template, :func:`track_affine` -> :class:`LKResult`).
* :mod:`~rovertrack.tracking.tracker`: :class:`Tracker` runs them per image (prediction ->
  search window -> NCC -> LK with several template sizes -> status), with the template policy;
  :mod:`~rovertrack.tracking.params` holds every tunable parameter (:class:`TrackerParams`).
* :mod:`~rovertrack.tracking.result`: :class:`TrackResult`, one per image: pixel, warp, status
  (tracked / fallback / lost) with a reason, scores and timings.
* :mod:`~rovertrack.tracking.run`: :func:`track_traverse` over a traverse, its stages in order
  (``run_designation``, ``run_approach``, ``run_near``, ``handoff_start``, ``run_body``,
  sharing ``run_state``): designation, predictions from the pose estimate, the 3D check with
  the stereo partner, the body cameras. The results go to disk with :mod:`rovertrack.results`.
* :mod:`~rovertrack.tracking.baselines`: the same interface around NCC with template
  magnification (MER), OpenCV CSRT / KCF / MOSSE / MedianFlow, and ECC-affine.
"""

from rovertrack.tracking.baselines import METHODS, BaselineParams, make_tracker
from rovertrack.tracking.lk import AffineTemplate, LKResult, make_template, track_affine
from rovertrack.tracking.ncc import NccMatch, ncc_map, ncc_search
from rovertrack.tracking.params import TrackerParams, load_params
from rovertrack.tracking.pyramid import build_pyramid, from_level, to_level, valid_mask
from rovertrack.tracking.result import RESULT_COLUMNS, TRACK_STATUSES, TrackResult, TrackStatus
from rovertrack.tracking.run import iter_track_traverse, make_method, track_traverse
from rovertrack.tracking.tracker import Tracker, TrackerLike, search_window

__all__ = [
    "METHODS",
    "RESULT_COLUMNS",
    "TRACK_STATUSES",
    "AffineTemplate",
    "BaselineParams",
    "LKResult",
    "NccMatch",
    "TrackResult",
    "TrackStatus",
    "Tracker",
    "TrackerLike",
    "TrackerParams",
    "build_pyramid",
    "from_level",
    "iter_track_traverse",
    "load_params",
    "make_method",
    "make_template",
    "make_tracker",
    "ncc_map",
    "ncc_search",
    "search_window",
    "to_level",
    "track_affine",
    "track_traverse",
    "valid_mask",
]
