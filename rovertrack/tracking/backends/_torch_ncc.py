"""Masked zero-mean NCC of K templates over K search windows in one batch (torch).

The score of :func:`~rovertrack.tracking.ncc.ncc_map` (Padfield's masked NCC, its formula in
:mod:`rovertrack.tracking.ncc`) for every target at once: the K windows are gathered from the
level's image by one index, and the six correlations of the formula are three grouped
``conv2d`` calls (one group per target). Masked and unmasked cases use the masked formula
(without invalid pixels it equals ``TM_CCOEFF_NORMED``). The windows, the peak and the
sub-pixel rules are :mod:`rovertrack.tracking.backends._ncc_batch`'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.backends import _ncc_batch
from rovertrack.tracking.ncc import _MIN_OVERLAP, _MIN_PIXELS, _MIN_STD, NccMatch

if TYPE_CHECKING:
    import torch

__all__ = ["ncc_batch"]


def _gather(img: torch.Tensor, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> torch.Tensor:
    """``img[rows[k, :, None], cols[k, None, :]]`` for every k: (K, R, C) (clamped indices)."""
    import torch

    H, W = img.shape
    r = torch.as_tensor(np.clip(rows, 0, H - 1), device=img.device)
    c = torch.as_tensor(np.clip(cols, 0, W - 1), device=img.device)
    return img[r[:, :, None], c[:, None, :]]


def ncc_batch(
    img: torch.Tensor,
    mask: torch.Tensor | None,
    templates: NDArray[np.float32],
    template_masks: NDArray[np.bool_],
    centres: FloatArray,
    half: FloatArray,
    *,
    min_score: float,
    ambiguity_margin: float,
) -> list[NccMatch]:
    """:func:`~rovertrack.tracking.ncc.ncc_search` of K templates (K, h, w), one per window.

    ``img`` (H, W) and ``mask`` (H, W) bool (None: all valid) are the searched level on the
    backend's device, in its dtype; ``centres`` (K, 2) and ``half`` (K, 2) are in its pixels.
    """
    import torch
    import torch.nn.functional as tnf

    K, th, tw = templates.shape
    H, W = img.shape
    win = _ncc_batch.windows(centres, half, (th, tw), (H, W))
    t_ok, textured = _ncc_batch.template_texture(templates, template_masks)
    todo = textured & ~win.outside
    idx = np.flatnonzero(todo)
    if idx.size == 0:
        return _ncc_batch.matches(
            np.zeros((K, 1, 1), np.float32), win, todo, textured, (th, tw), 0.0, 0.0
        )
    n = idx.size
    R, C = int(win.rows[idx].max()), int(win.cols[idx].max())
    rows = win.a0[idx, None] + np.arange(R + th - 1)[None, :]
    cols = win.b0[idx, None] + np.arange(C + tw - 1)[None, :]
    dev, dt = img.device, img.dtype
    I = _gather(img, rows, cols)  # noqa: E741 - the formula's name
    M = torch.ones_like(I) if mask is None else _gather(mask, rows, cols).to(dt)
    # Centre both on their valid means (the sums below cancel far less).
    i_mean = (I * M).sum(dim=(1, 2)) / M.sum(dim=(1, 2)).clamp_min(1.0)
    I0 = (I - i_mean[:, None, None]) * M
    N_np = t_ok[idx]
    T_np = np.where(N_np, templates[idx], 0.0).astype(np.float64)
    n_tpl = N_np.sum(axis=(1, 2)).astype(np.float64)
    T_np = np.where(N_np, T_np - (T_np.sum(axis=(1, 2)) / n_tpl)[:, None, None], 0.0)
    N = torch.as_tensor(N_np, device=dev).to(dt)
    T0 = torch.as_tensor(T_np, device=dev).to(dt)
    full = mask is None and bool(N_np.all())
    if full:
        # No invalid pixel: the overlap is the template's, S_T = sum T0 = 0 and S_T2 its
        # energy; the correlations left are I0 * [N, T0] and I0^2 * N.
        inputs, kernels = [I0, I0, I0 * I0], [N, T0, N]
    else:
        inputs, kernels = [M, M, M, I0, I0, I0 * I0], [N, T0, T0 * T0, N, T0, N]
    # One group (one input channel, one output) per target and sum: one grouped conv2d
    # (several outputs per group take a far slower path on the CPU).
    g = len(inputs)
    x = torch.stack(inputs, dim=1).reshape(1, g * n, *I.shape[1:])
    wk = torch.stack(kernels, dim=1).reshape(g * n, 1, th, tw)
    o = tnf.conv2d(x, wk, groups=g * n)[0].reshape(n, g, R, C)
    if full:
        cnt = torch.as_tensor(n_tpl, device=dev).to(dt)[:, None, None].expand(n, R, C)
        S_I, S_IT, S_I2 = o[:, 0], o[:, 1], o[:, 2]
        S_T = torch.zeros_like(S_I)
        S_T2 = (T0 * T0).sum(dim=(1, 2))[:, None, None].expand(n, R, C)
    else:
        cnt, S_T, S_T2 = o[:, 0].round(), o[:, 1], o[:, 2]
        S_I, S_IT, S_I2 = o[:, 3], o[:, 4], o[:, 5]
    var_I = S_I2 - S_I * S_I / cnt
    var_T = S_T2 - S_T * S_T / cnt
    score = (S_IT - S_I * S_T / cnt) / torch.sqrt(var_I * var_T)
    need = torch.as_tensor(np.maximum(_MIN_PIXELS, _MIN_OVERLAP * n_tpl) - 0.5, device=dev)
    floor = cnt * _MIN_STD**2
    bad = (cnt < need.to(dt)[:, None, None]) | ~torch.isfinite(score)
    bad |= (var_I <= floor) | (var_T <= floor)
    rr = torch.arange(R, device=dev)[None, :, None]
    cc = torch.arange(C, device=dev)[None, None, :]
    in_map = (rr < torch.as_tensor(win.rows[idx], device=dev)[:, None, None]) & (
        cc < torch.as_tensor(win.cols[idx], device=dev)[:, None, None]
    )
    bad |= ~in_map
    s = torch.where(bad, torch.nan, score.clamp(-1.0, 1.0)).to(torch.float32)
    scores = np.full((K, R, C), np.nan, dtype=np.float32)
    scores[idx] = s.cpu().numpy()
    return _ncc_batch.matches(scores, win, todo, textured, (th, tw), min_score, ambiguity_margin)
