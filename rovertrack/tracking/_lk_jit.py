"""Compiled Lucas-Kanade iterations (numba): the same steps as :mod:`rovertrack.tracking.lk`.

:func:`level_loop` runs the Gauss-Newton iterations of one pyramid level, and :func:`evaluate`
the final residual and ZNCC, exactly as the Python loop of
:func:`~rovertrack.tracking.lk.track_affine` does them, without its per-iteration interpreter
overhead (~30 us an iteration there; a 13x13 template's call of ~6 iterations takes
~100 us here, mostly the call's own checks, against ~200 us). The bicubic samples reproduce
``cv2.remap(..., INTER_CUBIC, BORDER_REPLICATE)`` from float maps (OpenCV 5: the cubic
kernel with ``A = -0.75`` at the exact fraction; replicated borders).
The two paths agree to ~1e-4 px (float32 sample positions) (``tests/tracking/test_lk.py``).

``AVAILABLE`` is False when numba is not installed; :mod:`rovertrack.tracking.lk` then keeps its
Python loop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the Python path
    numba = None  # type: ignore[assignment]
    AVAILABLE = False

__all__ = [
    "AVAILABLE",
    "compose_inverse",
    "corner_move",
    "evaluate",
    "level_arrays",
    "level_loop",
    "robust_step",
]

# Status codes of level_loop (lk.py turns them into its statuses).
OK, OUTSIDE, SINGULAR, DIVERGED, DEGENERATE = 0, 1, 2, 3, 4


def _jit(fn: Any) -> Any:
    return numba.njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


def corner_move(half, w0, w1):  # type: ignore[no-untyped-def]
    """Largest displacement of a template corner (offsets +-half) between two warps
    (a00, a01, a10, a11, t0, t1): tuples or arrays."""
    d0, d1, d2, d3 = w1[0] - w0[0], w1[1] - w0[1], w1[2] - w0[2], w1[3] - w0[3]
    d4, d5 = w1[4] - w0[4], w1[5] - w0[5]
    # The corners (-h, -h), (h, -h), (h, h), (-h, h) move by +-(sum) or +-(difference) + dt.
    su, du = (d0 + d1) * half, (d0 - d1) * half
    sv, dv = (d2 + d3) * half, (d2 - d3) * half
    best = max(
        (d4 - su) ** 2 + (d5 - sv) ** 2,
        (d4 + du) ** 2 + (d5 + dv) ** 2,
        (d4 + su) ** 2 + (d5 + sv) ** 2,
        (d4 - du) ** 2 + (d5 - dv) ** 2,
    )
    return math.sqrt(best)


def compose_inverse(w, dp):  # type: ignore[no-untyped-def]
    """``W o dW^-1`` for ``dW(x) = (I + D) x + dt``, ``D = [[p0, p1], [p2, p3]]``, as a tuple
    (all NaN when ``I + D`` is not invertible with a positive determinant)."""
    p0, p1, p2, p3, p4, p5 = dp[0], dp[1], dp[2], dp[3], dp[4], dp[5]
    det = (1.0 + p0) * (1.0 + p3) - p1 * p2
    if not det > 0:
        nan = math.nan
        return (nan, nan, nan, nan, nan, nan)
    i00, i01, i10, i11 = (1.0 + p3) / det, -p1 / det, -p2 / det, (1.0 + p0) / det
    a00, a01, a10, a11, t0, t1 = w[0], w[1], w[2], w[3], w[4], w[5]
    # D^-1 dt, then A D^-1 and t - A D^-1 dt.
    s0, s1 = i00 * p4 + i01 * p5, i10 * p4 + i11 * p5
    return (
        a00 * i00 + a01 * i10,
        a00 * i01 + a01 * i11,
        a10 * i00 + a11 * i10,
        a10 * i01 + a11 * i11,
        t0 - (a00 * s0 + a01 * s1),
        t1 - (a10 * s0 + a11 * s1),
    )


_corner_move = _jit(corner_move)
_compose_inverse = _jit(compose_inverse)


@_jit
def _positions(grid, w, offsets, has_offsets, mx, my):  # type: ignore[no-untyped-def]
    """The warped template grid ``A x + t (+ o(x))``, in float32 as the Python path has it."""
    a00, a01, a10, a11 = np.float32(w[0]), np.float32(w[1]), np.float32(w[2]), np.float32(w[3])
    t0, t1 = np.float32(w[4]), np.float32(w[5])
    for i in range(grid.shape[1]):
        gu, gv = grid[0, i], grid[1, i]
        px = a00 * gu + a01 * gv + t0
        py = a10 * gu + a11 * gv + t1
        if has_offsets:
            px += offsets[0, i]
            py += offsets[1, i]
        mx[i], my[i] = px, py


@_jit
def _weights(f):  # type: ignore[no-untyped-def]
    """The cubic kernel (A = -0.75) at the four pixels around a fraction ``f`` in [0, 1)."""
    A = -0.75
    c0 = ((A * (f + 1.0) - 5.0 * A) * (f + 1.0) + 8.0 * A) * (f + 1.0) - 4.0 * A
    c1 = ((A + 2.0) * f - (A + 3.0)) * f * f + 1.0
    g = 1.0 - f
    c2 = ((A + 2.0) * g - (A + 3.0)) * g * g + 1.0
    return c0, c1, c2, 1.0 - c0 - c1 - c2


@_jit
def _sample(img, mask, has_mask, mx, my, out, ok):  # type: ignore[no-untyped-def]
    """Bicubic samples at (mx, my), as cv2.remap (INTER_CUBIC, BORDER_REPLICATE) takes them
    from float maps, and whether each sample's 4x4 support is inside the image (one pixel in
    from the border) and valid."""
    H, W = img.shape
    n = mx.shape[0]
    for i in range(n):
        x, y = float(mx[i]), float(my[i])
        ok[i] = (x >= 1.0) and (x < W - 2.0) and (y >= 1.0) and (y < H - 2.0)
        u0, v0 = math.floor(x), math.floor(y)
        wx = _weights(x - u0)
        wy = _weights(y - v0)
        acc = 0.0
        for j in range(4):
            yy = min(max(v0 - 1 + j, 0), H - 1)
            row = 0.0
            for k in range(4):
                xx = min(max(u0 - 1 + k, 0), W - 1)
                row += img[yy, xx] * wx[k]
            acc += row * wy[j]
        out[i] = acc
        if ok[i] and has_mask:
            for j in range(-1, 3):
                for k in range(-1, 3):
                    if not mask[v0 + j, u0 + k]:
                        ok[i] = False


@_jit
def _conditioned(H, min_rcond):  # type: ignore[no-untyped-def]
    """Whether the symmetric normal matrix ``H`` is positive definite with its smallest over
    largest eigenvalue at least ``min_rcond`` (as ``lk_template._rcond`` judges it)."""
    ev = np.linalg.eigvalsh(H)
    return ev[-1] > 0 and ev[0] / ev[-1] >= min_rcond


@_jit
def robust_step(sd, warped, values, ok, cnt, c, rounds, min_rcond, wts):  # type: ignore[no-untyped-def]
    """Solve ``sd x = e`` (``e = warped - values``) over the ``ok`` rows by weighted least
    squares, from the weights ``wts`` (one per row, updated in place).

    After each weighted solution every ``ok`` row's residual ``r`` gets Tukey's biweight
    ``(1 - (r / (c s))^2)^2`` (0 beyond ``c s``), ``s`` the residuals' robust scale (1.4826
    times their median absolute value): ``rounds`` more solutions with those weights, and the
    last weights are left in ``wts`` for the caller's next Gauss-Newton step. Returns
    (solvable, x).
    """
    n, ncol = sd.shape
    e = np.zeros(n)
    for i in range(n):
        if ok[i]:
            e[i] = float(warped[i]) - values[i]
    res = np.empty(cnt)
    x = np.zeros(ncol)
    for _ in range(rounds + 1):
        Hm = np.zeros((ncol, ncol))
        b = np.zeros(ncol)
        for i in range(n):
            if ok[i] and wts[i] > 0.0:
                wi, ei = wts[i], e[i]
                for r in range(ncol):
                    sr = sd[i, r] * wi
                    b[r] += sr * ei
                    for q in range(r, ncol):
                        Hm[r, q] += sr * sd[i, q]
        for r in range(ncol):
            for q in range(r):
                Hm[r, q] = Hm[q, r]
        if not _conditioned(Hm, min_rcond):
            return False, x
        x = np.linalg.solve(Hm, b)
        k = 0
        for i in range(n):
            if ok[i]:
                ri = e[i]
                for q in range(ncol):
                    ri -= sd[i, q] * x[q]
                res[k] = ri
                k += 1
        s = max(1.4826 * np.median(np.abs(res[:k])), 1e-12)
        k = 0
        for i in range(n):
            if ok[i]:
                u = res[k] / (c * s)
                wts[i] = (1.0 - u * u) ** 2 if abs(u) < 1.0 else 0.0
                k += 1
    return True, x


@_jit
def level_loop(  # type: ignore[no-untyped-def]
    img, mask, has_mask, grid, values, valid, n_valid, sd, h_inv, hessian, affine,
    offsets, has_offsets, start, half, max_iterations, eps, early, min_valid,
    gain_lo, gain_hi, det_lo, det_hi, min_rcond, robust, robust_rounds,
):  # fmt: skip
    """One level's iterations from ``start`` (a00, a01, a10, a11, t0, t1).

    ``robust > 0``: each step is solved by weighted least squares, Tukey's biweight with that
    constant times the robust scale of the previous step's residuals (unit weights at the
    level's first step; ``robust_rounds`` more reweightings within each step:
    :func:`robust_step`).

    Returns (status, warp (6-tuple), iterations, move): status OK with the level's last warp and
    the corner move from ``start``, or a failure code (the caller decides what it means).
    """
    n = grid.shape[1]
    w = (start[0], start[1], start[2], start[3], start[4], start[5])
    mx = np.empty(n, dtype=np.float32)
    my = np.empty(n, dtype=np.float32)
    warped = np.empty(n, dtype=np.float32)
    ok = np.empty(n, dtype=np.bool_)
    ncol = sd.shape[1]
    wts = np.ones(n)
    move = 0.0
    it = 0
    for _ in range(max_iterations):
        it += 1
        _positions(grid, w, offsets, has_offsets, mx, my)
        _sample(img, mask, has_mask, mx, my, warped, ok)
        cnt = 0
        for i in range(n):
            ok[i] = ok[i] and valid[i]
            if ok[i]:
                cnt += 1
        if cnt < min_valid:
            return OUTSIDE, w, it, move
        if robust > 0.0:
            good, x = robust_step(
                sd, warped, values, ok, cnt, robust, robust_rounds, min_rcond, wts
            )
            if not good:
                return SINGULAR, w, it, move
        else:
            b = np.zeros(ncol)
            for i in range(n):
                if ok[i]:
                    e = float(warped[i]) - values[i]
                    for c in range(ncol):
                        b[c] += e * sd[i, c]
            if cnt == n_valid:
                x = h_inv @ b
            else:
                Hm = hessian.copy()
                for i in range(n):
                    if valid[i] and not ok[i]:
                        for r in range(ncol):
                            for c in range(ncol):
                                Hm[r, c] -= sd[i, r] * sd[i, c]
                if not _conditioned(Hm, min_rcond):
                    return SINGULAR, w, it, move
                x = np.linalg.solve(Hm, b)
        gain = 1.0 + x[ncol - 2]
        if not math.isfinite(gain):
            return DIVERGED, w, it, move
        gain = min(max(gain, gain_lo), gain_hi)
        if affine:
            dp = (x[0] / gain, x[1] / gain, x[2] / gain, x[3] / gain, x[4] / gain, x[5] / gain)
        else:
            dp = (0.0, 0.0, 0.0, 0.0, x[0] / gain, x[1] / gain)
        new = _compose_inverse(w, dp)
        dn = new[0] * new[3] - new[1] * new[2]
        total = new[0] + new[1] + new[2] + new[3] + new[4] + new[5]
        if not (math.isfinite(total) and det_lo < dn < det_hi):
            return DEGENERATE, w, it, move
        step = _corner_move(half, w, new)
        w = new
        move = _corner_move(half, start, w)
        # A robust level converges on a weighted step (its first has unit weights).
        if (step < eps and (robust <= 0.0 or it > 1)) or move > early:
            break
    return OK, w, it, move


@_jit
def evaluate(img, mask, has_mask, grid, values, valid, offsets, has_offsets, w):  # type: ignore[no-untyped-def]
    """(rms after gain and bias, zncc) of the warped patch against the template."""
    n = grid.shape[1]
    mx = np.empty(n, dtype=np.float32)
    my = np.empty(n, dtype=np.float32)
    warped = np.empty(n, dtype=np.float32)
    ok = np.empty(n, dtype=np.bool_)
    _positions(grid, w, offsets, has_offsets, mx, my)
    _sample(img, mask, has_mask, mx, my, warped, ok)
    cnt, sw_, st_ = 0, 0.0, 0.0
    for i in range(n):
        ok[i] = ok[i] and valid[i]
        if ok[i]:
            cnt += 1
            sw_ += float(warped[i])
            st_ += values[i]
    if cnt < 3:
        return math.nan, math.nan
    mw, mt = sw_ / cnt, st_ / cnt
    sww, stt, swt = 0.0, 0.0, 0.0
    for i in range(n):
        if ok[i]:
            a, b = float(warped[i]) - mw, values[i] - mt
            sww += a * a
            stt += b * b
            swt += a * b
    zncc = swt / math.sqrt(sww * stt) if sww * stt > 0 else math.nan
    k = swt / stt if stt > 0 else 0.0
    rr = 0.0
    for i in range(n):
        if ok[i]:
            r = (float(warped[i]) - mw) - k * (values[i] - mt)
            rr += r * r
    return math.sqrt(rr / cnt), zncc


@_jit
def level_arrays(img, mask, base_u, base_v, cu, cv, half):  # type: ignore[no-untyped-def]
    """The arrays of one template level, as ``lk_template._prepare_level`` makes them.

    The ``(2 half + 1)^2`` pixels around ``(base_u, base_v)`` (the pixel nearest the centre
    ``(cu, cv)``): their values, offsets from the centre (float32), validity (the pixel and
    its four neighbours inside the image and valid), the steepest-descent images (central
    differences; zero where invalid), the normal matrix over the valid pixels, the valid
    gradients' second moments (gx gx, gx gy, gy gy) and the number of valid pixels.
    """
    H, W = img.shape
    n = 2 * half + 1
    count = n * n
    values = np.empty(count)
    grid_u = np.empty(count, dtype=np.float32)
    grid_v = np.empty(count, dtype=np.float32)
    valid = np.zeros(count, dtype=np.bool_)
    sd = np.zeros((count, 8))
    hessian = np.zeros((8, 8))
    x = np.empty(8)
    sxx = sxy = syy = 0.0
    n_valid = 0
    fu, fv = base_u - cu, base_v - cv

    def inside(r, c):  # type: ignore[no-untyped-def]
        return 0 <= r < H and 0 <= c < W and mask[r, c]

    def at(r, c):  # type: ignore[no-untyped-def]
        return np.float64(img[min(max(r, 0), H - 1), min(max(c, 0), W - 1)])

    k = 0
    for a in range(-half, half + 1):
        r = base_v + a
        for b in range(-half, half + 1):
            c = base_u + b
            xs = b + fu
            ys = a + fv
            grid_u[k] = xs
            grid_v[k] = ys
            val = at(r, c)
            values[k] = val
            ok = (
                inside(r, c)
                and inside(r, c + 1)
                and inside(r, c - 1)
                and inside(r + 1, c)
                and inside(r - 1, c)
            )
            if ok:
                gx = 0.5 * (at(r, c + 1) - at(r, c - 1))
                gy = 0.5 * (at(r + 1, c) - at(r - 1, c))
                x[0], x[1], x[2], x[3] = gx * xs, gx * ys, gy * xs, gy * ys
                x[4], x[5], x[6], x[7] = gx, gy, val, 1.0
                for i in range(8):
                    sd[k, i] = x[i]
                    for j in range(i, 8):
                        hessian[i, j] += x[i] * x[j]
                sxx += gx * gx
                sxy += gx * gy
                syy += gy * gy
                valid[k] = True
                n_valid += 1
            k += 1
    for i in range(8):
        for j in range(i):
            hessian[i, j] = hessian[j, i]
    return values, grid_u, grid_v, valid, sd, hessian, sxx, sxy, syy, n_valid
