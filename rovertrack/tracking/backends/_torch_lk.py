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
    half: int
    grid: torch.Tensor  # (K, N, 2) offsets (u, v) at the level
    values: torch.Tensor  # (K, N)
    valid: torch.Tensor  # (K, N) bool
    n_valid: torch.Tensor  # (K,) long
    sd: tuple[torch.Tensor, torch.Tensor]  # (K, N, 8) affine, (K, N, 4) translation
    hessian: tuple[torch.Tensor, torch.Tensor]
    h_inv: tuple[torch.Tensor, torch.Tensor]
    min_valid: float


@dataclass(frozen=True, eq=False)
class TemplateBatch:
    """K affine templates of one layout stacked on a device (made once per template set).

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


def stack_templates(
    templates: Sequence[AffineTemplate], device: torch.device, dtype: torch.dtype
) -> TemplateBatch:
    """Stack the precomputed levels of K templates (checked to share one layout)."""
    import torch

    def t(arrays: list[Any], dt: Any = dtype) -> torch.Tensor:
        return torch.as_tensor(np.stack(arrays), device=device).to(dt)

    levels = []
    for k in range(templates[0].levels):
        lvs = [tpl._levels[k] for tpl in templates]
        # NaN inverses (unusable levels) never run; zeros keep them out of the products.
        h_inv = [np.nan_to_num(lv.h_inv[0]) for lv in lvs]
        h_inv_t = [np.nan_to_num(lv.h_inv[1]) for lv in lvs]
        size = lvs[0].valid.size
        levels.append(
            _LevelBatch(
                half=lvs[0].half,
                grid=t([lv.grid.T for lv in lvs]),
                values=t([lv.values for lv in lvs]),
                valid=t([lv.valid for lv in lvs], torch.bool),
                n_valid=torch.as_tensor([lv.n_valid for lv in lvs], device=device),
                sd=(t([lv.sd for lv in lvs]), t([lv.sd_t for lv in lvs])),
                hessian=(t([lv.hessian for lv in lvs]), t([lv.hessian_t for lv in lvs])),
                h_inv=(t(h_inv), t(h_inv_t)),
                min_valid=float(max(_MIN_VALID_FRACTION * size, 9)),
            )
        )
    usable = np.array([tpl.usable for tpl in templates], dtype=np.bool_).reshape(len(templates), -1)
    return TemplateBatch(tuple(templates), usable, tuple(levels), device, dtype)


def _sample(
    img: torch.Tensor,
    support: torch.Tensor | None,
    A: torch.Tensor,
    t: torch.Tensor,
    grid: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bicubic samples of ``img`` (1, 1, H, W) at ``A x + t`` for the offsets ``grid``
    (k, N, 2) of each row (A (k, 2, 2), t (k, 2), level pixels), and whether each sample's
    4x4 support is inside the image and valid (``support[v, u]``: that of
    [u, u+1) x [v, v+1)). The warp is scaled to grid_sample's [-1, 1] coordinates first, so
    the (k, N, 2) positions are made in one pass."""
    import torch
    import torch.nn.functional as tnf

    H, W = img.shape[-2:]
    scale = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)], dtype=A.dtype, device=A.device)
    An = A * scale[None, :, None]
    tn = t * scale - 1.0
    g = grid[..., 0:1] * An[:, None, :, 0] + grid[..., 1:2] * An[:, None, :, 1] + tn[:, None, :]
    warped = tnf.grid_sample(
        img, g[None], mode="bicubic", padding_mode="border", align_corners=True
    )
    lo = torch.tensor([1.0, 1.0], dtype=A.dtype, device=A.device) * scale - 1.0
    hi = torch.tensor([W - 2.0, H - 2.0], dtype=A.dtype, device=A.device) * scale - 1.0
    ok = ((g >= lo) & (g < hi)).all(dim=-1)
    if support is not None:
        x = (g[..., 0] + 1.0) / scale[0]
        y = (g[..., 1] + 1.0) / scale[1]
        u0 = torch.floor(x).clamp(0, W - 1).long()
        v0 = torch.floor(y).clamp(0, H - 1).long()
        ok &= support[v0, u0]
    return warped[0, 0], ok


def _compose_inverse(
    A: torch.Tensor, t: torch.Tensor, dp: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``W o dW^-1`` for warps (A (k, 2, 2), t (k, 2)) and steps dp (k, 6)
    (:func:`rovertrack.tracking._lk_jit.compose_inverse`; NaN where ``I + D`` is not invertible
    with a positive determinant)."""
    import torch

    p0, p1, p2, p3 = dp[:, 0], dp[:, 1], dp[:, 2], dp[:, 3]
    det = (1.0 + p0) * (1.0 + p3) - p1 * p2
    inv = torch.stack([1.0 + p3, -p1, -p2, 1.0 + p0], dim=1).reshape(-1, 2, 2)
    inv = torch.where((det > 0)[:, None, None], inv / det[:, None, None], torch.nan)
    A_new = A @ inv
    t_new = t - (A_new @ dp[:, 4:, None])[..., 0]
    return A_new, t_new


def _corners(half: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """The template's corners (+-half, +-half) as a (2, 4) tensor."""
    import torch

    h = float(half)
    return torch.tensor([[-h, h, h, -h], [-h, -h, h, h]], dtype=dtype, device=device)


def _corner_move(
    corners: torch.Tensor, A0: torch.Tensor, t0: torch.Tensor, A1: torch.Tensor, t1: torch.Tensor
) -> torch.Tensor:
    """Largest displacement of a template corner between two warps, per row
    (:func:`rovertrack.tracking._lk_jit.corner_move`)."""
    import torch

    d = (A1 - A0) @ corners + (t1 - t0)[:, :, None]
    return torch.sqrt((d * d).sum(dim=1).max(dim=1).values)


def _level(
    lv: _LevelBatch,
    sel: torch.Tensor,
    img: torch.Tensor,
    support: torch.Tensor | None,
    start: torch.Tensor,
    affine: bool,
    max_iterations: int,
    eps: float,
    early: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The iterations of one level for the targets ``sel`` from ``start`` (k, 6):
    (codes, warps (k, 6), iterations, moves), as :func:`rovertrack.tracking._lk_jit.level_loop`.

    Every target of the working set steps at once; finished ones are frozen (their rows kept
    but not updated) and dropped from the set when they are a quarter of it."""
    import torch

    j = 0 if affine else 1
    k, dev, dt = start.shape[0], start.device, start.dtype
    corners = _corners(lv.half, dt, dev)
    # The working set's arrays, and where each row's answer goes (rows of the outputs).
    rows = torch.arange(k, device=dev)
    grid, values, valid = lv.grid[sel], lv.values[sel], lv.valid[sel]
    sd, hess, h_inv, n_valid = lv.sd[j][sel], lv.hessian[j][sel], lv.h_inv[j][sel], lv.n_valid[sel]
    A0, t0 = start[:, :4].reshape(-1, 2, 2), start[:, 4:]
    A, t = A0.clone(), t0.clone()
    code = torch.zeros(k, dtype=torch.long, device=dev)
    its = torch.zeros(k, dtype=torch.long, device=dev)
    move = torch.zeros(k, dtype=dt, device=dev)
    out_w, out_code = start.clone(), code.clone()
    out_its, out_move = its.clone(), move.clone()
    active = torch.ones(k, dtype=torch.bool, device=dev)

    def flush() -> None:
        out_w[rows] = torch.cat([A.reshape(-1, 4), t], dim=1)
        out_code[rows], out_its[rows], out_move[rows] = code, its, move

    for _ in range(max_iterations):
        n_active = int(active.sum())
        if n_active == 0:
            break
        if n_active < 0.75 * active.numel():
            flush()
            keep = torch.nonzero(active).squeeze(1)
            rows, grid, values, valid = rows[keep], grid[keep], values[keep], valid[keep]
            sd, hess, h_inv = sd[keep], hess[keep], h_inv[keep]
            n_valid, A0, t0, A, t = n_valid[keep], A0[keep], t0[keep], A[keep], t[keep]
            code, its, move, active = code[keep], its[keep], move[keep], active[keep]
        its += active
        warped, ok = _sample(img, support, A, t, grid)
        ok &= valid
        cnt = ok.sum(dim=1)
        outside = cnt < lv.min_valid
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
        ncol = x.shape[1]
        gain = 1.0 + x[:, ncol - 2]
        diverged = ~torch.isfinite(gain)
        gain = gain.clamp(_GAIN_RANGE[0], _GAIN_RANGE[1])
        if affine:
            dp = x[:, :6] / gain[:, None]
        else:
            dp = torch.zeros((x.shape[0], 6), dtype=dt, device=dev)
            dp[:, 4:] = x[:, :2] / gain[:, None]
        A_new, t_new = _compose_inverse(A, t, dp)
        dn = A_new[:, 0, 0] * A_new[:, 1, 1] - A_new[:, 0, 1] * A_new[:, 1, 0]
        finite = torch.isfinite(A_new.sum(dim=(1, 2)) + t_new.sum(dim=1))
        degenerate = ~(finite & (dn > _DET_RANGE[0]) & (dn < _DET_RANGE[1]))
        fail = torch.full_like(code, OK)
        for cond, c in ((degenerate, DEGENERATE), (diverged, DIVERGED), (singular, SINGULAR)):
            fail = torch.where(cond, c, fail)
        fail = torch.where(outside, OUTSIDE, fail)
        stepped = (fail == OK) & active
        step = _corner_move(corners, A, t, A_new, t_new)
        moved = _corner_move(corners, A0, t0, A_new, t_new)
        A = torch.where(stepped[:, None, None], A_new, A)
        t = torch.where(stepped[:, None], t_new, t)
        move = torch.where(stepped, moved, move)
        code = torch.where(active, fail, code)
        done = (fail != OK) | (step < eps) | (moved > early)
        active &= ~done
    flush()
    return out_code, out_w, out_its, out_move


def _evaluate(
    lv: _LevelBatch, sel: torch.Tensor, img: torch.Tensor, support: torch.Tensor | None,
    w: torch.Tensor,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """(rms after gain and bias, zncc) per target at level 0 (:func:`~._lk_jit.evaluate`)."""
    import torch

    A = w[:, :4].reshape(-1, 2, 2)
    warped, ok = _sample(img, support, A, w[:, 4:], lv.grid[sel])
    ok &= lv.valid[sel]
    values = lv.values[sel]
    okf = ok.to(w.dtype)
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
        sel = torch.as_tensor(idx, device=dev)
        code_t, w_t, it_t, move_t = _level(
            batch.levels[k], sel, images[k], supports[k], torch.as_tensor(start, device=dev).to(dt),
            affine, int(max_iterations), eps_px if k == 0 else coarse_eps_px,
            _EARLY_STOP * step_limit_px,
        )  # fmt: skip
        code, w = code_t.cpu().numpy(), w_t.double().cpu().numpy()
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
        final = torch.as_tensor(np.hstack([A[gi], t0[gi]]), device=dev).to(dt)
        rms[gi], zncc[gi] = _evaluate(
            batch.levels[0], torch.as_tensor(gi, device=dev), images[0], supports[0], final
        )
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
