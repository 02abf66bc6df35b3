"""Stereo geometry: rectification of a camera pair, triangulation, disparity and depth.

Conventions (see ``docs/conventions.md``):

* A rectified pair is two :class:`~rovertrack.calib.cahv.CAHV` models with the same orientation
  and the same camera matrix (one focal length; the principal point at the image centre, or
  off it for tiles and subframes whose optical axis lies outside the delivered images); their
  centres are the original ones, so the baseline lies along the rectified x axis and a 3D point
  has the same row ``v`` in both images.
* Disparity is ``d = u_left - u_right`` in rectified pixels, positive for points in front, as
  OpenCV's ``StereoSGBM.compute(left, right)`` returns it (divided by 16).
* *Depth* is the distance along the rectified optical axis, ``z = f B / d``; *range* is the
  distance along the ray from the left camera centre. Function names say which one they return.
* A pixel without a valid answer gives NaN, never an exception: a rectified pixel that sees
  nothing of the original image, a disparity that is not positive, rays that do not meet.

Modules: :mod:`~.rectify` (:func:`rectify_pair`, :class:`RectifiedPair`), :mod:`~.cache`
(:class:`RectificationCache`), :mod:`~.triangulation` (:func:`triangulate`) and
:mod:`~.disparity` (disparity, depth, points and range).
"""

from rovertrack.calib.stereo.cache import RectificationCache
from rovertrack.calib.stereo.disparity import (
    depth_to_disparity,
    disparity_to_depth,
    disparity_to_points,
    disparity_to_range,
)
from rovertrack.calib.stereo.rectify import RectifiedPair, rectify_pair
from rovertrack.calib.stereo.triangulation import Triangulation, triangulate

__all__ = [
    "RectificationCache",
    "RectifiedPair",
    "Triangulation",
    "depth_to_disparity",
    "disparity_to_depth",
    "disparity_to_points",
    "disparity_to_range",
    "rectify_pair",
    "triangulate",
]
