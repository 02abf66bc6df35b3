"""The relief under a small template, from the stereo pair (per-pixel 1-D Lucas-Kanade).

A template-sized patch of a rock is not flat: between two stops of an approach the camera
looks down at it more steeply, and the parts of the patch nearer and farther than the target
move apart in the image (parallax). No affine warp follows that, so a Lucas-Kanade match of
the patch lands where its texture's average motion goes, not where the target goes (see
:mod:`rovertrack.tracking.fine`).

:func:`patch_points` measures the patch's 3D shape from the stereo pair of the image the
template is cut from, so that the tracker can predict that parallax
(:func:`parallax_offsets`) and match the template through it:

1. the pixels' rectified left positions (their rays, as :mod:`rovertrack.pointing.epipolar`
   rectifies them);
2. one starting disparity for every pixel: the target's own, from its stereo match
   (``disparity0``);
3. per pixel, a 1-D Lucas-Kanade fit of the disparity with gain and bias (Gauss-Newton on a
   window of the rectified left image against the rectified right image, both sampled from
   the ORIGINAL images through the rectified rays), with 9x9, then 5x5, then 3x3 windows;
4. a quadratic surface in disparity (tilt and curvature: the relief that biases a small
   template), fitted robustly to the pixels whose fit succeeded; pixels farther than
   ``outlier_px`` from it (another surface: the ground behind a rock's rim) are left out.

On the simulated approaches the relief so measured correlates at 0.87-0.97 with the true one
within a 13x13 template (its RMS error 25-50 % of the relief's). The points are in the pair's
frame (the models'). Pure arrays: the caller reads the images.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.stereo import RectifiedPair
from rovertrack.pointing.epipolar import rect_to_original
from rovertrack.tracking import _relief_jit

__all__ = ["parallax_offsets", "patch_points"]

# Rectified rays are evaluated this far away (metres), as RectifiedPair's remap tables do.
_FAR_M = 1e7
# Window half sizes (rectified pixels) of the passes, coarse to fine, and their iterations.
_PASSES = ((4, 8), (2, 8), (1, 8))
# Farthest a pixel's disparity may move from the centre's, and from the fitted surface, px.
_MAX_MOVE_PX = 3.0
_OUTLIER_PX = 1.0
_ROBUST_ROUNDS = 3
_MIN_POINTS = 10
# The centre's search (a guessed disparity): window half size, px, and least NCC peak.
_SEARCH_HALF = 5
_MIN_SEARCH_SCORE = 0.6
# RMS (image units) of a window below which it has no texture to match.
_MIN_TEXTURE = 1e-4
# Convergence step, pixels of disparity.
_TOL_PX = 1e-3
# Least share of the pixels whose fit must succeed.
_MIN_VALID = 0.5


def _sample(img: NDArray[np.float32], mx: Any, my: Any) -> Any:
    import cv2

    return cv2.remap(
        img,
        np.asarray(mx, dtype=np.float32),
        np.asarray(my, dtype=np.float32),
        cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=np.nan,
    )


def _rectified_roi(
    rect: CameraModel,
    original: CameraModel,
    image: NDArray[np.float32],
    cols: tuple[int, int],
    rows: tuple[int, int],
) -> NDArray[np.float32]:
    """The rectified image over columns ``cols`` and rows ``rows`` (end exclusive), NaN outside."""
    u = np.arange(cols[0], cols[1], dtype=np.float64)
    v = np.arange(rows[0], rows[1], dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    mx, my = rect_to_original(rect, original, np.stack([uu, vv], axis=-1))
    with np.errstate(invalid="ignore"):
        inside = (mx >= 0) & (mx <= original.width - 1) & (my >= 0) & (my <= original.height - 1)
    out = np.asarray(_sample(image, mx, my), dtype=np.float32)
    out[~inside] = np.nan
    return out


def _window(half: int) -> tuple[FloatArray, FloatArray]:
    """Offsets (u, v) of the pixels of a (2 half + 1)^2 window, flattened row by row."""
    offs = np.arange(-half, half + 1, dtype=np.float64)
    du, dv = np.meshgrid(offs, offs)
    return du.ravel(), dv.ravel()


def _fit_disparities(
    left_roi: NDArray[np.float32],
    right_roi: NDArray[np.float32],
    left_origin: FloatArray,
    right_origin: FloatArray,
    rect: FloatArray,
    disparity: FloatArray,
    half: int,
    iterations: int,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Gauss-Newton on (disparity, gain, bias) per pixel, all pixels at once.

    The images are rectified regions whose pixel (0, 0) is rectified pixel ``*_origin``.
    The gain and bias are eliminated in closed form: with ``T`` the left window centred and
    scaled to unit norm, and ``P``, ``G`` the right window's values and derivative (the
    interpolant's difference over +-0.5 px) centred, the step is
    ``(G.P - (G.T)(P.T)) / (G.G - (G.T)^2)`` (the least-squares step of ``P ~ G s + a T + b``).
    A pixel stops once its step is under ``_TOL_PX``.
    """
    du, dv = _window(half)
    lu = rect[:, :1] + du[None, :]
    lv = rect[:, 1:] + dv[None, :]
    tpl = np.asarray(_sample(left_roi, lu - left_origin[0], lv - left_origin[1]), dtype=np.float64)
    ok = np.all(np.isfinite(tpl), axis=1)
    tpl = np.nan_to_num(tpl)
    tpl -= tpl.mean(axis=1, keepdims=True)
    norm = np.sqrt((tpl**2).sum(axis=1, keepdims=True))
    ok &= norm[:, 0] > _MIN_TEXTURE * math.sqrt(tpl.shape[1])
    tpl /= np.where(norm > 0, norm, 1.0)
    ru0 = lu - right_origin[0]
    rv = lv - right_origin[1]
    d = disparity.copy()
    active = np.flatnonzero(ok)
    for _ in range(iterations):
        if active.size == 0:
            break
        ru = ru0[active] - d[active, None]
        rva = rv[active]
        P = np.asarray(_sample(right_roi, ru, rva), dtype=np.float64)
        G = np.asarray(_sample(right_roi, ru + 0.5, rva), dtype=np.float64)
        G -= _sample(right_roi, ru - 0.5, rva)
        fine = np.all(np.isfinite(P) & np.isfinite(G), axis=1)
        T = tpl[active]
        P -= P.mean(axis=1, keepdims=True)
        G -= G.mean(axis=1, keepdims=True)
        gt, pt = (G * T).sum(axis=1), (P * T).sum(axis=1)
        den = (G * G).sum(axis=1) - gt * gt
        with np.errstate(invalid="ignore", divide="ignore"):
            # P(u - d - step) ~ P - G step = a T + b: the step that matches the left window.
            step = ((G * P).sum(axis=1) - gt * pt) / den
        fine &= np.isfinite(step) & (den > 0)
        ok[active[~fine]] = False
        step = np.where(fine, np.clip(step, -1.0, 1.0), 0.0)
        d[active] += step
        active = active[fine & (np.abs(step) >= _TOL_PX)]
    return d, ok


def _fit(
    left_roi: NDArray[np.float32],
    right_roi: NDArray[np.float32],
    left_origin: FloatArray,
    right_origin: FloatArray,
    rect: FloatArray,
    disparity: FloatArray,
    half: int,
    iterations: int,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`_fit_disparities`, compiled (:mod:`rovertrack.tracking._relief_jit`) when numba is
    there (~10x faster: the relief under a new fine template is measured at every re-anchor)."""
    args = (left_roi, right_roi, left_origin, right_origin, rect, disparity, half, iterations)
    if not _relief_jit.AVAILABLE:  # pragma: no cover - numba is a dependency
        return _fit_disparities(*args)
    return _relief_jit.fit_disparities(*args, _TOL_PX, _MIN_TEXTURE)


def _search_centre(
    left_roi: NDArray[np.float32],
    right_roi: NDArray[np.float32],
    left_origin: FloatArray,
    right_origin: FloatArray,
    centre: FloatArray,
    disparity0: float,
    search: int,
) -> float | None:
    """The centre's disparity by NCC at the integers within ``search`` of ``disparity0``."""
    du, dv = _window(_SEARCH_HALF)
    lu, lv = centre[0] + du, centre[1] + dv
    tpl = np.asarray(_sample(left_roi, lu - left_origin[0], lv - left_origin[1]))
    tpl = np.asarray(tpl, dtype=np.float64).ravel()
    if not np.all(np.isfinite(tpl)):
        return None
    tpl = tpl - tpl.mean()
    ks = np.arange(-search, search + 1)
    ru = lu[None, :] - (disparity0 + ks[:, None]) - right_origin[0]
    rv = np.broadcast_to(lv - right_origin[1], ru.shape)
    win = np.asarray(_sample(right_roi, ru, rv), dtype=np.float64)
    if not np.all(np.isfinite(win)):
        return None
    win = win - win.mean(axis=1, keepdims=True)
    den = np.sqrt((win**2).sum(axis=1) * float(tpl @ tpl))
    scores = np.where(den > 0, win @ tpl / np.where(den > 0, den, 1.0), -1.0)
    j = int(np.argmax(scores))
    if j in (0, len(ks) - 1) or scores[j] < _MIN_SEARCH_SCORE:
        return None
    sm, s0, sp = scores[j - 1], scores[j], scores[j + 1]
    curv = sm - 2.0 * s0 + sp
    frac = 0.5 * (sm - sp) / curv if curv < 0 else 0.0
    return float(disparity0 + ks[j] + np.clip(frac, -0.5, 0.5))


def patch_points(
    pair: RectifiedPair,
    left_image: NDArray[Any],
    right_image: NDArray[Any],
    pixels: FloatArray,
    disparity0: float,
    *,
    max_move_px: float = _MAX_MOVE_PX,
    outlier_px: float = _OUTLIER_PX,
    search_px: int = 0,
) -> FloatArray | None:
    """3D points (the pair's frame) of original left ``pixels`` (N, 2) from their relief.

    Parameters
    ----------
    pair : RectifiedPair
        The stereo pair of the image the pixels are in (:func:`~rovertrack.calib.rectify_pair`).
    left_image, right_image : (H, W) ndarray
        The ORIGINAL images of the pair (float in [0, 1]).
    pixels : (N, 2) ndarray
        Original left pixels ``(u, v)``: a template's grid, its centre last.
    disparity0 : float
        The rectified disparity of the centre (e.g. from its stereo match); every pixel's fit
        starts there and may move ``max_move_px``.
    search_px : int
        When > 0, ``disparity0`` is a guess (e.g. the 3D target's, from the previous image):
        the centre is first matched by NCC (an 11x11 window) at the integer disparities within
        ``search_px`` of it, and the fits start from that match (None when its peak is at an
        end of the range or scores under 0.6).
    outlier_px : float
        Pixels whose own disparity is farther than this from the fitted quadratic surface
        (another surface: the ground behind a rock's rim) are left out (NaN points).

    Returns
    -------
    (N, 3) ndarray of float64 or None
        The points of the quadratic disparity surface fitted to the pixels' disparities,
        NaN where left out; None when under half the pixels (or the centre) fit, or for a
        non-positive ``disparity0``.
    """
    left = np.asarray(left_image, dtype=np.float32)
    right = np.asarray(right_image, dtype=np.float32)
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not (np.isfinite(disparity0) and disparity0 > 0) or len(px) < _MIN_POINTS:
        return None
    o, dirs = pair.original_left.unproject(px)
    rect = np.asarray(pair.left.project(np.asarray(o) + _FAR_M * np.asarray(dirs)))
    if not np.all(np.isfinite(rect)):
        return None
    # The rectified regions the windows can reach, resampled once.
    reach = max(h for h, _ in _PASSES) + 3
    rows = (math.floor(rect[:, 1].min()) - reach, math.ceil(rect[:, 1].max()) + reach + 1)
    lcols = (math.floor(rect[:, 0].min()) - reach, math.ceil(rect[:, 0].max()) + reach + 1)
    slack = max_move_px + 2 + max(int(search_px), 0) + _SEARCH_HALF
    rcols = (math.floor(lcols[0] - disparity0 - slack), math.ceil(lcols[1] - disparity0 + slack))
    left_roi = _rectified_roi(pair.left, pair.original_left, left, lcols, rows)
    right_roi = _rectified_roi(pair.right, pair.original_right, right, rcols, rows)
    lo = np.array([lcols[0], rows[0]], dtype=np.float64)
    ro = np.array([rcols[0], rows[0]], dtype=np.float64)
    if search_px > 0:
        found = _search_centre(left_roi, right_roi, lo, ro, rect[-1], disparity0, int(search_px))
        if found is None:
            return None
        disparity0 = found
    d = np.full(len(px), float(disparity0))
    ok = np.ones(len(px), dtype=bool)
    for half, iterations in _PASSES:
        d, ok_pass = _fit(left_roi, right_roi, lo, ro, rect, d, half, iterations)
        ok &= ok_pass
    ok &= (np.abs(d - disparity0) <= max_move_px) & (d > 0)
    # A quadratic surface in disparity (the relief that matters: tilt and curvature), robust
    # to the pixels of another surface.
    r = rect - rect[-1]
    Q = np.column_stack([np.ones(len(r)), r, r**2, r[:, 0] * r[:, 1]])
    keep = ok.copy()
    for _ in range(_ROBUST_ROUNDS):
        if int(keep.sum()) < max(_MIN_VALID * len(px), _MIN_POINTS):
            return None
        coef, *_ = np.linalg.lstsq(Q[keep], d[keep], rcond=None)
        keep = ok & (np.abs(d - Q @ coef) < outlier_px)
    if int(keep.sum()) < max(_MIN_VALID * len(px), _MIN_POINTS):
        return None
    smooth = Q @ coef
    if not np.all(smooth > 0):
        return None
    cx, cy = pair.principal_point
    f = pair.focal_px
    z = f * pair.baseline_m / smooth
    p_rect = np.stack([(rect[:, 0] - cx) / f * z, (rect[:, 1] - cy) / f * z, z], -1)
    T = pair.T_frame_from_rect
    out: FloatArray = p_rect @ T[:3, :3].T + T[:3, 3]
    out[:-1][~keep[:-1]] = np.nan
    return out


def parallax_offsets(
    grid: FloatArray, projected: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """The non-affine part of a template's predicted motion, and its linear part.

    Parameters
    ----------
    grid : (N, 2) ndarray
        The template's pixel offsets from its centre (level-0 pixels of the anchor image).
    projected : (N + 1, 2) ndarray
        Where the template's 3D points (then its centre's) project in the new image.

    Returns
    -------
    offsets : (N, 2) ndarray
        ``F(x) - F(0) - J x``: added to ``A x + t`` the warp follows the patch's relief, and
        ``t`` stays the centre's pixel.
    J : (2, 2) ndarray
        The least-squares linear part of the motion (the patch's local affine map).
    None when a point does not project.
    """
    F = np.asarray(projected, dtype=np.float64)
    x = np.asarray(grid, dtype=np.float64)
    if F.shape != (len(x) + 1, 2) or not np.all(np.isfinite(F)):
        return None
    X = np.column_stack([x, np.ones(len(x))])
    coef, *_ = np.linalg.lstsq(X, F[:-1], rcond=None)
    residual = F[:-1] - X @ coef
    centre = F[-1] - coef[2]
    return residual - centre, np.asarray(coef[:2].T, dtype=np.float64)
