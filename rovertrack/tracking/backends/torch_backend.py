"""The torch backend: the batched stages on torch tensors (CPU or CUDA), with kornia.

* pyramid: cv2.pyrDown's 5x5 binomial filter with its reflect-101 border, evaluated at every
  second row and column (:func:`_pyrdown`; ``kornia.geometry.transform.pyrdown`` resamples
  bilinearly to ``floor(H / 2)`` instead, which breaks the numpy path's pixel mapping
  ``p_k = p_0 / 2**k``); validity masks eroded 5x5 by a max pool;
* template warps: ``kornia.geometry.transform.warp_affine`` of all K sources in one batch;
* NCC: :mod:`~rovertrack.tracking.backends._torch_ncc`; LK:
  :mod:`~rovertrack.tracking.backends._torch_lk`.

float32 by default (the GPU's type); float64 on request, for comparisons with the numpy path.
This module imports torch: import it only through
:func:`rovertrack.tracking.backends.get_backend`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ConfigError, ShapeError
from rovertrack.tracking.backends import _torch_lk, _torch_ncc
from rovertrack.tracking.backends.base import (
    BackendPyramid,
    check_batch_templates,
    check_half_sizes,
    check_maps,
    check_targets,
    check_warps,
)
from rovertrack.tracking.backends.numpy_backend import check_level, check_sources, check_templates
from rovertrack.tracking.lk import AffineTemplate, LKResult
from rovertrack.tracking.ncc import NccMatch
from rovertrack.tracking.pyramid import as_image, as_mask

__all__ = ["MERGE_MAX_ROWS", "TorchBackend", "TorchPyramid"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}
# Template sets whose stacked tensors are kept (a batch holds the templates, so the ids of a
# cached key are never reused while it is cached).
_CACHED_SETS = 8
#: Most rows (template sets x targets) that :meth:`TorchBackend.track_affine_sets` merges into
#: one batch on the CPU by default (the crossover measured by bench/bench_backends.py).
MERGE_MAX_ROWS = 384


@dataclass(eq=False)
class TorchPyramid:
    """A pyramid on a device: levels (1, 1, H_k, W_k) and masks (H_k, W_k) bool."""

    images: list[torch.Tensor]
    masks: list[torch.Tensor]
    all_valid: bool
    _supports: dict[int, torch.Tensor | None] = field(default_factory=dict, repr=False)

    @property
    def levels(self) -> int:
        """Number of levels."""
        return len(self.images)

    @property
    def shapes(self) -> tuple[tuple[int, int], ...]:
        """(H_k, W_k) of every level."""
        return tuple((int(im.shape[-2]), int(im.shape[-1])) for im in self.images)

    def numpy(self) -> tuple[list[NDArray[np.float32]], list[NDArray[np.bool_]]]:
        """The levels (float32) and masks as numpy arrays (copied to the host)."""
        imgs = [np.asarray(im[0, 0].float().cpu().numpy(), dtype=np.float32) for im in self.images]
        return imgs, [np.asarray(m.cpu().numpy(), dtype=np.bool_) for m in self.masks]

    def support(self, k: int) -> torch.Tensor | None:
        """``s[v, u]``: whether mask[v - 1 .. v + 2, u - 1 .. u + 2] is all valid (zero
        outside), the 4x4 support of a bicubic sample in [u, u+1) x [v, v+1); None when every
        pixel is valid (the bounds test alone decides)."""
        import torch.nn.functional as tnf

        if self.all_valid:
            return None
        if k not in self._supports:
            bad = (~self.masks[k]).to(torch.float32)[None, None]
            bad = tnf.pad(bad, (1, 2, 1, 2), value=1.0)
            self._supports[k] = tnf.max_pool2d(bad, 4, stride=1)[0, 0] == 0
        return self._supports[k]


def _pyrdown(x: torch.Tensor) -> torch.Tensor:
    """``cv2.pyrDown`` of an (H, W) tensor: the 5x5 binomial filter (1 4 6 4 1)^2 / 256 with a
    reflect-101 border, at every second row and column ((H + 1) // 2 x (W + 1) // 2).

    Separable, and evaluated at the kept pixels only: ten strided slices. (A convolution,
    ``kornia.filters.filter2d``, computes all H x W outputs and, on the CPU, unfolds the image
    into 25 copies first: ~130 ms a 1024x1024 level against ~2 ms; docs/benchmarks.md.)
    """
    import torch.nn.functional as tnf

    H, W = x.shape
    Ho, Wo = (H + 1) // 2, (W + 1) // 2
    p = tnf.pad(x[None, None], (2, 2, 2, 2), mode="reflect")[0, 0]
    taps = (1.0, 4.0, 6.0, 4.0, 1.0)
    v = p[0 : 2 * Ho - 1 : 2].clone()
    for i, c in enumerate(taps[1:], start=1):
        v.add_(p[i : i + 2 * Ho - 1 : 2], alpha=c)
    h = v[:, 0 : 2 * Wo - 1 : 2].clone()
    for i, c in enumerate(taps[1:], start=1):
        h.add_(v[:, i : i + 2 * Wo - 1 : 2], alpha=c)
    return h.mul_(1.0 / 256.0)


class TorchBackend:
    """The batched stages on ``device`` in ``dtype`` (see the module docstring).

    Parameters
    ----------
    device : str, optional
        ``"cpu"``, ``"cuda"``, ``"cuda:N"``; default: CUDA when ``torch.cuda.is_available()``,
        else the CPU.
    dtype : {"float32", "float64"}
    """

    name = "torch"

    def __init__(self, *, device: str | None = None, dtype: str = "float32") -> None:
        if dtype not in _DTYPES:
            msg = f"dtype: expected one of {sorted(_DTYPES)}, got {dtype!r}"
            raise ConfigError(msg)
        if device is None:
            device = "cuda" if torch.cuda.is_available() else "cpu"
        try:
            dev = torch.device(device)
        except (RuntimeError, TypeError) as err:
            msg = f"device: expected 'cpu', 'cuda' or 'cuda:N', got {device!r}"
            raise ConfigError(msg) from err
        if dev.type == "cuda" and not torch.cuda.is_available():
            msg = f"device: {device!r} asked for, but torch sees no CUDA device; use 'cpu'"
            raise ConfigError(msg)
        if dev.type not in ("cpu", "cuda"):
            msg = f"device: expected 'cpu', 'cuda' or 'cuda:N', got {device!r}"
            raise ConfigError(msg)
        self.device = dev
        self.dtype = _DTYPES[dtype]
        self._batches: dict[tuple[int, ...], _torch_lk.TemplateBatch] = {}

    def __repr__(self) -> str:
        return f"TorchBackend(device={str(self.device)!r}, dtype={str(self.dtype)[6:]!r})"

    # ------------------------------------------------------------------ pyramid
    def pyramid(
        self, image: NDArray[Any], levels: int, *, mask: NDArray[np.bool_] | None = None
    ) -> TorchPyramid:
        """:func:`~rovertrack.tracking.pyramid.build_pyramid` on the device.

        Parameters
        ----------
        image : (H, W) ndarray
        levels : int, >= 1
        mask : (H, W) ndarray of bool, optional
            True where valid; non-finite pixels are invalid (and read as 0).
        """
        import torch.nn.functional as tnf

        if not isinstance(levels, int | np.integer) or isinstance(levels, bool) or levels < 1:
            msg = f"levels: expected an integer >= 1, got {levels!r}"
            raise ValueError(msg)
        img = as_image(image)
        H, W = img.shape
        if levels > 1 and min(H, W) < 3 * 2 ** (levels - 2):
            msg = f"image: {W}x{H} is too small for {levels} pyramid levels (3 px at the last)"
            raise ShapeError(msg)
        finite = np.isfinite(img)
        valid = finite if mask is None else as_mask(mask, img.shape) & finite
        all_valid = bool(valid.all())
        if not bool(finite.all()):
            img = np.where(finite, img, np.float32(0.0))
        x = torch.as_tensor(img, device=self.device).to(self.dtype)
        m = torch.as_tensor(valid, device=self.device)
        images, masks = [x], [m]
        for _ in range(1, int(levels)):
            images.append(_pyrdown(images[-1]))
            if all_valid:
                masks.append(torch.ones(images[-1].shape, dtype=torch.bool, device=self.device))
            else:
                bad = (~masks[-1]).to(torch.float32)[None, None]
                eroded = tnf.max_pool2d(bad, 5, stride=1, padding=2)[0, 0] == 0
                masks.append(eroded[::2, ::2].contiguous())
        return TorchPyramid([im[None, None] for im in images], masks, all_valid)
        return TorchPyramid(images, masks, all_valid)

    def _as_pyramid(self, pyramid: BackendPyramid) -> TorchPyramid:
        if isinstance(pyramid, TorchPyramid):
            return pyramid
        images, masks = pyramid.numpy()
        ims = [torch.as_tensor(im, device=self.device).to(self.dtype)[None, None] for im in images]
        ms = [torch.as_tensor(mk, device=self.device) for mk in masks]
        return TorchPyramid(ims, ms, all(bool(mk.all()) for mk in masks))

    # ------------------------------------------------------------------ warps
    def warp_templates(
        self,
        sources: Sequence[NDArray[Any]],
        valid: Sequence[NDArray[Any]],
        maps: ArrayLike,
        size: int,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """K templates resampled in one ``kornia.geometry.transform.warp_affine``.

        As :meth:`~rovertrack.tracking.backends.numpy_backend.NumpyBackend.warp_templates`
        (``maps``: template pixel -> source pixel). Sources of different shapes are padded to
        the largest (the image replicated, the validity zero), which the replicated border of
        the warp reads the same way.
        """
        import kornia.geometry.transform as kgt
        import torch.nn.functional as tnf

        pairs = check_sources(sources, valid)
        M = check_maps(maps, len(pairs))
        if not isinstance(size, int | np.integer) or size < 1:
            msg = f"size: expected an integer >= 1, got {size!r}"
            raise ShapeError(msg)
        n = int(size)
        Hm = max(p[0].shape[0] for p in pairs)
        Wm = max(p[0].shape[1] for p in pairs)
        if all(p[0].shape == (Hm, Wm) for p in pairs):  # one shape: one stack, one copy
            s = torch.as_tensor(np.stack([p[0] for p in pairs]), device=self.device)
            sv = torch.as_tensor(np.stack([p[1] for p in pairs]), device=self.device)
            s, sv = s.to(self.dtype)[:, None], sv.to(self.dtype)[:, None]
        else:
            src, val = [], []
            for img, v in pairs:
                pad = (0, Wm - img.shape[1], 0, Hm - img.shape[0])
                t = torch.as_tensor(img, device=self.device).to(self.dtype)[None, None]
                src.append(tnf.pad(t, pad, mode="replicate") if any(pad) else t)
                tv = torch.as_tensor(v, device=self.device).to(self.dtype)[None, None]
                val.append(tnf.pad(tv, pad, value=0.0) if any(pad) else tv)
            s, sv = torch.cat(src), torch.cat(val)
        # kornia's M maps source pixels to template pixels: the inverse of ``maps``.
        full = np.zeros((len(pairs), 3, 3))
        full[:, :2], full[:, 2, 2] = M, 1.0
        fwd = torch.as_tensor(np.linalg.inv(full)[:, :2], device=self.device).to(self.dtype)
        out = kgt.warp_affine(s, fwd, (n, n), mode="bilinear", padding_mode="border")
        ok = kgt.warp_affine(sv, fwd, (n, n), mode="bilinear", padding_mode="zeros")
        tpl = np.asarray(out[:, 0].float().cpu().numpy(), dtype=np.float32)
        return tpl, np.asarray((ok[:, 0] >= 1.0 - 1e-4).cpu().numpy(), dtype=np.bool_)

    # ------------------------------------------------------------------ NCC
    def ncc_search(
        self,
        pyramid: BackendPyramid,
        level: int,
        templates: NDArray[Any],
        centres: ArrayLike,
        half_sizes: ArrayLike,
        *,
        template_masks: NDArray[np.bool_] | None = None,
        min_score: float = 0.5,
        ambiguity_margin: float = 0.05,
    ) -> list[NccMatch]:
        """The batched NCC search; arguments and results as
        :meth:`~rovertrack.tracking.backends.numpy_backend.NumpyBackend.ncc_search`."""
        pyr = self._as_pyramid(pyramid)
        check_level(pyr, level)
        c = check_targets(centres, pyr.shapes[level], "centres")
        t, tm = check_templates(templates, template_masks, len(c))
        h = check_half_sizes(half_sizes, len(c))
        if not (-1.0 <= min_score <= 1.0):
            msg = f"min_score: expected a score in [-1, 1], got {min_score}"
            raise ValueError(msg)
        if not (np.isfinite(ambiguity_margin) and ambiguity_margin >= 0):
            msg = f"ambiguity_margin: expected a number >= 0, got {ambiguity_margin}"
            raise ValueError(msg)
        if len(c) == 0:
            return []
        mask = None if pyr.all_valid else pyr.masks[level]
        return _torch_ncc.ncc_batch(
            pyr.images[level][0, 0], mask, t, tm, c, h,
            min_score=float(min_score), ambiguity_margin=float(ambiguity_margin),
        )  # fmt: skip

    # ------------------------------------------------------------------ LK
    def stack(self, templates: Sequence[AffineTemplate]) -> _torch_lk.TemplateBatch:
        """The templates stacked on the device, cached for the last few template sets asked
        for (templates are cut once and matched into many images; the tracker matches several
        sets, one per template size, into each)."""
        key = tuple(id(t) for t in templates)
        batch = self._batches.pop(key, None)
        if batch is None or any(
            a is not b for a, b in zip(batch.templates, templates, strict=True)
        ):
            batch = _torch_lk.stack_templates(templates, self.device, self.dtype)
        self._batches[key] = batch  # the most recent last
        while len(self._batches) > _CACHED_SETS:
            self._batches.pop(next(iter(self._batches)))
        return batch

    def track_affine(
        self,
        templates: Sequence[AffineTemplate],
        pyramid: BackendPyramid,
        warps0: ArrayLike,
        *,
        max_iterations: int = 20,
        eps_px: float = 0.01,
        coarse_eps_px: float = 0.1,
        step_limit_px: float = 1.0,
        affine: bool = True,
    ) -> list[LKResult]:
        """The batched Lucas-Kanade; arguments and results as
        :meth:`~rovertrack.tracking.backends.numpy_backend.NumpyBackend.track_affine`."""
        pyr = self._as_pyramid(pyramid)
        w0 = check_warps(warps0, pyr.shapes[0])
        check_batch_templates(templates, len(w0))
        if len(w0) == 0:
            return []
        L = templates[0].levels
        if pyr.levels < L:
            msg = f"pyramid: the templates need {L} levels, got {pyr.levels}"
            raise ShapeError(msg)
        if not isinstance(max_iterations, int | np.integer) or max_iterations < 1:
            msg = f"max_iterations: expected an integer >= 1, got {max_iterations!r}"
            raise ValueError(msg)
        for name, eps in (("eps_px", eps_px), ("coarse_eps_px", coarse_eps_px)):
            if not (np.isfinite(eps) and eps > 0):
                msg = f"{name}: expected a positive number of pixels, got {eps}"
                raise ValueError(msg)
        if not (step_limit_px > 0):
            msg = f"step_limit_px: expected a positive number of pixels, got {step_limit_px}"
            raise ValueError(msg)
        return _torch_lk.track_batch(
            self.stack(templates), pyr.images[:L], [pyr.support(k) for k in range(L)], w0,
            max_iterations=int(max_iterations), eps_px=float(eps_px),
            coarse_eps_px=float(coarse_eps_px), step_limit_px=float(step_limit_px),
            affine=bool(affine),
        )  # fmt: skip

    def track_affine_sets(
        self,
        sets: Sequence[Sequence[AffineTemplate]],
        pyramid: BackendPyramid,
        warps0: ArrayLike,
        *,
        max_iterations: int = 20,
        eps_px: float = 0.01,
        coarse_eps_px: float = 0.1,
        step_limit_px: float = 1.0,
        affine: bool = True,
        merge: bool | None = None,
    ) -> list[list[LKResult]]:
        """:meth:`track_affine` of several template sets (e.g. the tracker's template sizes)
        from the same K warps: one list of results per set.

        ``merge``: run every set in one batch (the smaller templates padded to the largest),
        which pays the fixed cost of each iteration once instead of once per set; default on
        CUDA, and on the CPU up to :data:`MERGE_MAX_ROWS` rows (sets x targets), beyond which
        the padded samples cost more than the iterations saved (docs/benchmarks.md).
        """
        pyr = self._as_pyramid(pyramid)
        w0 = check_warps(warps0, pyr.shapes[0])
        for j, tpls in enumerate(sets):
            check_batch_templates(tpls, len(w0))
            if tpls and tpls[0].levels != sets[0][0].levels:
                msg = f"sets[{j}]: {tpls[0].levels} levels, sets[0] has {sets[0][0].levels}"
                raise ShapeError(msg)
        if merge is None:
            merge = self.device.type == "cuda" or len(w0) * len(sets) <= MERGE_MAX_ROWS
        options: dict[str, Any] = {
            "max_iterations": max_iterations,
            "eps_px": eps_px,
            "coarse_eps_px": coarse_eps_px,
            "step_limit_px": step_limit_px,
            "affine": affine,
        }
        if not merge or len(sets) < 2 or len(w0) == 0:
            return [self.track_affine(tpls, pyr, w0, **options) for tpls in sets]
        every = [t for tpls in sets for t in tpls]
        flat = self.track_affine_stacked(every, pyr, np.concatenate([w0] * len(sets)), **options)
        k = len(w0)
        return [flat[j * k : (j + 1) * k] for j in range(len(sets))]

    def track_affine_stacked(
        self,
        templates: Sequence[AffineTemplate],
        pyramid: BackendPyramid,
        warps0: ArrayLike,
        **options: Any,
    ) -> list[LKResult]:
        """:meth:`track_affine` of templates of several sizes (same levels) in one batch."""
        pyr = self._as_pyramid(pyramid)
        w0 = check_warps(warps0, pyr.shapes[0])
        L = templates[0].levels
        if pyr.levels < L:
            msg = f"pyramid: the templates need {L} levels, got {pyr.levels}"
            raise ShapeError(msg)
        return _torch_lk.track_batch(
            self.stack(templates), pyr.images[:L], [pyr.support(k) for k in range(L)], w0,
            max_iterations=int(options["max_iterations"]), eps_px=float(options["eps_px"]),
            coarse_eps_px=float(options["coarse_eps_px"]),
            step_limit_px=float(options["step_limit_px"]), affine=bool(options["affine"]),
        )  # fmt: skip
