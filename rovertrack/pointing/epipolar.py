"""Epipolar matching of one designated pixel between the images of a rectified stereo pair.

The machinery behind :func:`~rovertrack.pointing.designate` (steps 2-5 of
:mod:`rovertrack.pointing.designation`) and :func:`~rovertrack.pointing.designate_from_disparity`:

* :func:`rectified_pixel` and :func:`disparity_range`: the designated pixel in the rectified
  left image, and the disparities of a range interval along its ray;
* :func:`match_along_row`: a template centred exactly on that rectified pixel and a band of
  the same rows of the right image, both resampled from the ORIGINAL images through the
  rectified rays (the remap of :meth:`RectifiedPair.remap_tables`, computed only for these
  pixels), scored by ``cv2.matchTemplate`` (``TM_CCOEFF_NORMED``) at every disparity, the
  peak checked (score, range end, a second peak) and refined to sub-pixel precision (a
  parabola through the scores, then optionally a 1-D Lucas-Kanade fit with gain and bias);
* :func:`sample_disparity`: the disparity of a dense map at a sub-pixel position;
* :func:`right_pixel`: a rectified right pixel and its disparity -> the pixel of the original
  right image (its ray at the depth of the disparity, projected by the original model).

Failures of normal operation are :class:`RowMatch` values with a reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.stereo import RectifiedPair

__all__ = [
    "RowMatch",
    "Subpixel",
    "disparity_range",
    "match_along_row",
    "rect_to_original",
    "rectified_pixel",
    "right_pixel",
    "sample_disparity",
]

Subpixel = Literal["parabola", "lk"]

# Rectified rays are evaluated this far away (metres) to sample the images, as the remap tables
# of RectifiedPair do for a nominal range of infinity.
_FAR_M = 1e7
# Disparities searched beyond those of [min_range_m, max_range_m], px (room for the parabola).
_PAD_PX = 2
# A template whose standard deviation is below this (image units, relative to its mean
# magnitude) has no texture to match.
_MIN_TEXTURE = 1e-6
# Lucas-Kanade: most iterations, convergence step (px), farthest move from the parabola (px).
_LK_ITERATIONS = 10
_LK_TOL_PX = 1e-3
_LK_MAX_MOVE_PX = 1.0


@dataclass(frozen=True, eq=False)
class RowMatch:
    """The match of a designated pixel along its rectified row.

    Attributes
    ----------
    reason : str
        ``""`` when matched; else ``"no_match"``, ``"low_score"``, ``"outside_image"`` or
        ``"ambiguous"`` (see :class:`~rovertrack.pointing.Designation3D`).
    pixel_right : (2,) ndarray of float64
        The match in the ORIGINAL right image; NaN on failure.
    score : float
        NCC peak; NaN when no score was computed.
    """

    reason: str
    pixel_right: FloatArray
    score: float

    @property
    def ok(self) -> bool:
        """True when a match was found."""
        return not self.reason


def _no_match(reason: str, score: float = math.nan) -> RowMatch:
    return RowMatch(reason=reason, pixel_right=np.full(2, np.nan), score=float(score))


# --------------------------------------------------------------------------- geometry
def rectified_pixel(pair: RectifiedPair, original: CameraModel, pixel: FloatArray) -> FloatArray:
    """Rectified left pixel of an original left pixel (its ray, far away)."""
    o, d = original.unproject(pixel)
    return np.asarray(pair.left.project(o + _FAR_M * d), dtype=np.float64)


def rect_to_original(
    rect: CameraModel, original: CameraModel, px: FloatArray
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Original pixel coordinates of rectified pixels ``px`` (..., 2) as two float32 maps.

    Each rectified pixel's ray, far away, projected by the ``original`` model.
    """
    o, d = rect.unproject(px)
    uv = original.project(o + _FAR_M * d)
    return uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)


def _inside(
    map_x: NDArray[np.float32], map_y: NDArray[np.float32], model: CameraModel
) -> NDArray[np.bool_]:
    with np.errstate(invalid="ignore"):
        return np.asarray(
            (map_x >= 0) & (map_x <= model.width - 1) & (map_y >= 0) & (map_y <= model.height - 1),
            dtype=np.bool_,
        )


def _depth_point(pair: RectifiedPair, rect_right_px: FloatArray, disparity: float) -> FloatArray:
    """Point on the rectified right ray of ``rect_right_px`` at the depth of ``disparity``."""
    z = pair.focal_px * pair.baseline_m / disparity
    o, d = pair.right.unproject(rect_right_px)
    R = pair.T_frame_from_rect[:3, :3]
    dz = float((R.T @ d)[2])
    return np.asarray(o + (z / dz) * d, dtype=np.float64)


def right_pixel(
    pair: RectifiedPair, right: CameraModel, rect_right_px: FloatArray, disparity: float
) -> FloatArray:
    """Pixel of the original ``right`` image seeing the rectified right pixel at ``disparity``.

    The rectified right ray of ``rect_right_px`` (2,) at the depth of ``disparity`` (px) is
    projected by ``right``, the original model in the pair's frame.
    """
    X = _depth_point(pair, rect_right_px, disparity)
    return np.asarray(right.project(X), dtype=np.float64)


def disparity_range(
    pair: RectifiedPair, original: CameraModel, pixel: FloatArray, lo_m: float, hi_m: float
) -> tuple[float, float]:
    """Disparities (px) of the points at ranges ``hi_m`` and ``lo_m`` along the pixel's ray."""
    _, d = original.unproject(pixel)
    R = pair.T_frame_from_rect[:3, :3]
    dz = float((R.T @ d)[2])
    if not dz > 0:
        return (math.nan, math.nan)
    fb = pair.focal_px * pair.baseline_m
    return (fb / (hi_m * dz) if np.isfinite(hi_m) else 0.0, fb / (lo_m * dz))


def sample_disparity(disparity_map: FloatArray, u: float, v: float) -> float:
    """Bilinear disparity at (u, v) when the 4 neighbours are valid, else the nearest one."""
    h, w = disparity_map.shape
    if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
        return math.nan
    uc, vc = min(max(u, 0.0), w - 1.0), min(max(v, 0.0), h - 1.0)
    u0 = min(math.floor(uc), max(w - 2, 0))
    v0 = min(math.floor(vc), max(h - 2, 0))
    u1, v1 = min(u0 + 1, w - 1), min(v0 + 1, h - 1)
    quad = disparity_map[[v0, v0, v1, v1], [u0, u1, u0, u1]]
    with np.errstate(invalid="ignore"):
        good = np.isfinite(quad) & (quad > 0)
    if np.all(good):
        fu, fv = uc - u0, vc - v0
        top = quad[0] * (1 - fu) + quad[1] * fu
        bottom = quad[2] * (1 - fu) + quad[3] * fu
        return float(top * (1 - fv) + bottom * fv)
    d = float(disparity_map[round(vc), round(uc)])
    return d if np.isfinite(d) and d > 0 else math.nan


# --------------------------------------------------------------------------- matching
def _remap(img: NDArray[np.float32], mx: NDArray[np.float32], my: NDArray[np.float32]) -> Any:
    import cv2

    return cv2.remap(img, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def _lk_refine(
    pair: RectifiedPair,
    right: CameraModel,
    right_image: NDArray[np.float32],
    template: NDArray[np.float32],
    u0: float,
    v: float,
    k: int,
) -> float | None:
    """1-D Lucas-Kanade: the rectified ``u`` of the right patch best fitting ``a T + b``.

    Gauss-Newton on ``sum (P(u) - a T - b)^2`` over ``(u, a, b)``, ``P(u)`` resampled from the
    original right image at each step, its derivative by central differences (+-0.5 px).
    Returns None when the fit leaves the image, diverges or moves more than 1 px.
    """
    offs = np.arange(-k, k + 1, dtype=np.float64)
    du, dv = np.meshgrid(offs, offs)
    tpl = template.astype(np.float64).ravel()
    u = u0
    for _ in range(_LK_ITERATIONS):
        patches = []
        for s in (0.0, -0.5, 0.5):
            px = np.stack([u + s + du, v + dv], axis=-1)
            mx, my = rect_to_original(pair.right, right, px)
            if not np.all(_inside(mx, my, right)):
                return None
            patches.append(np.asarray(_remap(right_image, mx, my), dtype=np.float64).ravel())
        P, Pm, Pp = patches
        G = Pp - Pm
        A = np.column_stack([G, -tpl, -np.ones_like(tpl)])
        sol, *_ = np.linalg.lstsq(A, -P, rcond=None)
        step = float(sol[0])
        if not np.isfinite(step):
            return None
        u += step
        if abs(u - u0) > _LK_MAX_MOVE_PX:
            return None
        if abs(step) < _LK_TOL_PX:
            break
    return u


def match_along_row(
    pair: RectifiedPair,
    left: CameraModel,
    right: CameraModel,
    left_image: NDArray[np.float32],
    right_image: NDArray[np.float32],
    pixel: FloatArray,
    *,
    template_half_px: int,
    min_range_m: float,
    max_range_m: float,
    min_score: float,
    ambiguity_margin: float,
    subpixel: Subpixel,
) -> RowMatch:
    """Match an original left pixel along its rectified row into the original right image.

    Parameters
    ----------
    pair : RectifiedPair
        ``rectify_pair(left, right)``.
    left, right : CameraModel
        The original models.
    left_image, right_image : (H, W) ndarray of float32
        The original images, of their models' sizes, finite (checked by the caller).
    pixel : (2,) ndarray of float64
        The designated ``(u, v)``, inside the left image.
    template_half_px, min_range_m, max_range_m, min_score, ambiguity_margin, subpixel
        As for :func:`~rovertrack.pointing.designate` (checked by the caller).

    Returns
    -------
    RowMatch
        The original right pixel and the NCC peak, or a failure reason.
    """
    import cv2

    k = int(template_half_px)

    # The designated pixel in the rectified left image, and the disparities to search.
    ur, vr = rectified_pixel(pair, left, pixel)
    d_lo, d_hi = disparity_range(pair, left, pixel, min_range_m, max_range_m)
    if not (np.isfinite(ur) and np.isfinite(vr) and np.isfinite(d_lo) and np.isfinite(d_hi)):
        return _no_match("no_match")
    # Candidates more than an image width left of the rectified image see nothing of it.
    d_lo = max(d_lo - _PAD_PX, 0.0)
    d_hi = min(d_hi + _PAD_PX, ur + pair.left.width)
    if not d_hi > d_lo:
        return _no_match("outside_image")

    # Template centred exactly on (ur, vr), resampled from the original left image.
    offs = np.arange(-k, k + 1, dtype=np.float64)
    du, dv = np.meshgrid(offs, offs)
    mx, my = rect_to_original(pair.left, left, np.stack([ur + du, vr + dv], axis=-1))
    if not np.all(_inside(mx, my, left)):
        return _no_match("outside_image")
    template = np.asarray(_remap(left_image, mx, my), dtype=np.float32)
    spread = float(template.std())
    if not spread > _MIN_TEXTURE * max(float(np.abs(template).mean()), 1e-12):
        return _no_match("no_match")

    # Band of the right image: candidate centres u_c(j) = ur - d_hi + j, j = 0 .. n - 1.
    n = math.floor(d_hi - d_lo) + 1
    u_first = ur - d_hi
    cols = u_first - k + np.arange(n + 2 * k, dtype=np.float64)
    cu, cv = np.meshgrid(cols, vr + offs)
    bx, by = rect_to_original(pair.right, right, np.stack([cu, cv], axis=-1))
    col_ok = np.all(_inside(bx, by, right), axis=0)
    if not np.any(col_ok):
        return _no_match("outside_image")
    band = np.asarray(_remap(right_image, bx, by), dtype=np.float32)
    scores = cv2.matchTemplate(band, template, cv2.TM_CCOEFF_NORMED)[0].astype(np.float64)
    # A candidate is valid when all 2k+1 columns of its window see the right image.
    csum = np.concatenate([[0], np.cumsum(~col_ok)])
    valid = (csum[2 * k + 1 :] - csum[:n]) == 0
    valid &= np.isfinite(scores)
    if not np.any(valid):
        return _no_match("outside_image")
    s = np.where(valid, scores, -np.inf)
    j = int(np.argmax(s))
    best = float(s[j])
    if j == 0 or j == n - 1:
        return _no_match("no_match", best)
    if not (valid[j - 1] and valid[j + 1]):
        return _no_match("outside_image", best)
    if best < min_score:
        return _no_match("low_score", best)
    excl = max(2, k // 2)
    peaks = np.zeros(n, dtype=bool)
    peaks[1:-1] = (s[1:-1] > s[:-2]) & (s[1:-1] >= s[2:])
    peaks[max(j - excl, 0) : j + excl + 1] = False
    if np.any(peaks) and float(np.max(s[peaks])) >= best - ambiguity_margin:
        return _no_match("ambiguous", best)

    # Sub-pixel: parabola through the three scores, then Lucas-Kanade.
    sm, s0, sp = s[j - 1], s[j], s[j + 1]
    den = sm - 2.0 * s0 + sp
    frac = 0.5 * (sm - sp) / den if den < 0 else 0.0
    u_match = u_first + j + float(np.clip(frac, -0.5, 0.5))
    if subpixel == "lk":
        refined = _lk_refine(pair, right, right_image, template, u_match, vr, k)
        if refined is not None:
            u_match = refined
    disparity = ur - u_match
    if not disparity > 0:
        return _no_match("no_match", best)

    pixel_right = right_pixel(pair, right, np.array([u_match, vr]), disparity)
    return RowMatch(reason="", pixel_right=pixel_right, score=best)
