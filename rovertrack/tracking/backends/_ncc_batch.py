"""The array bookkeeping of a batched NCC search, vectorised over K targets (numpy).

:func:`windows` gives each target's window of candidate template positions exactly as
:func:`~rovertrack.tracking.ncc.ncc_search` chooses it (plus the one-position margin of its
sub-pixel fit); :func:`template_texture` its "no_texture" test; :func:`matches` turns K score
maps into :class:`~rovertrack.tracking.ncc.NccMatch` es with its peak, second-peak, ambiguity
and sub-pixel rules. A backend computes only the score maps in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.ncc import _MIN_PIXELS, _MIN_STD, NccMatch, _failed

__all__ = ["Windows", "matches", "template_texture", "windows"]

_Int = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Windows:
    """Per target: candidate top-left rows ``i0..i1`` and columns ``j0..j1`` of the template,
    and the score map's first row ``a0`` / column ``b0`` and its size (``rows`` x ``cols``)."""

    i0: _Int
    i1: _Int
    j0: _Int
    j1: _Int
    a0: _Int
    b0: _Int
    rows: _Int
    cols: _Int
    outside: NDArray[np.bool_]  # no position lets the template fit in the image


def windows(
    centres: FloatArray, half: FloatArray, tpl_shape: tuple[int, int], shape: tuple[int, int]
) -> Windows:
    """The windows of :func:`~rovertrack.tracking.ncc.ncc_search` for (K, 2) centres."""
    th, tw = tpl_shape
    H, W = shape
    cu = centres[:, 0] - (tw - 1) / 2.0
    cv = centres[:, 1] - (th - 1) / 2.0
    hu, hv = half[:, 0], half[:, 1]
    j0 = np.maximum(np.ceil(cu - hu - 1e-9), 0).astype(np.int64)
    j1 = np.minimum(np.floor(cu + hu + 1e-9), W - tw).astype(np.int64)
    i0 = np.maximum(np.ceil(cv - hv - 1e-9), 0).astype(np.int64)
    i1 = np.minimum(np.floor(cv + hv + 1e-9), H - th).astype(np.int64)
    outside = (j0 > j1) | (i0 > i1)
    a0, a1 = np.maximum(i0 - 1, 0), np.minimum(i1 + 1, H - th)
    b0, b1 = np.maximum(j0 - 1, 0), np.minimum(j1 + 1, W - tw)
    rows = np.where(outside, 0, a1 - a0 + 1)
    cols = np.where(outside, 0, b1 - b0 + 1)
    return Windows(i0, i1, j0, j1, a0, b0, rows, cols, outside)


def template_texture(
    templates: NDArray[np.float32], masks: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(valid pixels (K, h, w), textured (K,)): enough valid pixels with some variance."""
    ok = masks & np.isfinite(templates)
    n = ok.sum(axis=(1, 2))
    x = np.where(ok, templates, 0.0).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = x.sum(axis=(1, 2)) / n
        var = np.where(ok, (x - mean[:, None, None]) ** 2, 0.0).sum(axis=(1, 2)) / n
    textured = (n >= _MIN_PIXELS) & (np.sqrt(var) > _MIN_STD)
    return ok, np.asarray(textured, dtype=np.bool_)


def _dilate3(a: NDArray[np.float32]) -> NDArray[np.float32]:
    """3x3 maximum of each (R, C) map of ``a`` (K, R, C); the border counts as -inf."""
    K, R, C = a.shape
    p = np.full((K, R + 2, C + 2), -np.inf, dtype=a.dtype)
    p[:, 1:-1, 1:-1] = a
    out = p[:, 0:R, 0:C].copy()
    for di in range(3):
        for dj in range(3):
            np.maximum(out, p[:, di : di + R, dj : dj + C], out=out)
    return out


def _subpixel(f: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(dv, du) of :func:`rovertrack.tracking.ncc._subpixel` for K 3x3 score patches ``f``
    (NaN where the map has no neighbour)."""
    x = np.array([-1.0, 0.0, 1.0])
    finite = np.all(np.isfinite(f), axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        b = (f * x[None, None, :]).sum(axis=(1, 2)) / 6.0
        c = (f * x[None, :, None]).sum(axis=(1, 2)) / 6.0
        e = (f * np.outer(x, x)[None]).sum(axis=(1, 2)) / 4.0
        d = (f[:, :, [0, 2]].sum(axis=(1, 2)) - 2.0 * f[:, :, 1].sum(axis=1)) / 6.0
        g = (f[:, [0, 2], :].sum(axis=(1, 2)) - 2.0 * f[:, 1, :].sum(axis=1)) / 6.0
        det = 4.0 * d * g - e * e
        du2 = (-2.0 * g * b + e * c) / det
        dv2 = (-2.0 * d * c + e * b) / det
        two_d = finite & (d < 0) & (det > 0) & (np.abs(du2) <= 1.0) & (np.abs(dv2) <= 1.0)

        def parabola(lo: FloatArray, mid: FloatArray, hi: FloatArray) -> FloatArray:
            den = lo - 2.0 * mid + hi
            use = np.isfinite(den) & (den < 0)
            return np.where(
                use, np.clip(0.5 * (lo - hi) / np.where(use, den, -1.0), -0.5, 0.5), 0.0
            )

        dv1 = parabola(f[:, 0, 1], f[:, 1, 1], f[:, 2, 1])
        du1 = parabola(f[:, 1, 0], f[:, 1, 1], f[:, 1, 2])
    return np.where(two_d, dv2, dv1), np.where(two_d, du2, du1)


def matches(
    scores: NDArray[np.float32],
    win: Windows,
    todo: NDArray[np.bool_],
    textured: NDArray[np.bool_],
    tpl_shape: tuple[int, int],
    min_score: float,
    ambiguity_margin: float,
) -> list[NccMatch]:
    """K matches from score maps (K, R, C) (row ``r`` = template top-left row ``a0 + r``;
    NaN beyond each target's ``rows`` x ``cols``); ``todo`` marks the targets that were scored."""
    K = len(todo)
    out: list[NccMatch] = [_failed("no_texture") for _ in range(K)]
    for k in np.flatnonzero(textured & win.outside):
        out[k] = _failed("outside_image")
    idx = np.flatnonzero(todo)
    if idx.size == 0:
        return out
    s = np.asarray(scores[idx], dtype=np.float32)
    n, R, C = s.shape
    rr, cc = np.arange(R)[None, :, None], np.arange(C)[None, None, :]
    ri0, ri1 = (win.i0 - win.a0)[idx, None, None], (win.i1 - win.a0)[idx, None, None]
    cj0, cj1 = (win.j0 - win.b0)[idx, None, None], (win.j1 - win.b0)[idx, None, None]
    inside = (rr >= ri0) & (rr <= ri1) & (cc >= cj0) & (cc <= cj1)
    finite = np.isfinite(s)
    filled = np.where(finite, s, np.float32(-np.inf)).astype(np.float32)
    cand = np.where(inside, filled, np.float32(-np.inf)).reshape(n, -1)
    flat = np.argmax(cand, axis=1)
    best = cand[np.arange(n), flat].astype(np.float64)
    i, j = np.divmod(flat, C)
    th, tw = tpl_shape
    radius = max(2.0, min(th, tw) / 4.0)
    local_max = (filled >= _dilate3(filled)) & finite
    far = (rr - i[:, None, None]) ** 2 + (cc - j[:, None, None]) ** 2 > radius * radius
    second_c = np.where(local_max & far & inside, filled, np.float32(-np.inf)).reshape(n, -1)
    second = second_c.max(axis=1).astype(np.float64)
    second = np.where(np.isfinite(second), second, np.nan)
    padded = np.full((n, R + 2, C + 2), np.nan, dtype=np.float64)
    padded[:, 1:-1, 1:-1] = s
    rows3 = i[:, None] + np.arange(3)[None, :]
    cols3 = j[:, None] + np.arange(3)[None, :]
    f = padded[np.arange(n)[:, None, None], rows3[:, :, None], cols3[:, None, :]]
    dv, du = _subpixel(f)
    for m, k in enumerate(idx):
        b_, s2 = float(best[m]), float(second[m])
        if not math.isfinite(b_):
            out[k] = _failed("window_empty")
        elif b_ < min_score:
            out[k] = _failed("ncc_below_threshold", b_, s2)
        elif math.isfinite(s2) and s2 >= b_ - ambiguity_margin:
            out[k] = _failed("ambiguous", b_, s2)
        else:
            px = np.array(
                [
                    win.b0[k] + j[m] + du[m] + (tw - 1) / 2.0,
                    win.a0[k] + i[m] + dv[m] + (th - 1) / 2.0,
                ],
                dtype=np.float64,
            )
            out[k] = NccMatch("ok", "", px, b_, s2)
    return out
