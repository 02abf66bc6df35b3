"""Undo, near the rock, the parallax each re-anchor's own relief left in the answer.

Why. The fine stage (:mod:`rovertrack.tracking.fine`) follows the smooth (quadratic) surface
under its template, while the target is one point of the real surface, a few millimetres off
that smooth surface along the line of sight. Each link of the template chain (an anchor, then
the images matched against it until the next re-anchor) therefore lands where the smooth
surface's point on the anchor's centre ray goes, not where the target goes; the next anchor
is cut there, and the offset stays on the rock. As the line of sight turns during an
approach (64-74 deg on the simulated ones) those offsets grow into pixels. Far away the relief
that causes them is far below what the stereo pair resolves (bench/bench_relief.py: 0.005-0.03
px of disparity beyond 4 m, against a per-pixel scatter of 0.1-0.2 px); near the rock the
same relief is millimetres, which the stereo pair does resolve.

What. :func:`link_offset_sum` measures each anchor's relief from a close image's dense stereo
points around the answer and sums the offsets the links left, to first order:

* for anchor k (camera centre ``C_k``, looking at the answer's point ``X`` along ``u_k``),
  the points within its template's footprint (``half_px`` of its pixels around ``u_k``,
  ``focal_px`` pixels per radian) get a robust quadratic in inverse range over their angular
  offsets (points more than ``other_surface_m`` off it are another surface), and
  ``delta = |X - C_k| - 1 / q(0)`` is how far behind the smooth surface the point lies;
* re-cut where the smooth surface's point goes, the next view's ray (``u_k+1``, from the next
  anchor or the close image) meets the surface, locally a plane of normal ``n`` (of the
  footprint's points), ``delta ((n.u_k) / (n.u_k+1) u_k+1 - u_k)`` from it;
* links seen within 73 deg of grazing (``|n.u| < 0.3``) are left as they are.

The target is then about ``X - sum``; :class:`Tracker`'s runner reports the answer moved by
that sum's image (``rovertrack.tracking.run``) and moves its 3D target there (the hazard
cameras' handoff starts from it), without changing the tracker's own templates.

The runner measures it with SGBM dense stereo (:func:`rovertrack.handoff.stereo.dense_stereo`)
around the answer and moves the answer only by 0.3 px or more (less is within the correction's
own scatter) and for an offset of at most 10 mm on the rock (a chain's relief leaves a few
millimetres; centimetres were measured on another surface). On the benchmark's 11
traverses the last mast image went from 0.69 to 0.50 px (median) and from 9 to 10 of 11 under
1 px (seed07 3.88 -> 2.95 px, seed08 1.37 -> 0.80 px); on 29 simulated traverses (the
benchmark's, the held-out ones and nine more seeds) 7 last images got better and none worse
(seed22, one of the more seeds, 4.88 -> 0.29 px: a 4.6 px move; docs/benchmarks.md). ~35 ms
an image. Pure arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError

__all__ = ["LinkSum", "link_offset_sum"]

# Fewest footprint points for a link to be measured.
_MIN_POINTS = 30
# |n . u| below which a link is too close to grazing to be corrected.
_MIN_COS = 0.3


@dataclass(frozen=True)
class LinkSum:
    """The summed offset (metres, world frame) and how many links were measured."""

    offset: FloatArray
    measured: int
    links: int


def link_offset_sum(
    anchor_centres: ArrayLike,
    focal_px: ArrayLike,
    next_centres: ArrayLike,
    points: ArrayLike,
    X: ArrayLike,
    *,
    half_px: float,
    other_surface_m: float = 0.05,
) -> LinkSum:
    """The offsets the links of a template chain left on the surface, summed (module doc).

    Parameters
    ----------
    anchor_centres : (K, 3) array_like
        Camera centre of each anchor image (world frame, metres), oldest first.
    focal_px : (K,) array_like
        Each anchor camera's pixels per radian around its ray to ``X``.
    next_centres : (K, 3) array_like
        Camera centre of the image each link ended at (the next anchor's, or the close
        image's for the last link).
    points : (N, 3) array_like
        Dense surface points around the answer (world frame), NaN-free.
    X : (3,) array_like
        The answer's own point on the surface.
    half_px : float
        Half size of the anchors' template (the fine template's), pixels.
    other_surface_m : float
        Points this far (in range) from an anchor's quadratic are left out of it.
    """
    C = np.asarray(anchor_centres, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(focal_px, dtype=np.float64).reshape(-1)
    Cn = np.asarray(next_centres, dtype=np.float64).reshape(-1, 3)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    x = np.asarray(X, dtype=np.float64).reshape(3)
    if not (len(C) == len(f) == len(Cn)):
        msg = "anchor_centres, focal_px, next_centres: expected one row each per anchor, "
        msg += f"got {len(C)}, {len(f)}, {len(Cn)}"
        raise ShapeError(msg)
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(x))):
        msg = "points, X: expected finite values"
        raise ShapeError(msg)
    offset = np.zeros(3)
    measured = 0
    for Ck, fk, Cnext in zip(C, f, Cn, strict=True):
        got = _link(Ck, float(fk), Cnext, P, x, float(half_px), float(other_surface_m))
        if got is not None:
            offset += got
            measured += 1
    return LinkSum(offset, measured, len(C))


def _link(
    C: FloatArray,
    focal: float,
    C_next: FloatArray,
    P: FloatArray,
    X: FloatArray,
    half: float,
    other_m: float,
) -> FloatArray | None:
    """One link's offset, or None when it cannot be measured."""
    r = float(np.linalg.norm(X - C))
    if not (r > 0 and math.isfinite(focal) and focal > 0):
        return None
    u = (X - C) / r
    helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    w = P - C
    depth = w @ u
    ahead = depth > 0
    a = np.where(ahead, focal * (w @ e1) / np.where(ahead, depth, 1.0), np.inf)
    b = np.where(ahead, focal * (w @ e2) / np.where(ahead, depth, 1.0), np.inf)
    foot = (np.abs(a) <= half) & (np.abs(b) <= half)
    if int(foot.sum()) < _MIN_POINTS:
        return None
    q = np.stack([a[foot], b[foot]], axis=-1) / max(half, 1.0)
    Q = np.column_stack([np.ones(len(q)), q, q**2, q[:, 0] * q[:, 1]])
    inverse = 1.0 / depth[foot]
    bound = other_m / float(np.mean(depth[foot])) ** 2
    keep = np.ones(len(q), dtype=bool)
    for _ in range(3):
        if int(keep.sum()) < _MIN_POINTS:
            return None
        coef, *_ = np.linalg.lstsq(Q[keep], inverse[keep], rcond=None)
        keep = np.abs(inverse - Q @ coef) < bound
    if int(keep.sum()) < _MIN_POINTS or not coef[0] > 0:
        return None
    delta = r - 1.0 / float(coef[0])
    pts = P[foot][keep] - P[foot][keep].mean(axis=0)
    n = np.linalg.eigh(pts.T @ pts)[1][:, 0]  # the plane's normal: the least spread
    r_next = float(np.linalg.norm(X - C_next))
    if not r_next > 0:
        return None
    u_next = (X - C_next) / r_next
    cu, cn = float(n @ u), float(n @ u_next)
    if min(abs(cu), abs(cn)) < _MIN_COS:
        return None
    return np.asarray(delta * (u_next * cu / cn - u), dtype=np.float64)
