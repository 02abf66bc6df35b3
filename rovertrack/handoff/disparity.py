"""A disparity map's value at a target: a robust local plane, and whether its neighbourhood
agrees with it.

:func:`plane_disparity` gives the sub-pixel disparity of a target from the disparities of the
surface under it; :func:`disparity_support` says how much of its neighbourhood shares it.
SGBM spreads a near surface's disparities over the far surface beside it (edge fattening) in
patches that pass its own left-right check; a target placed by one lands its template's
texture pixels off in the synthetic view of the handoff (one Middlebury target 9 px off,
reported ok before the check). Pure array code on (H, W) maps, NaN = no disparity.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray

__all__ = ["MIN_DISPARITY_SUPPORT", "disparity_support", "plane_disparity"]

#: Least :func:`disparity_support` of a target's disparity (the Middlebury motorcycle: the
#: fattened target 0.70, every other target drawn over the image 0.84 or more).
MIN_DISPARITY_SUPPORT = 0.8


def _disc(
    D: NDArray[np.float64], c: FloatArray, radius_px: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The disparities of the box around ``c`` and their offsets (du, dv) from it."""
    h, w = D.shape
    rad = math.ceil(radius_px)
    if not np.all(np.isfinite(c)):
        return None
    a0, a1 = max(int(c[1]) - rad, 0), min(int(c[1]) + rad + 2, h)
    b0, b1 = max(int(c[0]) - rad, 0), min(int(c[0]) + rad + 2, w)
    if a0 >= a1 or b0 >= b1:
        return None
    vv, uu = np.mgrid[a0:a1, b0:b1]
    return D[a0:a1, b0:b1], uu - c[0], vv - c[1]


def _seed(patch: NDArray[np.float64], r2: NDArray[np.float64]) -> float:
    """The target's own disparity: the median of the valid ones within 1.5 px (NaN: none)."""
    near = np.isfinite(patch) & (r2 <= 2.0)
    return float(np.median(patch[near])) if near.any() else math.nan


def disparity_support(
    disparity: NDArray[Any], centre: ArrayLike, *, radius_px: float = 6.0, jump_px: float = 2.0
) -> float:
    """How much of its neighbourhood shares a target's disparity: the fraction of the valid
    disparities within ``radius_px`` of ``centre`` that lie within ``jump_px`` of the
    target's own (the median of those within 1.5 px, as :func:`plane_disparity` seeds).

    A target on a surface has nearly all of them (a depth edge crossing the disc takes a
    part); a patch of wrong disparities that SGBM spread over it from a nearer surface beside
    it (edge fattening) shares its value with only part of the disc. NaN without a valid
    disparity within 1.5 px.

    Examples
    --------
    >>> d = np.full((30, 30), 10.0)
    >>> disparity_support(d, (15.0, 15.0))
    1.0
    >>> d[:17, :] = 18.0  # the target's rows fattened by a nearer surface above it
    >>> round(disparity_support(d, (15.0, 15.0)), 2)
    0.65
    """
    got = _disc(np.asarray(disparity, dtype=np.float64), np.asarray(centre, np.float64), radius_px)
    if got is None:
        return math.nan
    patch, du, dv = got
    r2 = du * du + dv * dv
    seed = _seed(patch, r2)
    if not math.isfinite(seed):
        return math.nan
    inside = np.isfinite(patch) & (r2 <= radius_px * radius_px)
    agree = inside & (np.abs(np.where(inside, patch, seed) - seed) <= jump_px)
    return float(agree.sum()) / float(inside.sum())


def plane_disparity(
    disparity: NDArray[Any],
    centre: ArrayLike,
    *,
    radius_px: float = 12.0,
    min_count: int = 10,
    jump_px: float = 2.0,
) -> float:
    """A disparity map's value at a sub-pixel position from a robust local plane.

    The disparities within ``radius_px`` of ``centre`` = ``(u, v)`` that belong to the surface
    under it (within ``jump_px`` of the median of the 3x3 pixels around it, then within
    ``jump_px / 2`` of a first plane: a depth edge next to the target is left out) are fitted
    by ``d = a + b du + c dv`` (least squares); ``a`` is returned.

    Returns
    -------
    float
        NaN when fewer than ``min_count`` disparities are left (or none around the centre).

    Examples
    --------
    >>> v, u = np.mgrid[0:40, 0:50]
    >>> d = 10.0 + 0.1 * u + 0.2 * v
    >>> d[:, 25:] += 20.0  # a nearer surface right of the target
    >>> round(plane_disparity(d, (20.5, 10.0)), 6)
    14.05
    """
    c = np.asarray(centre, dtype=np.float64).reshape(2)
    got = _disc(np.asarray(disparity, dtype=np.float64), c, radius_px)
    if got is None:
        return math.nan
    patch, du, dv = got
    r2 = du * du + dv * dv
    seed = _seed(patch, r2)
    if not math.isfinite(seed):
        return math.nan
    ok = np.isfinite(patch) & (r2 <= radius_px * radius_px)
    ok &= np.abs(np.where(ok, patch, seed) - seed) <= jump_px
    coef = np.array([seed, 0.0, 0.0])
    for tol in (None, 0.5 * jump_px):
        if tol is not None:
            pred = coef[0] + coef[1] * du + coef[2] * dv
            ok &= np.abs(np.where(ok, patch, pred) - pred) <= tol
        n = int(ok.sum())
        if n < min_count:
            return math.nan
        A = np.stack([np.ones(n), du[ok], dv[ok]], axis=1)
        coef, *_ = np.linalg.lstsq(A, patch[ok], rcond=None)
    return float(coef[0])
