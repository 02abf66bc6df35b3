"""Pyramidal affine Lucas-Kanade of K templates in one batch (torch).

The inverse compositional iterations of :mod:`rovertrack.tracking.lk` (the paper's eqs. 3-15:
steepest-descent images and Hessian precomputed per template and level, gain and bias fitted
with the warp, ``W <- W o dW^-1``, the per-level step limit), run for every target at once:
each iteration samples all still-iterating targets' warped grids with one bicubic
``grid_sample`` (the cubic kernel with A = -0.75 and replicated borders, as ``cv2.remap``),
solves their normal equations with one batched product (or ``torch.linalg.solve`` for the
targets that lost pixels), and stops each target by its own convergence test. Statuses and
reasons are :func:`~rovertrack.tracking.lk.track_affine`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.tracking.lk import _DET_RANGE, _EARLY_STOP, _GAIN_RANGE, _WHY, LKResult
from rovertrack.tracking.lk_template import _MIN_RCOND, _MIN_VALID_FRACTION, AffineTemplate

if TYPE_CHECKING:
    import torch

__all__ = ["TemplateBatch", "stack_templates", "track_batch"]

OK, OUTSIDE, SINGULAR, DIVERGED, DEGENERATE = 0, 1, 2, 3, 4

_STATUS = {OUTSIDE: "outside_image", SINGULAR: "singular", DIVERGED: "diverged"}


@dataclass(frozen=True, eq=False)
class _LevelBatch:
    """One level of K templates; templates of several sizes are padded to the largest N with
    invalid pixels (which every sum leaves out)."""

    half: torch.Tensor  # (K,) template half sizes at the level
    grid: torch.Tensor  # (K, N, 3) homogeneous offsets (u, v, 1) at the level
    values: torch.Tensor  # (K, N)
    valid: torch.Tensor  # (K, N) bool
    n_valid: torch.Tensor  # (K,) long
    sd: tuple[torch.Tensor, torch.Tensor]  # (K, N, 8) affine, (K, N, 4) translation
    hessian: tuple[torch.Tensor, torch.Tensor]
    h_inv: tuple[torch.Tensor, torch.Tensor]
    min_valid: torch.Tensor  # (K,) fewest valid samples of a step


@dataclass(frozen=True, eq=False)
class TemplateBatch:
    """K affine templates with the same number of levels stacked on a device (made once per
    template set).

    Attributes
    ----------
    templates : tuple of AffineTemplate
    usable : (K, levels) ndarray of bool
    """

    templates: tuple[AffineTemplate, ...]
    usable: NDArray[np.bool_]
    levels: tuple[_LevelBatch, ...]
    device: Any
    dtype: Any


def _padded(arrays: list[NDArray[Any]], n: int, fill: float = 0.0) -> NDArray[Any]:
    """Stack arrays whose first axis is at most ``n`` long, padded with ``fill`` to ``n``."""
    out = np.full((len(arrays), n, *arrays[0].shape[1:]), fill, dtype=arrays[0].dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return out


def stack_templates(
    templates: Sequence[AffineTemplate], device: torch.device, dtype: torch.dtype
) -> TemplateBatch:
    """Stack the precomputed levels of K templates (checked to share their number of levels;
    their sizes may differ)."""
    import torch

    def t(arrays: NDArray[Any] | list[Any], dt: Any = dtype) -> torch.Tensor:
        return torch.as_tensor(np.asarray(arrays), device=device).to(dt)

    levels = []
    for k in range(templates[0].levels):
        lvs = [tpl._levels[k] for tpl in templates]
        n = max(lv.valid.size for lv in lvs)
        # NaN inverses (unusable levels) never run; zeros keep them out of the products.
        h_inv = [np.nan_to_num(lv.h_inv[0]) for lv in lvs]
        h_inv_t = [np.nan_to_num(lv.h_inv[1]) for lv in lvs]
        grids = [np.vstack([lv.grid, np.ones((1, lv.grid.shape[1]), np.float32)]).T for lv in lvs]
        grid = _padded(grids, n)
        grid[:, :, 2] = 1.0
        levels.append(
            _LevelBatch(
                half=t([float(lv.half) for lv in lvs]),
                grid=t(grid),
                values=t(_padded([lv.values for lv in lvs], n)),
                valid=t(_padded([lv.valid for lv in lvs], n), torch.bool),
                n_valid=torch.as_tensor([lv.n_valid for lv in lvs], device=device),
                sd=(t(_padded([lv.sd for lv in lvs], n)), t(_padded([lv.sd_t for lv in lvs], n))),
                hessian=(t([lv.hessian for lv in lvs]), t([lv.hessian_t for lv in lvs])),
                h_inv=(t(h_inv), t(h_inv_t)),
                min_valid=t([float(max(_MIN_VALID_FRACTION * lv.valid.size, 9)) for lv in lvs]),
            )
        )
    usable = np.array([tpl.usable for tpl in templates], dtype=np.bool_).reshape(len(templates), -1)
    return TemplateBatch(tuple(templates), usable, tuple(levels), device, dtype)


@dataclass(frozen=True, eq=False)
class _Frame:
    """One level's image and the constants of sampling it (made once per level)."""

    img: torch.Tensor  # (1, 1, H, W)
    support: torch.Tensor | None  # (H, W) bool, or None when every pixel is valid
    scale: torch.Tensor  # (2, 3): [A | t] in pixels -> in grid_sample's [-1, 1] coordinates
    shift: torch.Tensor  # (2, 1)
    lo: torch.Tensor  # (2,) the bounds of a sample whose 4x4 support is inside, [-1, 1] units
    hi: torch.Tensor
    inv: torch.Tensor  # (2,) [-1, 1] units -> pixels


def _frame(img: torch.Tensor, support: torch.Tensor | None, dtype: torch.dtype) -> _Frame:
    import torch

    H, W = img.shape[-2:]
    dev = img.device
    s = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)], dtype=dtype, device=dev)
    return _Frame(
        img=img,
        support=support,
        scale=s[:, None].expand(2, 3).clone(),
        shift=torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]], dtype=dtype, device=dev),
        lo=s - 1.0,
        hi=torch.tensor([W - 2.0, H - 2.0], dtype=dtype, device=dev) * s - 1.0,
        inv=1.0 / s,
    )


def _sample(fr: _Frame, W: torch.Tensor, grid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bicubic samples of the level at ``W [x, 1]`` for the homogeneous offsets ``grid``
    (k, N, 3) of each row (``W`` = [A | t] (k, 2, 3), level pixels), and whether each sample's
    4x4 support is inside the image and valid (``support[v, u]``: that of
    [u, u+1) x [v, v+1)). The warp is scaled to grid_sample's [-1, 1] coordinates first, so
    the (k, N, 2) positions are one batched product."""
    import torch
    import torch.nn.functional as tnf

    g = torch.matmul(grid, (W * fr.scale + fr.shift).transpose(1, 2))
    warped = tnf.grid_sample(fr.img, g[None], mode="bicubic", padding_mode="border",
                             align_corners=True)  # fmt: skip
    ok = ((g >= fr.lo) & (g < fr.hi)).all(dim=-1)
    if fr.support is not None:
        H, Wd = fr.support.shape
        px = torch.floor((g + 1.0) * fr.inv).long()
        u0, v0 = px[..., 0].clamp(0, Wd - 1), px[..., 1].clamp(0, H - 1)
        ok &= fr.support[v0, u0]
    return warped[0, 0], ok


def _compose_inverse(W: torch.Tensor, dp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``W o dW^-1`` for warps ``W`` = [A | t] (k, 2, 3) and steps dp (k, 6)
    (:func:`rovertrack.tracking._lk_jit.compose_inverse`), and whether ``I + D`` was invertible
    with a positive determinant (the rows where it was not are NaN). Closed form: the batched
    LAPACK inverse costs ~0.7 ms a call on the CPU."""
    import torch

    p0, p1, p2, p3 = dp[:, 0], dp[:, 1], dp[:, 2], dp[:, 3]
    det = (1.0 + p0) * (1.0 + p3) - p1 * p2
    good = det > 0
    inv = torch.stack([1.0 + p3, -p1, -p2, 1.0 + p0], dim=1).reshape(-1, 2, 2) / det[:, None, None]
    A = torch.matmul(W[:, :, :2], inv)
    t = W[:, :, 2:] - torch.matmul(A, dp[:, 4:, None])
    new = torch.cat([A, t], dim=2)
    return torch.where(good[:, None, None], new, torch.nan), good


def _corner_moves(corners: torch.Tensor, W0: torch.Tensor, W1: torch.Tensor) -> torch.Tensor:
    """Largest displacement of a template corner between warps ``W0`` and ``W1`` (each
    (k, 2, 3) or (m, k, 2, 3)), per row (:func:`rovertrack.tracking._lk_jit.corner_move`)."""
    import torch

    d = torch.matmul(W1 - W0, corners)
    return torch.sqrt((d * d).sum(dim=-2).amax(dim=-1))


def _level(
    lv: _LevelBatch,
    sel: torch.Tensor,
    fr: _Frame,
    start: torch.Tensor,
    affine: bool,
    max_iterations: int,
    eps: float,
    early: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The iterations of one level for the targets ``sel`` from ``start`` [A | t] (k, 2, 3):
    (codes, warps (k, 2, 3), iterations, moves), as
    :func:`rovertrack.tracking._lk_jit.level_loop`.

    Every target of the working set steps at once; finished ones are frozen (their rows kept
    but not updated) and dropped from the set when they are a quarter of it."""
    import torch

    j = 0 if affine else 1
    k, dev, dt = start.shape[0], start.device, start.dtype
    unit = torch.tensor([[-1.0, 1.0, 1.0, -1.0], [-1.0, -1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]],
                        dtype=dt, device=dev)  # fmt: skip
    last = torch.tensor([[0.0] * 4, [0.0] * 4, [1.0] * 4], dtype=dt, device=dev)
    corners = lv.half[sel][:, None, None] * unit + last  # (k, 3, 4)
    min_valid = lv.min_valid[sel]
    # The working set's arrays, and where each row's answer goes (rows of the outputs).
    rows = torch.arange(k, device=dev)
    if sel.numel() == lv.valid.shape[0]:  # every template (sel is sorted): no copies
        grid, values, valid, n_valid = lv.grid, lv.values, lv.valid, lv.n_valid
        sd, hess, h_inv = lv.sd[j], lv.hessian[j], lv.h_inv[j]
    else:
        grid, values, valid, n_valid = lv.grid[sel], lv.values[sel], lv.valid[sel], lv.n_valid[sel]
        sd, hess, h_inv = lv.sd[j][sel], lv.hessian[j][sel], lv.h_inv[j][sel]
    W0 = start
    W = start.clone()
    code = torch.zeros(k, dtype=torch.long, device=dev)
    its = torch.zeros(k, dtype=torch.long, device=dev)
    move = torch.zeros(k, dtype=dt, device=dev)
    out_w, out_code = start.clone(), code.clone()
    out_its, out_move = its.clone(), move.clone()
    active = torch.ones(k, dtype=torch.bool, device=dev)

    def flush() -> None:
        out_w[rows], out_code[rows], out_its[rows], out_move[rows] = W, code, its, move

    for _ in range(max_iterations):
        n_active = int(active.sum())
        if n_active == 0:
            break
        if n_active < 0.75 * active.numel():
            flush()
            keep = torch.nonzero(active).squeeze(1)
            rows, grid, values, valid = rows[keep], grid[keep], values[keep], valid[keep]
            sd, hess, h_inv, n_valid = sd[keep], hess[keep], h_inv[keep], n_valid[keep]
            corners, min_valid = corners[keep], min_valid[keep]
            W0, W, code, its = W0[keep], W[keep], code[keep], its[keep]
            move, active = move[keep], active[keep]
        its += active
        warped, ok = _sample(fr, W, grid)
        ok &= valid
        cnt = ok.sum(dim=1)
        outside = cnt < min_valid
        e = torch.where(ok, warped - values, 0.0)
        b = torch.bmm(e[:, None, :], sd)[:, 0]
        x = (h_inv * b[:, None, :]).sum(dim=2)
        singular = torch.zeros_like(outside)
        part = torch.nonzero((cnt != n_valid) & ~outside & active).squeeze(1)
        if part.numel():
            drop = (valid[part] & ~ok[part]).to(dt)
            sdp = sd[part]
            Hm = hess[part] - torch.bmm(sdp.transpose(1, 2) * drop[:, None, :], sdp)
            ev = torch.linalg.eigvalsh(Hm)
            good = (ev[:, -1] > 0) & (ev[:, 0] / ev[:, -1] >= _MIN_RCOND)
            eye = torch.eye(Hm.shape[-1], dtype=dt, device=dev).expand_as(Hm)
            safe = torch.where(good[:, None, None], Hm, eye)
            x[part] = torch.linalg.solve(safe, b[part])
            singular[part] = ~good
        gain = 1.0 + x[:, -2]
        diverged = ~torch.isfinite(gain)
        gain = gain.clamp(_GAIN_RANGE[0], _GAIN_RANGE[1])
        if affine:
            dp = x[:, :6] / gain[:, None]
        else:
            dp = torch.nn.functional.pad(x[:, :2] / gain[:, None], (4, 0))
        W_new, invertible = _compose_inverse(W, dp)
        dn = W_new[:, 0, 0] * W_new[:, 1, 1] - W_new[:, 0, 1] * W_new[:, 1, 0]
        finite = invertible & torch.isfinite(W_new).all(dim=2).all(dim=1)
        degenerate = ~(finite & (dn > _DET_RANGE[0]) & (dn < _DET_RANGE[1]))
        fail = torch.where(degenerate, DEGENERATE, OK)
        fail = torch.where(diverged, DIVERGED, fail)
        fail = torch.where(singular, SINGULAR, fail)
        fail = torch.where(outside, OUTSIDE, fail)
        stepped = (fail == OK) & active
        step, moved = _corner_moves(corners, torch.stack([W, W0]), W_new).unbind(0)
        W = torch.where(stepped[:, None, None], W_new, W)
        move = torch.where(stepped, moved, move)
        code = torch.where(active, fail, code)
        active &= ~((fail != OK) | (step < eps) | (moved > early))
    flush()
    return out_code, out_w, out_its, out_move


def _evaluate(
    lv: _LevelBatch, sel: torch.Tensor, fr: _Frame, W: torch.Tensor
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(rms after gain and bias, zncc) per target at level 0 (:func:`~._lk_jit.evaluate`)."""
    import torch

    warped, ok = _sample(fr, W, lv.grid[sel])
    ok &= lv.valid[sel]
    values = lv.values[sel]
    okf = ok.to(W.dtype)
    cnt = okf.sum(dim=1)
    mw = (warped * okf).sum(dim=1) / cnt.clamp_min(1.0)
    mt = (values * okf).sum(dim=1) / cnt.clamp_min(1.0)
    a = (warped - mw[:, None]) * okf
    b = (values - mt[:, None]) * okf
    sww, stt, swt = (a * a).sum(dim=1), (b * b).sum(dim=1), (a * b).sum(dim=1)
    prod = sww * stt
    zncc = torch.where(prod > 0, swt / torch.sqrt(prod), torch.nan)
    kk = torch.where(stt > 0, swt / stt, 0.0)
    r = (a - kk[:, None] * b) * okf
    rms = torch.sqrt((r * r).sum(dim=1) / cnt)
    few = cnt < 3
    rms = torch.where(few, torch.nan, rms)
    zncc = torch.where(few, torch.nan, zncc)
    return rms.double().cpu().numpy(), zncc.double().cpu().numpy()


def track_batch(
    batch: TemplateBatch,
    images: Sequence[torch.Tensor],
    supports: Sequence[torch.Tensor | None],
    warps0: NDArray[np.float64],
    *,
    max_iterations: int,
    eps_px: float,
    coarse_eps_px: float,
    step_limit_px: float,
    affine: bool,
) -> list[LKResult]:
    """:func:`~rovertrack.tracking.lk.track_affine` for every template of ``batch``.

    ``images[k]`` (1, 1, H_k, W_k) and ``supports[k]`` (H_k, W_k) bool (None: every sample's
    support valid) are the pyramid's levels; ``warps0`` (K, 2, 3) level-0 warps.
    """
    import torch

    K, L = batch.usable.shape
    dev, dt = batch.device, batch.dtype
    A = warps0[:, :, :2].reshape(K, 4).copy()
    t0 = warps0[:, :, 2].copy()
    iterations = np.zeros(K, dtype=np.int64)
    failed: dict[int, tuple[str, str]] = {}
    limited: list[list[str]] = [[] for _ in range(K)]
    limited_levels: list[list[int]] = [[] for _ in range(K)]
    for i in np.flatnonzero(~batch.usable[:, 0]).tolist():
        failed[i] = ("singular", "level 0: the template has no texture (or too few pixels)")
    for k in range(L - 1, -1, -1):
        run = batch.usable[:, k].copy()
        run[list(failed)] = False
        idx = np.flatnonzero(run)
        if idx.size == 0:
            continue
        start = np.hstack([A[idx], t0[idx] / 2.0**k])
        start_w = np.stack([start[:, [0, 1, 4]], start[:, [2, 3, 5]]], axis=1)
        sel = torch.as_tensor(idx, device=dev)
        fr = _frame(images[k], supports[k], dt)
        code_t, w_t, it_t, move_t = _level(
            batch.levels[k], sel, fr, torch.as_tensor(start_w, device=dev).to(dt), affine,
            int(max_iterations), eps_px if k == 0 else coarse_eps_px, _EARLY_STOP * step_limit_px,
        )  # fmt: skip
        code, w3 = code_t.cpu().numpy(), w_t.double().cpu().numpy()
        w = np.hstack([w3[:, 0, :2], w3[:, 1, :2], w3[:, :, 2]])
        its, move = it_t.cpu().numpy(), move_t.double().cpu().numpy()
        iterations[idx] += its
        for m in np.flatnonzero(code != OK).tolist():
            i, c = int(idx[m]), int(code[m])
            if c == DEGENERATE:
                failed[i] = ("diverged", f"level {k}: the warp degenerated")
            elif k == 0 or c == DIVERGED:
                failed[i] = (_STATUS[c], f"level {k}: {_WHY[_STATUS[c]]}")
            else:  # a coarse level without enough valid pixels is skipped
                w[m], move[m] = start[m], 0.0
        for m in np.flatnonzero(move > step_limit_px).tolist():
            i = int(idx[m])
            limited[i].append(f"level {k}: corners moved {move[m]:.2f} px > {step_limit_px:g} px")
            limited_levels[i].append(k)
            w[m] = start[m]
        keep = np.array([int(i) not in failed for i in idx], dtype=np.bool_)
        A[idx[keep]] = w[keep, :4]
        t0[idx[keep]] = w[keep, 4:] * 2.0**k
    good = np.array([i not in failed for i in range(K)], dtype=np.bool_)
    rms, zncc = np.full(K, math.nan), np.full(K, math.nan)
    gi = np.flatnonzero(good)
    if gi.size:
        final = np.stack([np.column_stack([A[gi, :2], t0[gi, 0]]),
                          np.column_stack([A[gi, 2:], t0[gi, 1]])], axis=1)  # fmt: skip
        rms[gi], zncc[gi] = _evaluate(
            batch.levels[0], torch.as_tensor(gi, device=dev), _frame(images[0], supports[0], dt),
            torch.as_tensor(final, device=dev).to(dt),
        )  # fmt: skip
    out: list[LKResult] = []
    for i in range(K):
        it = int(iterations[i])
        if i in failed:
            status, reason = failed[i]
            out.append(LKResult(status, reason, warps0[i].copy(), it, math.nan, math.nan))  # type: ignore[arg-type]
            continue
        warp = np.array([[A[i, 0], A[i, 1], t0[i, 0]], [A[i, 2], A[i, 3], t0[i, 1]]])
        if limited[i]:
            reason = "; ".join(limited[i]) + ", kept the previous warp"
            out.append(
                LKResult("step_limit", reason, warp, it, float(rms[i]), float(zncc[i]),
                         tuple(limited_levels[i]))
            )  # fmt: skip
        else:
            out.append(LKResult("ok", "", warp, it, float(rms[i]), float(zncc[i])))
    return out
