"""Compiled per-pixel disparity fits (numba): ``relief._fit_disparities``, one pixel at a time.

:func:`fit_disparities` runs the Gauss-Newton fit of (disparity, gain, bias) of every pixel of
a template, one pixel at a time, as the vectorised Python path does them all at once with
``cv2.remap``. Two things make it cheap:

- the bicubic interpolant is separable and a pixel's window keeps one vertical fraction at
  every iteration (the disparity is horizontal): the right image's rows are interpolated
  vertically once per pixel, and each sample of an iteration is a 4-tap cubic along a row;
- a pixel stops as soon as its step is under the tolerance, without waiting for the others.

The samples are those of ``cv2.remap(..., INTER_CUBIC, BORDER_CONSTANT, NaN)`` (OpenCV's cubic
kernel, ``A = -0.75``, at the exact fraction): a sample whose 4x4 support leaves the image,
or holds a NaN, is NaN. The two paths agree to ~5e-4 px (the remap path samples at float32
positions; ``tests/tracking/test_relief.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rovertrack.tracking._lk_jit import AVAILABLE, _jit, _weights

__all__ = ["AVAILABLE", "fit_disparities"]


@_jit
def _fit(  # type: ignore[no-untyped-def]
    left, right, lo_u, lo_v, ro_u, ro_v, rect, disparity, half, iterations, tol, min_texture
):
    n = rect.shape[0]
    m = 2 * half + 1
    count = m * m
    HL, WL = left.shape
    HR, WR = right.shape
    d = disparity.copy()
    ok = np.zeros(n, dtype=np.bool_)
    tpl = np.empty(count)
    P = np.empty(count)
    G = np.empty(count)
    # Columns a pixel's windows can reach over its iterations (steps are clipped to 1 px).
    span = m + 2 * iterations + 8
    strip = np.empty((m, span))
    for i in range(n):
        # The left window (one fraction for the whole window).
        x, y = rect[i, 0] - lo_u, rect[i, 1] - lo_v
        u0, v0 = math.floor(x), math.floor(y)
        if u0 - half - 1 < 0 or u0 + half + 2 >= WL or v0 - half - 1 < 0 or v0 + half + 2 >= HL:
            continue
        wx = _weights(x - u0)
        wy = _weights(y - v0)
        good = True
        total = 0.0
        k = 0
        for a in range(-half, half + 1):
            for b in range(-half, half + 1):
                acc = 0.0
                for j in range(4):
                    yy = v0 + a - 1 + j
                    row = 0.0
                    for q in range(4):
                        row += left[yy, u0 + b - 1 + q] * wx[q]
                    acc += row * wy[j]
                if not math.isfinite(acc):
                    good = False
                tpl[k] = acc
                total += acc
                k += 1
        if not good:
            continue
        mean = total / count
        norm = 0.0
        for k in range(count):
            tpl[k] -= mean
            norm += tpl[k] * tpl[k]
        norm = math.sqrt(norm)
        if not norm > min_texture * math.sqrt(count):
            continue
        for k in range(count):
            tpl[k] /= norm
        # The right rows of the window, interpolated vertically once.
        yr = rect[i, 1] - ro_v
        r0 = math.floor(yr)
        if r0 - half - 1 < 0 or r0 + half + 2 >= HR:
            continue
        wr = _weights(yr - r0)
        xr = rect[i, 0] - ro_u
        c0 = math.floor(xr - d[i]) - half - iterations - 3
        for a in range(m):
            for c in range(span):
                cc = c0 + c
                if cc < 0 or cc >= WR:
                    strip[a, c] = math.nan
                    continue
                acc = 0.0
                for j in range(4):
                    acc += right[r0 + a - half - 1 + j, cc] * wr[j]
                strip[a, c] = acc
        di = d[i]
        fine = True
        for _ in range(iterations):
            # Every sample of the iteration has the same fraction: one kernel for the values
            # (taps u0 - 1 .. u0 + 2 of a sample's column u0) and one for the interpolant's
            # difference over +-0.5 px (five taps from u0 - 2 or u0 - 1).
            xb = xr - di
            u0 = math.floor(xb)
            f = xb - u0
            wp = _weights(f)
            # x +- 0.5 share the fraction f +- 0.5 (whichever is in [0, 1)): their taps start
            # at u0 - 1 and u0 - 2 when f < 0.5, at u0 and u0 - 1 otherwise.
            g0 = -2 if f < 0.5 else -1
            w = _weights(f + 0.5 if f < 0.5 else f - 0.5)
            kg0, kg1, kg2, kg3, kg4 = -w[0], w[0] - w[1], w[1] - w[2], w[2] - w[3], w[3]
            first = u0 - half - 2 - c0
            if first < 0 or u0 + half + 3 - c0 >= span:
                fine = False
                break
            sp = 0.0
            sg = 0.0
            k = 0
            for a in range(m):
                for b in range(-half, half + 1):
                    c = u0 + b - 1 - c0
                    p = (
                        strip[a, c] * wp[0]
                        + strip[a, c + 1] * wp[1]
                        + strip[a, c + 2] * wp[2]
                        + strip[a, c + 3] * wp[3]
                    )
                    c = u0 + b + g0 - c0
                    g = (
                        strip[a, c] * kg0
                        + strip[a, c + 1] * kg1
                        + strip[a, c + 2] * kg2
                        + strip[a, c + 3] * kg3
                        + strip[a, c + 4] * kg4
                    )
                    P[k] = p
                    G[k] = g
                    sp += p
                    sg += g
                    k += 1
            if not (math.isfinite(sp) and math.isfinite(sg)):
                fine = False
                break
            mp, mg = sp / count, sg / count
            gt = 0.0
            pt = 0.0
            gp = 0.0
            gg = 0.0
            for k in range(count):
                pk, gk = P[k] - mp, G[k] - mg
                gt += gk * tpl[k]
                pt += pk * tpl[k]
                gp += gk * pk
                gg += gk * gk
            den = gg - gt * gt
            if not den > 0:
                fine = False
                break
            step = (gp - gt * pt) / den
            if not math.isfinite(step):
                fine = False
                break
            step = min(max(step, -1.0), 1.0)
            di += step
            if abs(step) < tol:
                break
        d[i] = di
        ok[i] = fine
    return d, ok


def fit_disparities(
    left_roi: Any,
    right_roi: Any,
    left_origin: Any,
    right_origin: Any,
    rect: Any,
    disparity: Any,
    half: int,
    iterations: int,
    tol: float,
    min_texture: float,
) -> tuple[Any, Any]:
    """(disparities, ok) of the pixels ``rect`` (N, 2 rectified left pixels), as
    :func:`rovertrack.tracking.relief._fit_disparities` returns them."""
    return _fit(
        np.ascontiguousarray(left_roi, dtype=np.float32),
        np.ascontiguousarray(right_roi, dtype=np.float32),
        float(left_origin[0]),
        float(left_origin[1]),
        float(right_origin[0]),
        float(right_origin[1]),
        np.ascontiguousarray(rect, dtype=np.float64),
        np.ascontiguousarray(disparity, dtype=np.float64),
        int(half),
        int(iterations),
        float(tol),
        float(min_texture),
    )
