"""Pyramidal affine Lucas-Kanade against the original template (inverse compositional).

The paper's second matching stage (section 3, eqs. 3-15): the template cut once from the
designation image is matched, under an affine warp (translation, scale, skew), into each new
image, coarse to fine, from the NCC result. As in the paper, the template's gradient, Jacobian
and Hessian are computed once per template and level (:func:`make_template`); each new image
only costs patch warps (Baker and Matthews, "Lucas-Kanade 20 years on", IJCV 56(3), 2004,
inverse compositional algorithm). The templates and their precomputation are in
:mod:`rovertrack.tracking.lk_template`; this module matches them.

Warp. ``W(x) = A x + t`` maps a template offset ``x`` (level-0 pixels from the template's centre)
to an image pixel; ``warp = [A | t]`` is (2, 3). At pyramid level ``k`` the same warp is
``A x_k + t / 2**k`` for offsets ``x_k = x / 2**k`` (:func:`~rovertrack.tracking.pyramid.to_level`).

Template. At each level the template is the ``(2 h + 1)^2`` pixels of that pyramid level
around the pixel nearest the (sub-pixel) centre, taken as they are, not resampled: its offsets
from the centre are fractional instead (resampling the template at a fractional centre shifts
its fine texture by the interpolator's phase error, a bias of ~0.05 px). Gradients are central
differences (the paper's two-pixel derivative).

One iteration at level ``k`` (template grid ``x``, image level ``I_k``, template ``T``):

1. ``I_w(x) = I_k(W(x))`` by ``cv2.remap`` of the template-sized patch only, bicubic (bilinear
   interpolation blurs by a fraction-dependent kernel and biases the warp by a few hundredths
   of a pixel; bicubic costs 3 us more per patch);
2. samples whose 4x4 bicubic support leaves the image or touches an invalid pixel of the image
   mask drop out, with the template's own invalid pixels;
3. illumination: the model is ``I_w = (1 + a) (T + SD dp) + c`` (gain and bias), solved by
   least squares in ``[SD, T, 1]`` (which is Baker and Matthews' "project out" of the
   appearance basis ``{T, 1}``): ``x = H^-1 [SD, T, 1]^T (I_w - T)``,
   ``dp = x[:6] / (1 + x[6])``; ``H`` is precomputed, and recomputed over the valid subset
   (the dropped pixels' terms subtracted) only when pixels drop;
4. ``W <- W o dW(dp)^-1``, until the update moves no template corner more than ``eps_px`` (at
   level 0; ``coarse_eps_px`` at the coarser levels, whose answer the next level refines).

Robust weighting (``robust > 0``, off by default). A template that straddles a rock's rim holds
pixels of the ground behind it, which move differently (parallax) from the target's; least
squares lands between the two motions. With ``robust = c`` the Gauss-Newton steps are weighted
(iteratively reweighted least squares interleaved with the iterations, an M-estimator of the
warp): after each step every valid pixel's residual ``r`` (of the linearised model, gain and
bias included) gets Tukey's biweight ``(1 - (r / (c s))^2)^2``, zero beyond ``c s``,
``s = 1.4826 median |r|``, and the next step solves the normal equations with those weights
(the precomputed Hessian no longer serves: they are summed with the weights at every step).
A level's first step has unit weights (least squares), and a robust level only converges on a
weighted step. With one surface under the template the weights stay near 1 (``c = 4.685`` keeps
95 % of least squares' efficiency under Gaussian noise). A translation-only match follows the
surface most of its pixels are on (``tests/tracking/test_lk.py``: a 21x21 template a quarter of
which is ground moving 1.8 px against the face ends 0.06 px from the face's motion, least
squares 0.46 px); an affine warp can bend to fit both surfaces, and the biweight alone does not
undo that (the same case, affine: 0.75 px, least squares 0.61 px). One weighted solution per
step (``_ROBUST_ROUNDS = 0``) costs about twice least squares a call (an affine template at level
0, compiled: 77 us against 38 us at 13x13, 141 us against 79 us at 21x21); re-solving each step
from least squares with two reweightings, as an earlier version did, cost 119 us and 256 us,
and stopped short of the estimator's own answer (0.02 px in the case above, where the
M-estimate is 0.06 px). By default the tracker weighs its fine stage's
translation-only match (``lk_fine_robust``), not its large affine templates (``lk_robust``):
see :class:`~rovertrack.tracking.params.TrackerParams` for what each did on the simulated
approaches.

Step limit. The paper constrains "the change in parameters [...] to be within the theoretical
limit of the matcher (at the highest pyramid level, with a two pixel difference as the
derivative, this would be one pixel). If the drift is higher than anticipated, the previous
result is retained." Here the change of a level is the largest displacement of a template
corner (at that level's template size, in that level's pixels) between the warp the level
started from and the one it ended with; beyond ``step_limit_px`` the level's result is
discarded, its starting warp kept, the next level goes on from it, and the result's status is
``"step_limit"``. A level also stops early once its change exceeds four times the limit.
A coarse level whose template lacks texture, or where under half its pixels are valid (an
occluder or the image border covers more of a coarse template, whose pixels are larger), is
skipped; at level 0 these are failures.

Template sizes per level: ``half_sizes[k] = max(half_size // 2**k, 4)`` (the same area of the
scene at every level, but never under 9x9 pixels). The tracker runs one template per size.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.tracking import _lk_jit
from rovertrack.tracking._lk_jit import compose_inverse as _compose_inverse
from rovertrack.tracking._lk_jit import corner_move as _corner_move
from rovertrack.tracking.lk_template import (
    _MIN_RCOND,
    _MIN_VALID_FRACTION,
    AffineTemplate,
    _Level,
    _rcond,
    make_template,
)
from rovertrack.tracking.pyramid import as_image, as_mask, from_level, to_level

__all__ = ["AffineTemplate", "LKResult", "LKStatus", "make_template", "track_affine"]

LKStatus = Literal["ok", "step_limit", "diverged", "outside_image", "singular"]

# A warp whose determinant leaves this range has diverged.
_DET_RANGE = (0.2, 5.0)
# The fitted gain 1 + a that divides the step is clipped to this range (illumination changes
# between two images are well inside it; beyond it the template is far from its match).
_GAIN_RANGE = (0.5, 2.0)
# A level stops iterating once its change exceeds this many step limits.
_EARLY_STOP = 4.0
# The footprint of a bicubic sample.
_SUPPORT = np.ones((4, 4), np.uint8)
_WHY = {
    "outside_image": "under half of the template's pixels are valid (outside the image or masked)",
    "singular": "the valid pixels leave the normal equations singular",
    "diverged": "the fitted gain is not finite",
}


@dataclass(frozen=True, eq=False)
class LKResult:
    """The outcome of :func:`track_affine`.

    Attributes
    ----------
    status : {"ok", "step_limit", "diverged", "outside_image", "singular"}
        ``"step_limit"``: at least one level moved more than the step limit and was discarded
        (``warp`` is still the answer of the other levels). The other failures return the
        input ``warp0``: ``"diverged"`` (the warp degenerated, det(A) outside [0.2, 5], at any
        level), ``"outside_image"`` (under half the template's pixels valid at level 0:
        outside the image or masked), ``"singular"`` (no texture at level 0, or normal
        equations without a solution). A coarser level in either of the last two cases is
        skipped (its starting warp passed on) rather than failed.
    reason : str
        ``""`` when ok; else what happened, naming the level.
    warp : (2, 3) ndarray of float64
        ``[A | t]``: template offset ``x`` (level-0 pixels from its centre) -> image pixel
        ``A x + t``.
    iterations : int
        Gauss-Newton iterations over all levels.
    rms : float
        Residual RMS (intensity units) at level 0 after fitting gain and bias, over the valid
        pixels (NaN when not evaluated).
    zncc : float
        Zero-mean NCC between the warped image and the template at level 0.
    limited_levels : tuple of int
        The levels whose change exceeded the step limit (and was discarded).
    """

    status: LKStatus
    reason: str
    warp: FloatArray
    iterations: int
    rms: float
    zncc: float
    limited_levels: tuple[int, ...] = ()

    @property
    def ok(self) -> bool:
        """True when every level converged within its step limit."""
        return self.status == "ok"

    @property
    def pixel(self) -> FloatArray:
        """The template's centre in the image, ``t`` (2,)."""
        return np.asarray(self.warp[:, 2], dtype=np.float64).copy()


# --------------------------------------------------------------------------- sampling
def _remap(img: NDArray[np.float32], mx: NDArray[np.float32], my: NDArray[np.float32]) -> Any:
    import cv2

    return cv2.remap(img, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def _inside_and_valid(
    shape: tuple[int, ...],
    mask: NDArray[np.bool_] | None,
    mx: NDArray[np.float32],
    my: NDArray[np.float32],
) -> NDArray[np.bool_]:
    """Samples whose whole bicubic support (4x4 pixels) is inside the image and valid."""
    import cv2

    h, w = shape
    ok = np.asarray((mx >= 1) & (mx < w - 2) & (my >= 1) & (my < h - 2), dtype=np.bool_)
    if mask is None or not ok.any():
        return ok
    u0 = np.floor(mx[ok]).astype(np.intp)
    v0 = np.floor(my[ok]).astype(np.intp)
    ulo, vlo = int(u0.min()) - 1, int(v0.min()) - 1
    window = mask[vlo : int(v0.max()) + 3, ulo : int(u0.max()) + 3]
    if window.all():
        return ok
    sub = window.view(np.uint8)
    # eroded[v, u] = min of mask[v - 1 .. v + 2, u - 1 .. u + 2]: the support of a sample in
    # [u, u + 1) x [v, v + 1).
    eroded = cv2.erode(sub, _SUPPORT, anchor=(1, 1), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    ok[ok] = eroded[v0 - vlo, u0 - ulo] > 0
    return ok


# --------------------------------------------------------------------------- tracking
def _check_warp(warp0: ArrayLike) -> FloatArray:
    try:
        w = np.array(warp0, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"warp0: expected a (2, 3) affine warp [A | t], got {warp0!r:.60}"
        raise ShapeError(msg) from err
    if w.shape != (2, 3) or not np.all(np.isfinite(w)):
        msg = f"warp0: expected a finite (2, 3) affine warp [A | t], got shape {w.shape}"
        raise ShapeError(msg)
    det = float(np.linalg.det(w[:, :2]))
    if not det > 0:
        msg = f"warp0: A must be invertible and keep orientation, got det(A) = {det:.3g}"
        raise ValueError(msg)
    return w


# A warp during the iterations: (a00, a01, a10, a11, t0, t1) as Python floats, t at the level.
_Warp = tuple[float, float, float, float, float, float]
# Level-0 offsets (2, N) (u row, v row), and their extremes (min u, max u, min v, max v).
_Offsets = tuple[NDArray[np.float32], tuple[float, float, float, float]]
_NO_PAD = (0.0, 0.0, 0.0, 0.0)
# The iterations run compiled (numba) when it is installed; set ROVERTRACK_LK_PYTHON=1 to run
# the Python loop instead (the two agree to ~1e-4 px; tests/tracking/test_lk.py).
_COMPILED = _lk_jit.AVAILABLE and not os.environ.get("ROVERTRACK_LK_PYTHON")
# Reweightings within one robust step (each sums and solves the weighted normal equations
# again). 0: each Gauss-Newton step is one weighted solve, its weights from the previous
# step's residuals (about half the cost of two reweightings a step; bench/bench_lk.py).
_ROBUST_ROUNDS = 0


def _all_inside(
    lv: _Level,
    shape: tuple[int, ...],
    mask: NDArray[np.bool_] | None,
    w: _Warp,
    pad: tuple[float, float, float, float],
) -> bool:
    """True when every sample's bicubic support is inside the image and valid, judged from
    the warped grid's bounding box (an affine map takes a box's extremes to its corners)
    widened by ``pad`` (the offsets' extremes): the common case, with no per-sample test."""
    u0, u1, v0, v1 = lv.extent
    a00, a01, a10, a11, t0, t1 = w
    lo_u = t0 + min(a00 * u0, a00 * u1) + min(a01 * v0, a01 * v1) + pad[0]
    hi_u = t0 + max(a00 * u0, a00 * u1) + max(a01 * v0, a01 * v1) + pad[1]
    lo_v = t1 + min(a10 * u0, a10 * u1) + min(a11 * v0, a11 * v1) + pad[2]
    hi_v = t1 + max(a10 * u0, a10 * u1) + max(a11 * v0, a11 * v1) + pad[3]
    h, wd = shape
    # A little slack for float32 rounding of the sample positions.
    if not (lo_u >= 1.01 and hi_u < wd - 2.01 and lo_v >= 1.01 and hi_v < h - 2.01):
        return False
    if mask is None:
        return True
    # The supports (4x4 pixels from floor - 1), of a box widened for the same rounding.
    r0, r1 = math.floor(lo_v - 0.01) - 1, math.floor(hi_v + 0.01) + 3
    c0, c1 = math.floor(lo_u - 0.01) - 1, math.floor(hi_u + 0.01) + 3
    return bool(mask[r0:r1, c0:c1].all())


def _sample(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    w: _Warp,
    offsets: _Offsets | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The image at the warped template grid (bicubic), and where that sample is valid."""
    m = np.array(((w[0], w[1]), (w[2], w[3])), dtype=np.float32) @ lv.grid
    m += np.array(((w[4],), (w[5],)), dtype=np.float32)
    pad = _NO_PAD
    if offsets is not None:
        m += offsets[0]
        pad = offsets[1]
    mx, my = m[0:1], m[1:2]
    warped = np.asarray(_remap(img, mx, my), dtype=np.float64).ravel()
    if _all_inside(lv, img.shape, mask, w, pad):
        return warped, lv.valid
    return warped, lv.valid & _inside_and_valid(img.shape, mask, mx[0], my[0])


def _solve(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    w: _Warp,
    affine: bool,
    offsets: _Offsets | None,
    robust: float,
    wts: FloatArray,
) -> tuple[str, _Warp | None]:
    """One Gauss-Newton step: ("", dp) with dp = (p0 .. p5), or (failure status, None).

    ``robust > 0``: weighted by ``wts`` (one per template pixel), which the step updates in
    place from its own residuals for the next step (:func:`_robust_solve`)."""
    warped, ok = _sample(lv, img, mask, w, offsets)
    sd, h_inv = (lv.sd, lv.h_inv[0]) if affine else (lv.sd_t, lv.h_inv[1])
    n_valid = lv.n_valid if ok is lv.valid else int(np.count_nonzero(ok))
    if n_valid < max(_MIN_VALID_FRACTION * lv.valid.size, 9):
        return "outside_image", None
    if robust > 0:
        solved = _robust_solve(sd[ok], (warped - lv.values)[ok], robust, wts[ok])
        if solved is None:
            return "singular", None
        x, wts[ok] = solved
    elif n_valid == lv.n_valid:
        x = (h_inv @ ((warped - lv.values) @ sd)).tolist()
    else:
        e = np.where(ok, warped - lv.values, 0.0)
        sdd = sd[lv.valid & ~ok]
        H = (lv.hessian if affine else lv.hessian_t) - sdd.T @ sdd
        if _rcond(H) < _MIN_RCOND:
            return "singular", None
        x = np.linalg.solve(H, e @ sd).tolist()
    gain = 1.0 + x[-2]
    if not math.isfinite(gain):
        return "diverged", None
    # A template far from its match fits a meaningless gain: bound what divides the step.
    gain = min(max(gain, _GAIN_RANGE[0]), _GAIN_RANGE[1])
    if affine:
        return "", (x[0] / gain, x[1] / gain, x[2] / gain, x[3] / gain, x[4] / gain, x[5] / gain)
    return "", (0.0, 0.0, 0.0, 0.0, x[0] / gain, x[1] / gain)


def _robust_solve(
    sd: FloatArray, e: FloatArray, c: float, wts: FloatArray
) -> tuple[list[float], FloatArray] | None:
    """``sd x = e`` by least squares weighted by ``wts``, and the weights its residuals give
    (Tukey's biweight, constant ``c`` times their robust scale), ``_ROBUST_ROUNDS`` times more
    (:func:`rovertrack.tracking._lk_jit.robust_step`): (x, the new weights), or None when the
    weighted normal equations are singular."""
    x: FloatArray = np.zeros(sd.shape[1])
    for _ in range(_ROBUST_ROUNDS + 1):
        sw = sd * wts[:, None]
        H = sw.T @ sd
        if _rcond(H) < _MIN_RCOND:
            return None
        x = np.asarray(np.linalg.solve(H, e @ sw), dtype=np.float64)
        r = e - sd @ x
        u = r / (c * max(1.4826 * float(np.median(np.abs(r))), 1e-12))
        wts = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
    return list(x.tolist()), wts


def _evaluate(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    w: _Warp,
    offsets: _Offsets | None = None,
) -> tuple[float, float]:
    """(rms after gain and bias, zncc) of the warped level-0 patch against the template."""
    warped, ok = _sample(lv, img, mask, w, offsets)
    if np.count_nonzero(ok) < 3:
        return math.nan, math.nan
    wc, tc = warped[ok], lv.values[ok]
    wc, tc = wc - wc.mean(), tc - tc.mean()
    sw, st, swt = float(wc @ wc), float(tc @ tc), float(wc @ tc)
    zncc = swt / math.sqrt(sw * st) if sw * st > 0 else math.nan
    r = wc - (swt / st if st > 0 else 0.0) * tc
    return math.sqrt(float(r @ r) / r.size), zncc


def _level(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    start: _Warp,
    affine: bool,
    offsets: _Offsets | None,
    max_iterations: int,
    eps: float,
    step_limit_px: float,
    robust: float = 0.0,
) -> tuple[str, _Warp, int, float]:
    """One level's iterations from ``start``: (failure status or "", warp, iterations, move)."""
    w, move, it = start, 0.0, 0
    wts = np.ones(lv.valid.size)
    for _ in range(max_iterations):
        it += 1
        status, dp = _solve(lv, img, mask, w, affine, offsets, robust, wts)
        if dp is None:
            return status, w, it, move
        new = _compose_inverse(w, dp)
        det = new[0] * new[3] - new[1] * new[2]
        if not (math.isfinite(sum(new)) and _DET_RANGE[0] < det < _DET_RANGE[1]):
            return "degenerate", w, it, move
        step = _corner_move(lv.half, w, new)
        w = new
        move = _corner_move(lv.half, start, w)
        # A robust level converges on a weighted step (its first has unit weights).
        if (step < eps and (robust <= 0 or it > 1)) or move > _EARLY_STOP * step_limit_px:
            break
    return "", w, it, move


_NO_MASK = np.zeros((1, 1), dtype=np.bool_)
_NO_OFFSETS = np.zeros((2, 1), dtype=np.float32)
_CODES = {
    _lk_jit.OK: "",
    _lk_jit.OUTSIDE: "outside_image",
    _lk_jit.SINGULAR: "singular",
    _lk_jit.DIVERGED: "diverged",
    _lk_jit.DEGENERATE: "degenerate",
}


def _mask_args(mask: NDArray[np.bool_] | None) -> tuple[NDArray[np.bool_], bool]:
    return (_NO_MASK, False) if mask is None else (np.ascontiguousarray(mask), True)


def _offset_args(offsets: _Offsets | None) -> tuple[NDArray[np.float32], bool]:
    return (_NO_OFFSETS, False) if offsets is None else (offsets[0], True)


def _level_compiled(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    start: _Warp,
    affine: bool,
    offsets: _Offsets | None,
    max_iterations: int,
    eps: float,
    step_limit_px: float,
    robust: float = 0.0,
) -> tuple[str, _Warp, int, float]:
    """:func:`_level` compiled (:mod:`rovertrack.tracking._lk_jit`), the same steps."""
    sd, h_inv, hessian = (
        (lv.sd, lv.h_inv[0], lv.hessian) if affine else (lv.sd_t, lv.h_inv[1], lv.hessian_t)
    )
    code, w, it, move = _lk_jit.level_loop(
        np.ascontiguousarray(img), *_mask_args(mask), lv.grid, lv.values, lv.valid, lv.n_valid,
        sd, h_inv, hessian, affine, *_offset_args(offsets), np.array(start), lv.half,
        max_iterations, eps, _EARLY_STOP * step_limit_px,
        float(max(_MIN_VALID_FRACTION * lv.valid.size, 9)), _GAIN_RANGE[0], _GAIN_RANGE[1],
        _DET_RANGE[0], _DET_RANGE[1], _MIN_RCOND, float(robust), _ROBUST_ROUNDS,
    )  # fmt: skip
    return _CODES[int(code)], tuple(float(v) for v in w), int(it), float(move)  # type: ignore[return-value]


def _evaluate_compiled(
    lv: _Level,
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    w: _Warp,
    offsets: _Offsets | None = None,
) -> tuple[float, float]:
    """:func:`_evaluate` compiled."""
    rms, zncc = _lk_jit.evaluate(
        np.ascontiguousarray(img), *_mask_args(mask), lv.grid, lv.values, lv.valid,
        *_offset_args(offsets), np.array(w),
    )  # fmt: skip
    return float(rms), float(zncc)


def track_affine(
    template: AffineTemplate,
    pyramid: Sequence[NDArray[Any]],
    warp0: ArrayLike,
    *,
    masks: Sequence[NDArray[np.bool_]] | None = None,
    max_iterations: int = 20,
    eps_px: float = 0.01,
    coarse_eps_px: float = 0.1,
    step_limit_px: float = 1.0,
    affine: bool = True,
    offsets: ArrayLike | None = None,
    robust: float = 0.0,
) -> LKResult:
    """Match ``template`` into an image pyramid from ``warp0``, coarse to fine.

    Parameters
    ----------
    template : AffineTemplate
        From :func:`make_template`.
    pyramid : sequence of (H_k, W_k) ndarray of float32
        The new image's pyramid (:func:`~rovertrack.tracking.pyramid.build_pyramid`), at least
        ``template.levels`` levels.
    warp0 : (2, 3) array_like
        Initial ``[A | t]`` (level 0): e.g. ``[s I | ncc pixel]`` with ``s`` the expected scale.
    masks : sequence of (H_k, W_k) ndarray of bool, optional
        The pyramid's validity masks (True = valid).
    max_iterations : int
        Most iterations per level.
    eps_px : float
        Convergence at level 0: an update moving no template corner more than this (pixels).
    coarse_eps_px : float
        The same at the coarser levels (pixels of the level): a coarse level only has to
        bring the warp within reach of the next, which refines it (on the benchmark
        traverses 0.1 px gives the same answers as 0.01 px with 30 % fewer iterations).
    step_limit_px : float
        Largest change of a level (corner displacement, pixels of that level); see the module
        docstring.
    affine : bool
        False: translation only (``A`` stays that of ``warp0``).
    offsets : (N, 2) array_like, optional
        Level-0 offsets added to the warped position of each of the template's level-0
        pixels (``A x + t + o(x)``): the non-affine part of a predicted motion, e.g. a
        patch's parallax (:func:`~rovertrack.tracking.relief.parallax_offsets`). Coarser
        levels are matched without them (the fine stage's templates have one level).
    robust : float
        0: least squares. Else the steps are weighted by Tukey's biweight of the previous
        step's residuals, ``robust`` times their robust scale (iteratively reweighted least
        squares; 4.685 keeps 95 % of least squares' efficiency under Gaussian noise): pixels
        that the warp cannot explain (another surface's motion behind a rim, a shadow's edge)
        lose their weight instead of pulling the match; see the module docstring.

    Returns
    -------
    LKResult

    Raises
    ------
    ShapeError
        For a pyramid with fewer levels than the template, masks that do not match it, or a
        ``warp0`` that is not a finite (2, 3) array.
    ValueError
        For a ``warp0`` whose ``A`` is not invertible with positive determinant, or options
        out of range.
    """
    w0 = _check_warp(warp0)
    L = template.levels
    if len(pyramid) < L:
        msg = f"pyramid: the template needs {L} levels, got {len(pyramid)}"
        raise ShapeError(msg)
    imgs = [as_image(pyramid[k], f"pyramid[{k}]") for k in range(L)]
    ms: list[NDArray[np.bool_] | None] = [None] * L
    if masks is not None:
        if len(masks) < L:
            msg = f"masks: the template needs {L} levels, got {len(masks)}"
            raise ShapeError(msg)
        ms = [as_mask(masks[k], imgs[k].shape, f"masks[{k}]") for k in range(L)]
    if not isinstance(max_iterations, int | np.integer) or max_iterations < 1:
        msg = f"max_iterations: expected an integer >= 1, got {max_iterations!r}"
        raise ValueError(msg)
    for name, eps in (("eps_px", eps_px), ("coarse_eps_px", coarse_eps_px)):
        if not (math.isfinite(eps) and eps > 0):
            msg = f"{name}: expected a positive number of pixels, got {eps}"
            raise ValueError(msg)
    if not (math.isfinite(robust) and robust >= 0):
        msg = f"robust: expected 0 (off) or a positive Tukey constant, got {robust}"
        raise ValueError(msg)
    if not (step_limit_px > 0):
        msg = f"step_limit_px: expected a positive number of pixels, got {step_limit_px}"
        raise ValueError(msg)
    off0 = None
    if offsets is not None:
        o = np.asarray(offsets, dtype=np.float32)
        n0 = template._levels[0].grid_u.size
        if o.shape != (n0, 2) or not np.all(np.isfinite(o)):
            msg = f"offsets: expected finite ({n0}, 2) level-0 offsets, got shape {o.shape}"
            raise ShapeError(msg)
        ou, ov = o[:, 0], o[:, 1]
        extremes = (float(ou.min()), float(ou.max()), float(ov.min()), float(ov.max()))
        off0 = (np.ascontiguousarray(o.T), extremes)

    def failure(status: LKStatus, reason: str, iterations: int) -> LKResult:
        return LKResult(status, reason, w0.copy(), iterations, math.nan, math.nan)

    lv0 = template._levels[0]
    if not template.usable[0]:
        return failure("singular", "level 0: the template has no texture (or too few pixels)", 0)
    a00, a01, a10, a11 = (float(v) for v in w0[:, :2].ravel())
    t_level0 = w0[:, 2].copy()
    iterations = 0
    limited: list[str] = []
    limited_levels: list[int] = []
    for k in range(L - 1, -1, -1):
        lv = template._levels[k]
        if not template.usable[k]:
            continue
        tk = to_level(t_level0, k)
        start: _Warp = (a00, a01, a10, a11, float(tk[0]), float(tk[1]))
        eps = eps_px if k == 0 else coarse_eps_px
        offsets_k = off0 if k == 0 else None
        run_level = _level_compiled if _COMPILED else _level
        status, w, n_it, move = run_level(
            lv, imgs[k], ms[k], start, affine, offsets_k, int(max_iterations), eps, step_limit_px,
            float(robust),
        )  # fmt: skip
        iterations += n_it
        if status == "degenerate":
            return failure("diverged", f"level {k}: the warp degenerated", iterations)
        if status:
            if k == 0 or status == "diverged":
                return failure(status, f"level {k}: {_WHY[status]}", iterations)  # type: ignore[arg-type]
            w, move = start, 0.0  # a coarse level without enough valid pixels is skipped
        if move > step_limit_px:
            limited.append(f"level {k}: corners moved {move:.2f} px > {step_limit_px:g} px")
            limited_levels.append(k)
            w = start
        a00, a01, a10, a11 = w[:4]
        t_level0 = from_level(np.array(w[4:]), k)
    final: _Warp = (a00, a01, a10, a11, float(t_level0[0]), float(t_level0[1]))
    warp = np.array([[a00, a01, final[4]], [a10, a11, final[5]]])
    rms, zncc = (_evaluate_compiled if _COMPILED else _evaluate)(lv0, imgs[0], ms[0], final, off0)
    if limited:
        reason = "; ".join(limited) + ", kept the previous warp"
        return LKResult("step_limit", reason, warp, iterations, rms, zncc, tuple(limited_levels))
    return LKResult("ok", "", warp, iterations, rms, zncc)
