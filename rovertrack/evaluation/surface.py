"""Where an answer lands on the target's TRUE surface: offsets in metres, not pixels.

Truth-side code (like the rest of :mod:`rovertrack.evaluation`): it reads a simulated or
surveyed traverse's range maps (``Traverse.depth``: the range along each pixel's ray, NaN = no
hit) and true models, which the tracking never reads. :func:`surface_offset` measures an
answer against a known 3D target; :func:`image_surface_offset_mm` is the per-image figure of
``frames.csv`` (``surface_offset_mm``). A pixel's surface point is where its ray meets the
plane of the four pixel centres' points around it: exact on a plane, where interpolating the
ranges is not.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray

__all__ = ["SurfaceOffset", "image_surface_offset_mm", "surface_offset"]

# Pixels either side of the target whose surface points give its normal.
_NORMAL_STEP_PX = 3.0
# Four neighbouring ranges spread over more than this fraction: a depth edge, no surface point.
_EDGE_SPREAD = 0.02


def _surface_point(model: CameraModel, depth: NDArray[np.float64], uv: ArrayLike) -> FloatArray:
    """The true surface point seen at pixel ``uv``: where its ray meets the plane of the four
    pixel centres' points around it (exact on a plane, where interpolating the ranges is
    not); NaN off the image, on no surface, or across a depth edge (``_EDGE_SPREAD``)."""
    u, v = (float(x) for x in np.asarray(uv, dtype=np.float64).reshape(2))
    if not (math.isfinite(u) and math.isfinite(v)):
        return np.full(3, np.nan)
    c0, r0 = math.floor(u), math.floor(v)
    if not (0 <= c0 < depth.shape[1] - 1 and 0 <= r0 < depth.shape[0] - 1):
        return np.full(3, np.nan)
    q = depth[r0 : r0 + 2, c0 : c0 + 2]
    if not np.all(np.isfinite(q)) or float(np.ptp(q)) > _EDGE_SPREAD * float(q.min()):
        return np.full(3, np.nan)
    corners = np.array([[c0, r0], [c0 + 1, r0], [c0, r0 + 1], [c0 + 1, r0 + 1]], float)
    o4, d4 = model.unproject(corners)
    P = o4 + q.reshape(4, 1) * d4
    n = np.cross(P[3] - P[0], P[2] - P[1])
    o, d = model.unproject(np.array([[u, v]]))
    t = float((P.mean(axis=0) - o[0]) @ n) / float(d[0] @ n)
    return np.asarray(o[0] + t * d[0], dtype=np.float64)


class SurfaceOffset(NamedTuple):
    """Where an answer lands on the true surface, against the target (:func:`surface_offset`)."""

    offset_m: float  # distance from the target to the surface point seen at the answer
    incidence_cos: float  # |cos| of the angle between the target's view ray and its normal


def surface_offset(
    model: CameraModel, range_map: NDArray[np.floating[Any]], pixel: ArrayLike, target: ArrayLike
) -> SurfaceOffset:
    """How far on the true surface an answer is from the target, and how obliquely it is seen.

    An error of ``e`` px at range ``r`` is a surface offset of about ``e r / (f cos)``: a target
    on a surface seen obliquely (small ``incidence_cos``) far away is pinned down on the surface
    much less precisely than its pixel error suggests, and the same surface offset seen head-on
    from close is a larger pixel error. This measures the offset (e.g. what an arm placing an
    instrument at the answer would miss by).

    Parameters
    ----------
    model : CameraModel
        The capture's TRUE model, in the frame of ``target``.
    range_map : (H, W) ndarray
        The true range along each pixel's ray (metres, NaN = no hit), e.g. a simulated
        capture's :meth:`~rovertrack.datasets.Traverse.depth`.
    pixel : (2,) array_like
        The answer ``(u, v)``.
    target : (3,) array_like
        The true target point.

    Returns
    -------
    SurfaceOffset
        The surface point of a pixel is where its ray meets the plane of the four pixel
        centres' points around it. NaN fields where the answer (or the target's
        neighbourhood) is off the image, on no surface, or where the four ranges spread by
        more than 2 % (a depth edge, or a surface seen at grazing incidence).
    """
    depth = np.asarray(range_map, dtype=np.float64)
    X = np.asarray(target, dtype=np.float64).reshape(3)

    px = np.asarray(pixel, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(px)):
        return SurfaceOffset(math.nan, math.nan)
    offset = float(np.linalg.norm(_surface_point(model, depth, px) - X))
    q = np.asarray(model.project(X[None]), dtype=np.float64)[0]
    h = _NORMAL_STEP_PX
    step_u, step_v = np.array([h, 0.0]), np.array([0.0, h])
    du = _surface_point(model, depth, q + step_u) - _surface_point(model, depth, q - step_u)
    dv = _surface_point(model, depth, q + step_v) - _surface_point(model, depth, q - step_v)
    n = np.cross(du, dv)
    o, _ = model.unproject(q[None])
    ray = X - o[0]
    cos = float(abs(n @ ray) / (np.linalg.norm(n) * np.linalg.norm(ray)))
    return SurfaceOffset(offset, cos)


def _answer_point(model: CameraModel, depth: NDArray[np.float64], uv: FloatArray) -> FloatArray:
    """The true surface point an answer lands on: :func:`_surface_point`, or across a depth
    edge (an answer on a rock's silhouette, or past it on the ground behind) the point of the
    nearest pixel centre, what that pixel really saw; NaN off the image or on no surface."""
    p = _surface_point(model, depth, uv)
    if np.all(np.isfinite(p)):
        return p
    c, r = (round(float(x)) for x in uv)
    if not (0 <= c < depth.shape[1] and 0 <= r < depth.shape[0]):
        return np.full(3, np.nan)
    o, d = model.unproject(np.array([[float(c), float(r)]]))
    return np.asarray(o[0] + float(depth[r, c]) * d[0], dtype=np.float64)


def image_surface_offset_mm(traverse: Any, capture: Any, pixel: ArrayLike) -> float:
    """The answer's offset on the target's TRUE surface in one image, millimetres.

    The answer's pixel is cast onto the true surface of the capture's range map
    (``Traverse.depth``, truth-side data that only the metrics read) with the capture's true
    model (``camera_model(capture, "rover", "true")``), and compared with the surface point
    seen at the true target pixel the same way (``target_u``, ``target_v``): both points
    come through the same model and range map, so an error of the model or of the pose
    cancels; where the true pixel sits on a depth edge the true target itself
    (``Traverse.target_world`` moved by the capture's true pose) stands in for it. This is
    what an instrument placed at the answer would miss the target by, whatever the range and
    incidence (:func:`surface_offset` explains the link with pixels).

    Parameters
    ----------
    traverse : rovertrack.datasets.Traverse
        Its ``depth``, ``camera_model`` and ``target_world``.
    capture : rovertrack.datasets.Capture
        The answered image (``target_pixel_true``, ``target_visibility``,
        ``T_world_from_rover_true``).
    pixel : (2,) array_like of float64
        The answer ``(u, v)``, pixels.

    Returns
    -------
    float
        NaN when it is unknown: no range map, the target not ``visible``, the answer NaN,
        off the image or on no surface.
    """
    truth_px = capture.target_pixel_true
    px = np.asarray(pixel, dtype=np.float64).reshape(2)
    if capture.target_visibility != "visible" or truth_px is None or not np.all(np.isfinite(px)):
        return math.nan
    range_map = traverse.depth(capture)
    if range_map is None:
        return math.nan
    depth = np.asarray(range_map, dtype=np.float64)
    model = traverse.camera_model(capture, "rover", "true")
    target = _surface_point(model, depth, np.asarray(truth_px, dtype=np.float64))
    T_true = capture.T_world_from_rover_true
    if not np.all(np.isfinite(target)) and traverse.target_world is not None and T_true is not None:
        X = np.append(np.asarray(traverse.target_world, dtype=np.float64).reshape(3), 1.0)
        target = np.linalg.solve(np.asarray(T_true, dtype=np.float64), X)[:3]
    return 1e3 * float(np.linalg.norm(_answer_point(model, depth, px) - target))
