"""The numpy backend: the per-target functions of the numpy path, called in a loop.

The reference of every other backend (it is the code the single-target tracker runs):
:func:`~rovertrack.tracking.pyramid.build_pyramid`, ``cv2.warpAffine``,
:func:`~rovertrack.tracking.ncc.ncc_search` and :func:`~rovertrack.tracking.lk.track_affine`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ShapeError
from rovertrack.tracking.backends.base import (
    BackendPyramid,
    check_batch_templates,
    check_half_sizes,
    check_maps,
    check_targets,
    check_warps,
)
from rovertrack.tracking.lk import AffineTemplate, LKResult, track_affine
from rovertrack.tracking.ncc import NccMatch, ncc_search
from rovertrack.tracking.pyramid import as_image, build_pyramid

__all__ = ["NumpyBackend", "NumpyPyramid"]


@dataclass(frozen=True, eq=False)
class NumpyPyramid:
    """A pyramid as numpy arrays (:func:`~rovertrack.tracking.pyramid.build_pyramid`)."""

    images: list[NDArray[np.float32]]
    masks: list[NDArray[np.bool_]]

    @property
    def levels(self) -> int:
        """Number of levels."""
        return len(self.images)

    @property
    def shapes(self) -> tuple[tuple[int, int], ...]:
        """(H_k, W_k) of every level."""
        return tuple((int(im.shape[0]), int(im.shape[1])) for im in self.images)

    def numpy(self) -> tuple[list[NDArray[np.float32]], list[NDArray[np.bool_]]]:
        """The levels and masks (the arrays themselves)."""
        return self.images, self.masks


def as_numpy_pyramid(pyramid: BackendPyramid) -> NumpyPyramid:
    """``pyramid`` as a :class:`NumpyPyramid` (itself when it is one)."""
    if isinstance(pyramid, NumpyPyramid):
        return pyramid
    images, masks = pyramid.numpy()
    return NumpyPyramid(images, masks)


def check_level(pyramid: BackendPyramid, level: int) -> None:
    """A level the pyramid has."""
    if not isinstance(level, int | np.integer) or not 0 <= level < pyramid.levels:
        msg = f"level: expected a level in [0, {pyramid.levels - 1}], got {level!r}"
        raise ShapeError(msg)


def check_templates(
    templates: NDArray[Any], template_masks: NDArray[Any] | None, k: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """(K, h, w) templates and their masks (all valid by default)."""
    t = np.asarray(templates)
    if t.ndim != 3 or t.shape[0] != k or t.shape[1] < 1 or t.shape[2] < 1:
        msg = f"templates: expected ({k}, h, w) templates (one per centre), got {t.shape}"
        raise ShapeError(msg)
    t = np.asarray(t, dtype=np.float32)
    if template_masks is None:
        return t, np.ones(t.shape, dtype=np.bool_)
    m = np.asarray(template_masks)
    if m.shape != t.shape:
        msg = f"template_masks: expected shape {t.shape} (the templates'), got {m.shape}"
        raise ShapeError(msg)
    return t, np.asarray(m, dtype=np.bool_)


def check_sources(
    sources: Sequence[NDArray[Any]], valid: Sequence[NDArray[Any]]
) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
    """Pairs (source image, validity as float32 1/0) of one shape each."""
    if len(valid) != len(sources):
        msg = f"valid: expected {len(sources)} masks (one per source), got {len(valid)}"
        raise ShapeError(msg)
    out = []
    for i, (s, v) in enumerate(zip(sources, valid, strict=True)):
        img = as_image(s, f"sources[{i}]")
        m = np.asarray(v)
        if m.shape != img.shape:
            msg = f"valid[{i}]: expected shape {img.shape} (sources[{i}]'s), got {m.shape}"
            raise ShapeError(msg)
        out.append((img, np.asarray(m, dtype=np.float32)))
    return out


class NumpyBackend:
    """The numpy path per target (exact: it is the single-target tracker's own code)."""

    name = "numpy"

    def pyramid(
        self, image: NDArray[Any], levels: int, *, mask: NDArray[np.bool_] | None = None
    ) -> NumpyPyramid:
        """:func:`~rovertrack.tracking.pyramid.build_pyramid` of the whole image."""
        images, masks = build_pyramid(image, levels, mask=mask)
        return NumpyPyramid(images, masks)

    def warp_templates(
        self,
        sources: Sequence[NDArray[Any]],
        valid: Sequence[NDArray[Any]],
        maps: ArrayLike,
        size: int,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """Resample K templates: ``template_i(x) = sources[i](maps[i] @ [x, 1])``.

        Parameters
        ----------
        sources : K (H_i, W_i) ndarrays
            The images the templates are taken from (e.g. each anchor's crop at the NCC level).
        valid : K (H_i, W_i) ndarrays
            Their validity (bool or 1/0).
        maps : (K, 2, 3) array_like
            Template pixel (u, v) -> source pixel, affine (``cv2.WARP_INVERSE_MAP``).
        size : int
            Side of the square templates, pixels.

        Returns
        -------
        templates : (K, size, size) ndarray of float32
            Bilinear samples, the source's border replicated
            (``cv2.warpAffine(..., INTER_LINEAR | WARP_INVERSE_MAP, BORDER_REPLICATE)``).
        masks : (K, size, size) ndarray of bool
            True where the bilinear support is all valid (inside the source and valid).
        """
        import cv2

        pairs = check_sources(sources, valid)
        M = check_maps(maps, len(pairs))
        if not isinstance(size, int | np.integer) or size < 1:
            msg = f"size: expected an integer >= 1, got {size!r}"
            raise ShapeError(msg)
        n = int(size)
        out = np.empty((len(pairs), n, n), dtype=np.float32)
        ok = np.empty((len(pairs), n, n), dtype=np.bool_)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        for i, (img, v) in enumerate(pairs):
            out[i] = cv2.warpAffine(img, M[i], (n, n), flags=flags, borderMode=cv2.BORDER_REPLICATE)
            vv = cv2.warpAffine(
                v, M[i], (n, n), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
            )
            ok[i] = vv >= 1.0 - 1e-4
        return out, ok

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
        """:func:`~rovertrack.tracking.ncc.ncc_search` of each template at ``level``.

        Parameters
        ----------
        pyramid : BackendPyramid
        level : int
            The searched level; centres, half sizes and answers are in its pixels.
        templates : (K, h, w) ndarray
        centres : (K, 2) array_like
            Predicted (u, v) of each template's centre, distinct, inside the level's image.
        half_sizes : (K, 2) or (2,) array_like
            Half width and height of each window of candidate centres, pixels.
        template_masks : (K, h, w) ndarray of bool, optional
        min_score, ambiguity_margin : float
            As :func:`~rovertrack.tracking.ncc.ncc_search`.

        Returns
        -------
        list of NccMatch, one per target

        Raises
        ------
        ShapeError
            For mismatched shapes, a centre outside the image or two targets at one pixel.
        """
        pyr = as_numpy_pyramid(pyramid)
        check_level(pyr, level)
        img, m = pyr.images[level], pyr.masks[level]
        c = check_targets(centres, pyr.shapes[level], "centres")
        t, tm = check_templates(templates, template_masks, len(c))
        h = check_half_sizes(half_sizes, len(c))
        return [
            ncc_search(
                img,
                t[i],
                c[i],
                (float(h[i, 0]), float(h[i, 1])),
                image_mask=m,
                template_mask=tm[i],
                min_score=min_score,
                ambiguity_margin=ambiguity_margin,
            )
            for i in range(len(c))
        ]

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
        """:func:`~rovertrack.tracking.lk.track_affine` of each template from its warp.

        Parameters
        ----------
        templates : K AffineTemplate of one layout (levels, half sizes)
        pyramid : BackendPyramid
            The new image's pyramid, at least the templates' levels.
        warps0 : (K, 2, 3) array_like
            Initial ``[A | t]`` per target (level 0), ``t`` distinct and inside the image.
        max_iterations, eps_px, coarse_eps_px, step_limit_px, affine
            As :func:`~rovertrack.tracking.lk.track_affine` (least squares; robust
            weighting and offsets are the single-target function's).

        Returns
        -------
        list of LKResult, one per target
        """
        pyr = as_numpy_pyramid(pyramid)
        w0 = check_warps(warps0, pyr.shapes[0])
        check_batch_templates(templates, len(w0))
        used = None if all(bool(m.all()) for m in pyr.masks) else pyr.masks
        return [
            track_affine(
                tpl,
                pyr.images,
                w0[i],
                masks=used,
                max_iterations=max_iterations,
                eps_px=eps_px,
                coarse_eps_px=coarse_eps_px,
                step_limit_px=step_limit_px,
                affine=affine,
            )
            for i, tpl in enumerate(templates)
        ]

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
        """:meth:`track_affine` of several template sets from the same K warps, one list of
        results per set (``merge`` is the torch backend's option; a loop has nothing to
        merge)."""
        del merge
        return [
            self.track_affine(
                tpls,
                pyramid,
                warps0,
                max_iterations=max_iterations,
                eps_px=eps_px,
                coarse_eps_px=coarse_eps_px,
                step_limit_px=step_limit_px,
                affine=affine,
            )
            for tpls in sets
        ]
