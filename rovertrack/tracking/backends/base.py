"""What every tracking backend offers, and the checks of a batch of targets they share.

A backend runs the batched parts of one tracking update over K targets in one image:
:meth:`TrackingBackend.pyramid` (once per image), :meth:`~TrackingBackend.warp_templates` (the
coarse templates resampled through each target's affine estimate),
:meth:`~TrackingBackend.ncc_search` (K templates over K windows) and
:meth:`~TrackingBackend.track_affine` (pyramidal affine Lucas-Kanade of K templates). Results
are the per-target types of the numpy path (:class:`~rovertrack.tracking.ncc.NccMatch`,
:class:`~rovertrack.tracking.lk.LKResult`), one per target, in the input order.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.tracking.lk import AffineTemplate, LKResult
from rovertrack.tracking.ncc import NccMatch

__all__ = [
    "BackendPyramid",
    "TrackingBackend",
    "check_batch_templates",
    "check_half_sizes",
    "check_maps",
    "check_targets",
    "check_warps",
]


class BackendPyramid(Protocol):
    """An image pyramid as a backend holds it (numpy arrays, or tensors on a device)."""

    @property
    def levels(self) -> int:
        """Number of levels."""

    @property
    def shapes(self) -> tuple[tuple[int, int], ...]:
        """(H_k, W_k) of every level."""

    def numpy(self) -> tuple[list[NDArray[np.float32]], list[NDArray[np.bool_]]]:
        """The levels and their validity masks as numpy arrays (float32, bool)."""


class TrackingBackend(Protocol):
    """The batched stages of one tracking update over K targets in one image."""

    name: str

    def pyramid(
        self, image: NDArray[Any], levels: int, *, mask: NDArray[np.bool_] | None = None
    ) -> BackendPyramid:
        """The image's pyramid and validity masks
        (:func:`~rovertrack.tracking.pyramid.build_pyramid`)."""

    def warp_templates(
        self,
        sources: Sequence[NDArray[Any]],
        valid: Sequence[NDArray[Any]],
        maps: ArrayLike,
        size: int,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """K ``size`` x ``size`` templates resampled (bilinear) from K sources."""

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
        """:func:`~rovertrack.tracking.ncc.ncc_search` of K templates, each in its window."""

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
        """:func:`~rovertrack.tracking.lk.track_affine` of K templates from K warps."""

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
        """:meth:`track_affine` of several template sets (the tracker's sizes) from K warps."""


def check_targets(points: ArrayLike, shape: tuple[int, int], name: str) -> FloatArray:
    """``points`` as a (K, 2) float64 array of distinct pixels inside an image of ``shape``.

    Raises
    ------
    ShapeError
        Naming ``name[i]``: not (K, 2) finite numbers, a pixel outside the image (pixel
        centres at integers, so the image spans [-0.5, W - 0.5] x [-0.5, H - 0.5]), or two
        targets at the same pixel (the same target twice: its results would be counted twice).
    """
    try:
        p = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name}: expected (K, 2) pixels (u, v), got {points!r:.60}"
        raise ShapeError(msg) from err
    if p.ndim != 2 or p.shape[1] != 2:
        msg = f"{name}: expected (K, 2) pixels (u, v), got shape {p.shape}"
        raise ShapeError(msg)
    bad = np.flatnonzero(~np.all(np.isfinite(p), axis=1))
    if bad.size:
        msg = f"{name}[{bad[0]}]: expected two finite numbers (u, v), got {p[bad[0]].tolist()}"
        raise ShapeError(msg)
    H, W = shape
    out = ~((p[:, 0] >= -0.5) & (p[:, 0] <= W - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] <= H - 0.5))
    if out.any():
        i = int(np.flatnonzero(out)[0])
        u, v = p[i]
        msg = f"{name}[{i}]: target ({u:g}, {v:g}) is outside the {W}x{H} image"
        raise ShapeError(msg)
    if len(p) > 1:
        order = np.lexsort((p[:, 1], p[:, 0]))
        same = np.all(p[order[1:]] == p[order[:-1]], axis=1)
        if same.any():
            k = int(np.flatnonzero(same)[0])
            i, j = sorted((int(order[k]), int(order[k + 1])))
            u, v = p[i]
            msg = f"{name}[{j}]: duplicates target {i} at ({u:g}, {v:g})"
            raise ShapeError(msg)
    return p


def check_half_sizes(half_sizes: ArrayLike, k: int) -> FloatArray:
    """Search half sizes as (K, 2) finite numbers >= 0 (one (hu, hv) may serve all)."""
    h = np.array(half_sizes, dtype=np.float64)
    if h.shape == (2,):
        h = np.broadcast_to(h, (k, 2)).copy()
    if h.shape != (k, 2) or not np.all(np.isfinite(h)) or np.any(h < 0):
        msg = f"half_sizes: expected ({k}, 2) finite numbers >= 0 (one per target), got {h.shape}"
        raise ShapeError(msg)
    return h


def check_maps(maps: ArrayLike, k: int) -> FloatArray:
    """(K, 2, 3) finite affine maps."""
    m = np.array(maps, dtype=np.float64)
    if m.shape != (k, 2, 3) or not np.all(np.isfinite(m)):
        msg = f"maps: expected ({k}, 2, 3) finite affine maps (one per source), got {m.shape}"
        raise ShapeError(msg)
    return m


def check_warps(warps0: ArrayLike, shape: tuple[int, int]) -> FloatArray:
    """(K, 2, 3) warps ``[A | t]`` with det(A) > 0 and ``t`` inside the image.

    Two targets may start from one pixel (two templates' NCC answers can coincide); the same
    target twice is its template twice (:func:`check_batch_templates`)."""
    w = np.array(warps0, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (2, 3):
        msg = f"warps0: expected (K, 2, 3) affine warps [A | t], got shape {w.shape}"
        raise ShapeError(msg)
    bad = np.flatnonzero(~np.all(np.isfinite(w), axis=(1, 2)))
    if bad.size:
        msg = f"warps0[{bad[0]}]: expected a finite (2, 3) affine warp [A | t]"
        raise ShapeError(msg)
    det = w[:, 0, 0] * w[:, 1, 1] - w[:, 0, 1] * w[:, 1, 0]
    if np.any(det <= 0):
        i = int(np.flatnonzero(det <= 0)[0])
        msg = f"warps0[{i}]: A must be invertible and keep orientation, got det(A) = {det[i]:.3g}"
        raise ShapeError(msg)
    t = w[:, :, 2]
    H, W = shape
    out = ~((t[:, 0] >= -0.5) & (t[:, 0] <= W - 0.5) & (t[:, 1] >= -0.5) & (t[:, 1] <= H - 0.5))
    if out.any():
        i = int(np.flatnonzero(out)[0])
        msg = f"warps0[{i}]: target ({t[i, 0]:g}, {t[i, 1]:g}) is outside the {W}x{H} image"
        raise ShapeError(msg)
    return w


def check_batch_templates(templates: Sequence[AffineTemplate], k: int) -> None:
    """K distinct affine templates of one layout (levels and half sizes), as one batch needs
    (one template twice is one target twice: its results would count twice)."""
    if len(templates) != k:
        msg = f"templates: expected {k} templates (one per warp), got {len(templates)}"
        raise ShapeError(msg)
    seen: dict[int, int] = {}
    for i, t in enumerate(templates):
        if id(t) in seen:
            msg = f"templates[{i}]: the same template as templates[{seen[id(t)]}] (a target twice)"
            raise ShapeError(msg)
        seen[id(t)] = i
        if not isinstance(t, AffineTemplate):
            msg = f"templates[{i}]: expected an AffineTemplate (make_template), got {type(t)}"
            raise ShapeError(msg)
        if (t.levels, t.half_sizes) != (templates[0].levels, templates[0].half_sizes):
            msg = (
                f"templates[{i}]: levels {t.levels} and half sizes {t.half_sizes} differ from "
                f"templates[0]'s ({templates[0].levels}, {templates[0].half_sizes}); a batch "
                "holds templates of one size"
            )
            raise ShapeError(msg)
