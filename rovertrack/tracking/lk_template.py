"""Affine templates for :func:`~rovertrack.tracking.lk.track_affine`: cut once, prepared per level.

A template is cut once from an image (the designation image, or a re-anchor's) and prepared
for every pyramid level: its pixels, central-difference gradients, the steepest-descent images
of the affine warp plus gain and bias, and their Hessian (the inverse compositional algorithm's
precomputation; see :mod:`rovertrack.tracking.lk`). At each level the template is the
``(2 h + 1)^2`` pixels of that pyramid level around the pixel nearest the (sub-pixel) centre,
taken as they are, not resampled: its offsets from the centre are fractional instead
(resampling the template at a fractional centre shifts its fine texture by the interpolator's
phase error, a bias of ~0.05 px). Sizes per level: ``half_sizes[k] = max(half_size // 2**k, 4)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.tracking import _lk_jit
from rovertrack.tracking.pyramid import as_image, as_mask, build_pyramid, to_level

__all__ = ["AffineTemplate", "make_template"]

# Smallest template half size at any level, pixels of that level.
_MIN_HALF = 4
# A level needs this fraction of its template's pixels valid (template and image together).
_MIN_VALID_FRACTION = 0.5
# RMS gradient (intensity units per pixel) of the weaker direction below which a template level
# has no texture to track: only (nearly) flat templates are refused (the read noise of a 12-bit
# image alone gives ~5e-4).
_MIN_GRADIENT = 2e-4
# Reciprocal condition number of the normal equations below which they are singular.
_MIN_RCOND = 1e-10
# Columns of the steepest-descent images: 6 affine, then the template (gain) and 1 (bias).
_TRANSLATION = np.array([4, 5, 6, 7])


@dataclass(frozen=True, eq=False)
class _Level:
    """One pyramid level of a template: its pixels and the precomputed normal equations."""

    half: int
    grid_u: NDArray[np.float32]  # (N,) template offsets x, this level's pixels
    grid_v: NDArray[np.float32]
    values: FloatArray  # (N,) template intensities
    valid: NDArray[np.bool_]  # (N,)
    n_valid: int
    sd: FloatArray  # (N, 8) steepest-descent images, zero at invalid pixels
    sd_t: FloatArray  # (N, 4) the translation, gain and bias columns
    hessian: FloatArray  # (8, 8) over the valid pixels
    hessian_t: FloatArray  # (4, 4)
    h_inv: tuple[FloatArray, FloatArray]  # inverses of hessian and hessian_t
    usable: bool  # enough valid pixels and texture
    extent: tuple[float, float, float, float]  # (min u, max u, min v, max v) of the grid
    grid: NDArray[np.float32]  # (2, N): grid_u and grid_v stacked


@dataclass(frozen=True, eq=False)
class AffineTemplate:
    """A template cut once from an image, ready for :func:`track_affine` at every level.

    Attributes
    ----------
    levels : int
        Pyramid levels it was prepared for (0 .. levels - 1).
    half_sizes : tuple of int
        Template half size per level, pixels of that level (a ``2 h + 1`` square).
    centre : (2,) ndarray of float64
        The template's centre in the level-0 image it was cut from.
    usable : tuple of bool
        Per level: enough valid pixels and texture to track with; unusable levels are skipped.
    """

    levels: int
    half_sizes: tuple[int, ...]
    centre: FloatArray
    usable: tuple[bool, ...]
    _levels: tuple[_Level, ...] = field(repr=False)

    def finest(self) -> AffineTemplate:
        """The same template with its level 0 only (nothing is recomputed)."""
        return AffineTemplate(
            levels=1,
            half_sizes=self.half_sizes[:1],
            centre=self.centre,
            usable=self.usable[:1],
            _levels=self._levels[:1],
        )

    def without(self, drop: NDArray[np.bool_]) -> AffineTemplate:
        """This template's level 0 alone with the pixels ``drop`` (N,) made invalid.

        Its normal equations are recomputed over the pixels left; a level left with too few
        valid pixels or too little texture is not ``usable``.
        """
        lv = self._levels[0]
        d = np.asarray(drop, dtype=bool).reshape(-1)
        if d.shape != lv.valid.shape:
            msg = f"drop: expected {lv.valid.size} flags (the level-0 pixels), got {d.size}"
            raise ShapeError(msg)
        new = _finish_level(
            lv.half, lv.grid_u, lv.grid_v, lv.values, lv.valid & ~d, lv.sd, lv.usable
        )
        return AffineTemplate(
            levels=1,
            half_sizes=self.half_sizes[:1],
            centre=self.centre,
            usable=(new.usable,),
            _levels=(new,),
        )

    def patch(self, level: int = 0) -> NDArray[np.float32]:
        """The template at ``level``, ``(2 h + 1, 2 h + 1)`` float32 (NaN where invalid)."""
        lv = self._levels[level]
        n = 2 * lv.half + 1
        return np.where(lv.valid, lv.values, np.nan).reshape(n, n).astype(np.float32)

    def valid(self, level: int = 0) -> NDArray[np.bool_]:
        """The template's valid pixels at ``level``, ``(2 h + 1, 2 h + 1)``."""
        lv = self._levels[level]
        n = 2 * lv.half + 1
        return lv.valid.reshape(n, n).copy()


# --------------------------------------------------------------------------- the template
def _half_sizes(half_size: int, levels: int) -> tuple[int, ...]:
    return tuple(max(half_size >> k, _MIN_HALF) for k in range(levels))


def _crop_box(
    centre: FloatArray, halves: tuple[int, ...], shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Rows and columns (r0, r1, c0, c1) of a level-0 crop whose pyramid equals the full one.

    Level ``k`` reads the template within ``h_k + 2`` level-``k`` pixels of its centre; its
    pixels depend on level-0 pixels within ``2 (2**k - 1)`` of theirs. The origin is a
    multiple of ``2**(levels - 1)`` so the decimation grids coincide.
    """
    radius = max((h + 3) * 2**k + 2 * (2**k - 1) for k, h in enumerate(halves)) + 2
    step = 2 ** (len(halves) - 1)
    H, W = shape
    u, v = float(centre[0]), float(centre[1])
    c0 = max(math.floor((u - radius) / step) * step, 0)
    r0 = max(math.floor((v - radius) / step) * step, 0)
    c1 = min(math.ceil(u + radius) + 1, W)
    r1 = min(math.ceil(v + radius) + 1, H)
    return r0, r1, c0, c1


def _prepare_level(
    img: NDArray[np.float32], mask: NDArray[np.bool_], c_k: FloatArray, half: int
) -> _Level:
    """The template of one level: the pixels nearest its centre (no resampling), gradients.

    The template holds the ``(2 h + 1)^2`` pixels around the pixel nearest ``c_k``; their
    offsets from ``c_k`` are ``j + round(c_k) - c_k``. Gradients are central differences
    (the paper's "two pixel difference"); a pixel is valid when it and its four neighbours
    are inside the image and valid.
    """
    if _lk_jit.AVAILABLE:
        return _prepare_level_compiled(img, mask, c_k, half)
    return _prepare_level_python(img, mask, c_k, half)


def _prepare_level_python(
    img: NDArray[np.float32], mask: NDArray[np.bool_], c_k: FloatArray, half: int
) -> _Level:
    """:func:`_prepare_level` in array operations (the reference of the compiled path)."""
    n = 2 * half + 1
    H, W = img.shape
    base = np.round(c_k).astype(np.intp)
    ext = np.arange(-half - 1, half + 2)
    cols, rows = base[0] + ext, base[1] + ext
    col_in, row_in = (cols >= 0) & (cols < W), (rows >= 0) & (rows < H)
    cc, rr = np.clip(cols, 0, W - 1), np.clip(rows, 0, H - 1)
    big = img[np.ix_(rr, cc)].astype(np.float64)
    ok = mask[np.ix_(rr, cc)] & row_in[:, None] & col_in[None, :]
    values = big[1:-1, 1:-1]
    gx = 0.5 * (big[1:-1, 2:] - big[1:-1, :-2])
    gy = 0.5 * (big[2:, 1:-1] - big[:-2, 1:-1])
    valid = ok[1:-1, 1:-1] & ok[1:-1, 2:] & ok[1:-1, :-2] & ok[2:, 1:-1] & ok[:-2, 1:-1]
    offs = np.arange(-half, half + 1, dtype=np.float64)
    gu, gv = np.meshgrid(offs + (base[0] - c_k[0]), offs + (base[1] - c_k[1]))
    xs, ys = gu, gv
    sd = np.stack(
        [gx * xs, gx * ys, gy * xs, gy * ys, gx, gy, values, np.ones_like(values)], axis=-1
    ).reshape(n * n, 8)
    flat_valid = valid.ravel()
    n_valid = int(flat_valid.sum())
    textured = False
    if n_valid >= max(_MIN_VALID_FRACTION * n * n, 9):
        g = np.stack([gx.ravel()[flat_valid], gy.ravel()[flat_valid]])
        weakest = float(np.linalg.eigvalsh(g @ g.T / n_valid)[0])
        textured = weakest > _MIN_GRADIENT**2
    return _finish_level(
        half,
        xs.ravel().astype(np.float32),
        ys.ravel().astype(np.float32),
        values.ravel().copy(),
        flat_valid,
        sd,
        textured,
    )


def _prepare_level_compiled(
    img: NDArray[np.float32],
    mask: NDArray[np.bool_],
    c_k: FloatArray,
    half: int,
) -> _Level:
    """:func:`_prepare_level`'s arrays made by :func:`rovertrack.tracking._lk_jit.level_arrays`
    (one pass over the pixels instead of ~40 small array operations: 0.16 -> 0.05 ms a level,
    and a re-anchor prepares eight)."""
    n = 2 * half + 1
    base = np.round(c_k).astype(np.intp)
    values, grid_u, grid_v, valid, sd, hessian, sxx, sxy, syy, n_valid = _lk_jit.level_arrays(
        np.ascontiguousarray(img, dtype=np.float32),
        np.ascontiguousarray(mask, dtype=np.bool_),
        int(base[0]),
        int(base[1]),
        float(c_k[0]),
        float(c_k[1]),
        int(half),
    )
    textured = False
    if n_valid >= max(_MIN_VALID_FRACTION * n * n, 9):
        # The smaller eigenvalue of the gradients' mean outer product.
        a, b, c = sxx / n_valid, sxy / n_valid, syy / n_valid
        weakest = 0.5 * (a + c) - math.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0))
        textured = weakest > _MIN_GRADIENT**2
    return _finish_level(half, grid_u, grid_v, values, valid, sd, textured, hessian=hessian)


def _finish_level(
    half: int,
    grid_u: NDArray[np.float32],
    grid_v: NDArray[np.float32],
    values: FloatArray,
    valid: NDArray[np.bool_],
    sd: FloatArray,
    textured: bool,
    *,
    hessian: FloatArray | None = None,
) -> _Level:
    """A level from its pixels and steepest-descent images: the normal equations over
    the ``valid`` pixels; usable when ``textured`` with enough valid pixels, not singular.
    ``hessian``: its normal matrix, when already made (``sd`` is then zero at the invalid
    pixels already, and is kept as it is)."""
    if hessian is None:
        sd = sd.copy()
        sd[~valid] = 0.0
        hessian = sd.T @ sd
    n_valid = int(valid.sum())
    usable = textured and n_valid >= max(_MIN_VALID_FRACTION * valid.size, 9)
    usable = usable and _rcond(hessian) > _MIN_RCOND
    hessian_t = hessian[np.ix_(_TRANSLATION, _TRANSLATION)].copy()
    return _Level(
        half=half,
        grid_u=grid_u,
        grid_v=grid_v,
        values=values,
        valid=valid,
        n_valid=n_valid,
        sd=sd,
        sd_t=np.ascontiguousarray(sd[:, _TRANSLATION]),
        hessian=hessian,
        hessian_t=hessian_t,
        h_inv=(_inverse(hessian, usable), _inverse(hessian_t, usable)),
        usable=usable,
        extent=(
            float(grid_u.min()),
            float(grid_u.max()),
            float(grid_v.min()),
            float(grid_v.max()),
        ),
        grid=np.ascontiguousarray(np.stack([grid_u, grid_v]), dtype=np.float32),
    )


def _inverse(h: FloatArray, usable: bool) -> FloatArray:
    return np.asarray(np.linalg.inv(h), dtype=np.float64) if usable else np.full(h.shape, np.nan)


def _rcond(h: FloatArray) -> float:
    w = np.linalg.eigvalsh(h)
    return float(w[0] / w[-1]) if w[-1] > 0 else 0.0


def make_template(
    image: NDArray[Any],
    centre: ArrayLike,
    half_size: int,
    *,
    levels: int = 3,
    mask: NDArray[np.bool_] | None = None,
) -> AffineTemplate:
    """Cut a square template around ``centre`` and prepare it for every pyramid level.

    Parameters
    ----------
    image : (H, W) ndarray
        The level-0 image (float32 in [0, 1]); its pyramid is built around the template only.
    centre : (2,) array_like
        Sub-pixel (u, v) of the template's centre, level-0 pixels, inside the image.
    half_size : int
        Half size at level 0 (``2 h + 1`` square); level ``k`` uses ``max(h // 2**k, 4)``.
    levels : int
        Pyramid levels (>= 1).
    mask : (H, W) ndarray of bool, optional
        True where the image is valid; invalid pixels (and those outside the image) are left
        out of the template.

    Returns
    -------
    AffineTemplate
        A level without enough valid pixels or texture is marked not ``usable``.

    Raises
    ------
    ShapeError
        For a bad image or mask, or a centre that is not a finite pixel inside the image.
    ValueError
        For ``half_size < 1`` or ``levels < 1``.
    """
    img = as_image(image)
    m = None if mask is None else as_mask(mask, img.shape)
    c = np.asarray(centre, dtype=np.float64)
    H, W = img.shape
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        msg = f"centre: expected two finite numbers (u, v), got {centre!r:.60}"
        raise ShapeError(msg)
    if not (-0.5 <= c[0] <= W - 0.5 and -0.5 <= c[1] <= H - 0.5):
        msg = f"centre: ({c[0]}, {c[1]}) is outside the {W}x{H} image"
        raise ShapeError(msg)
    if not isinstance(half_size, int | np.integer) or isinstance(half_size, bool) or half_size < 1:
        msg = f"half_size: expected an integer >= 1, got {half_size!r}"
        raise ValueError(msg)
    if not isinstance(levels, int | np.integer) or isinstance(levels, bool) or levels < 1:
        msg = f"levels: expected an integer >= 1, got {levels!r}"
        raise ValueError(msg)
    halves = _half_sizes(int(half_size), int(levels))
    r0, r1, c0, c1 = _crop_box(c, halves, (H, W))
    crop_mask = None if m is None else m[r0:r1, c0:c1]
    pyr, masks = build_pyramid(img[r0:r1, c0:c1], int(levels), mask=crop_mask)
    origin = np.array([c0, r0], dtype=np.float64)
    prepared = tuple(
        _prepare_level(pyr[k], masks[k], to_level(c - origin, k), halves[k])
        for k in range(int(levels))
    )
    return AffineTemplate(
        levels=int(levels),
        half_sizes=halves,
        centre=c.copy(),
        usable=tuple(lv.usable for lv in prepared),
        _levels=prepared,
    )
