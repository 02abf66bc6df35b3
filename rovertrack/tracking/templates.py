"""The tracker's templates: image crops with pyramids, and the templates cut from them.

An :class:`Anchor` holds what :class:`~rovertrack.tracking.tracker.Tracker` cuts from an anchor
image (the designation image, or the image of a re-anchor): the coarse NCC source at
``ncc_level`` and the Lucas-Kanade templates of every size. A :class:`Crop` is the pyramid of
the part of an image a stage needs: only that part is ever filtered (never a whole image); its
origin is a multiple of ``2**(levels - 1)`` so its pyramid grid is the whole image's. With
``normalize_sigma_px > 0`` (the default) the coarse NCC and Lucas-Kanade both match the
pyramid of the locally normalised crop (:func:`~rovertrack.tracking.photometric.local_normalize`):
the albedo's texture, not the shading that a moving sun shifts across the rock (on the
benchmark's moving-sun traverse the raw NCC peak walked 6-60 px off the target within a few
stops; :attr:`Crop.raw` keeps the raw level-0 intensities). Where a pixel near the target is
invalid in one image only, :func:`consistent` normalises the anchor's crop and the new one
again over the pixels valid in both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.params import TrackerParams

if TYPE_CHECKING:
    from rovertrack.tracking.lk import AffineTemplate

__all__ = [
    "Anchor",
    "Crop",
    "consistent",
    "cut_anchor",
    "cut_crop",
    "ncc_template",
    "pyramid_levels",
]


def pyramid_levels(params: TrackerParams) -> int:
    """Levels of the pyramids the tracker builds (NCC's level and LK's levels)."""
    return max(params.ncc_level + 1, params.lk_levels)


@dataclass(frozen=True, eq=False)
class Anchor:
    """The templates of one anchor image: the coarse NCC source and the LK templates."""

    pixel: FloatArray  # level-0 pixel the templates are centred on
    origin: FloatArray  # level-0 pixel (u, v) of the top-left corner of the crop below
    ncc_image: NDArray[np.float32]  # the crop of the anchor image at ncc_level
    ncc_valid: NDArray[np.float32]  # 1.0 where valid, at ncc_level
    lk: tuple[AffineTemplate, ...]
    lk_fine: tuple[AffineTemplate, ...]  # the same at level 0 only (empty for lk_levels 1)
    small: AffineTemplate | None = None  # the final translation-only template
    # The crop the templates were cut from (raw intensities, validity, pyramid): what
    # :func:`consistent` re-normalises; pixel p of the image is p - origin there.
    crop: Crop | None = None

    @property
    def image0(self) -> NDArray[np.float32] | None:
        """The crop's level 0 as LK matches it (locally normalised), or None."""
        return None if self.crop is None else self.crop.lk_images[0]

    @property
    def mask0(self) -> NDArray[np.bool_] | None:
        """The validity of :attr:`image0`, or None."""
        return None if self.crop is None else self.crop.masks[0]


@dataclass(frozen=True, eq=False)
class Crop:
    """The pyramid of a crop of an image; pixel ``p`` of the image is ``p - origin`` here."""

    origin: FloatArray  # (u, v) of the crop's top-left pixel, multiples of 2**(levels - 1)
    raw: NDArray[np.float32]  # the level-0 crop's raw intensities
    masks: list[NDArray[np.bool_]]
    lk_images: list[NDArray[np.float32]]  # what NCC and LK match (locally normalised)
    scale: float = 1.0  # the normalisation's Gaussian is normalize_sigma_px times this


def cut_crop(
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    centre: FloatArray,
    reach: tuple[float, float],
    params: TrackerParams,
    *,
    scale: float = 1.0,
) -> Crop | None:
    """Pyramid and validity masks of the part of ``img`` within ``reach`` of ``centre``.

    Only this crop is filtered (never the whole image); its origin is a multiple of
    ``2**(levels - 1)`` so its pyramid grid is the whole image's. Saturated pixels and
    those outside ``mask`` are invalid. None when the crop misses the image. ``scale``: the
    target's size here relative to the anchor's; the local normalisation's Gaussian grows
    with it, so that both images are normalised over the same part of the scene.
    """
    from rovertrack.tracking.pyramid import valid_mask

    n = pyramid_levels(params)
    step = 2 ** (n - 1)
    H, W = img.shape
    u, v = float(centre[0]), float(centre[1])
    c0 = max(math.floor((u - reach[0]) / step) * step, 0)
    r0 = max(math.floor((v - reach[1]) / step) * step, 0)
    c1 = min(math.ceil(u + reach[0]) + 1, W)
    r1 = min(math.ceil(v + reach[1]) + 1, H)
    if c1 - c0 < 4 or r1 - r0 < 4:
        return None
    part = img[r0:r1, c0:c1]
    valid = valid_mask(part, saturated=params.saturation)
    if mask is not None:
        valid &= mask[r0:r1, c0:c1]
    origin = np.array([c0, r0], dtype=np.float64)
    return _matched(part, valid, origin, params, float(scale))


def _matched(
    part: NDArray[np.float32],
    valid: NDArray[np.bool_],
    origin: FloatArray,
    params: TrackerParams,
    scale: float,
) -> Crop:
    """The crop of raw intensities ``part``, normalised over its ``valid`` pixels, and its
    pyramid."""
    from rovertrack.tracking.pyramid import build_pyramid

    matched = part
    every = bool(valid.all())
    if params.normalize_sigma_px > 0:
        from rovertrack.tracking.photometric import local_normalize

        matched = local_normalize(
            part,
            sigma_px=params.normalize_sigma_px * scale,
            valid=None if every else valid,
            floor=params.normalize_floor,
        )
    pyr, masks = build_pyramid(matched, pyramid_levels(params), mask=None if every else valid)
    return Crop(origin, part, list(masks), list(pyr), scale)


def cut_anchor(
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    pixel: FloatArray,
    params: TrackerParams,
) -> Anchor:
    """Cut the templates of a new anchor at ``pixel`` of ``img``."""
    p = params
    k = p.lk_levels
    big = max(p.lk_template_half_px)
    reach = max(p.ncc_template_half_px * p.reanchor_scale**2, (big + 3) * 2 ** (k - 1))
    reach += 4 * 2 ** (pyramid_levels(params) - 1) + 4
    crop = cut_crop(img, mask, pixel, (reach, reach), params)
    assert crop is not None  # the pixel is on the image
    L = p.ncc_level
    return _anchor(
        crop,
        pixel,
        params,
        np.ascontiguousarray(crop.lk_images[L], dtype=np.float32),
        np.asarray(crop.masks[L], dtype=np.float32),
    )


def _anchor(
    crop: Crop,
    pixel: FloatArray,
    params: TrackerParams,
    ncc_image: NDArray[np.float32],
    ncc_valid: NDArray[np.float32],
) -> Anchor:
    """The Lucas-Kanade templates of every size cut from ``crop`` at ``pixel`` (level 0)."""
    from rovertrack.tracking.lk import make_template

    p, k = params, params.lk_levels
    local = pixel - crop.origin
    sizes = sorted(p.lk_template_half_px)
    lk = tuple(
        make_template(crop.lk_images[0], local, h, levels=k, mask=crop.masks[0]) for h in sizes
    )
    # Level 0 of each template alone (the retry when a coarse level lacks valid pixels).
    fine = tuple(t.finest() for t in lk) if k > 1 else ()
    small = None
    if p.lk_fine_half_px > 0:
        small = make_template(
            crop.lk_images[0], local, p.lk_fine_half_px, levels=1, mask=crop.masks[0]
        )
    return Anchor(
        pixel=pixel.copy(),
        origin=crop.origin,
        ncc_image=ncc_image,
        ncc_valid=ncc_valid,
        lk=lk,
        lk_fine=fine,
        small=small,
        crop=crop,
    )


def ncc_template(
    anchor: Anchor, A: FloatArray, params: TrackerParams
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """The large template resampled from the anchor image through the linear part ``A``."""
    import cv2

    from rovertrack.tracking.pyramid import to_level

    L = params.ncc_level
    h = max(2, round(params.ncc_template_half_px / 2**L))
    n = 2 * h + 1
    Ainv = np.linalg.inv(A)
    c = np.asarray(to_level(anchor.pixel - anchor.origin, L), dtype=np.float64)
    M = np.hstack([Ainv, (c - Ainv @ np.array([h, h], dtype=np.float64))[:, None]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    tpl = cv2.warpAffine(anchor.ncc_image, M, (n, n), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    valid = cv2.warpAffine(
        anchor.ncc_valid,
        M,
        (n, n),
        flags=flags,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    return np.asarray(tpl, dtype=np.float32), np.asarray(valid >= 1.0 - 1e-4)


def _carried(
    invalid: NDArray[np.bool_], M: FloatArray, shape: tuple[int, int]
) -> NDArray[np.bool_]:
    """Where the ``invalid`` pixels of one crop land in another, of ``shape``: ``M`` (2x3)
    maps a pixel of this one to the other's, whose nearest pixel says (so that the edges of
    the two sets agree to half a pixel; a bilinear "any invalid pixel touches it" widened one
    side by a pixel and left a sliver normalised differently: 0.07 px instead of 0.03)."""
    import cv2

    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    got = cv2.warpAffine(
        invalid.astype(np.float32),
        M,
        (shape[1], shape[0]),
        flags=flags,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    return np.asarray(got > 1e-3)


def consistent(
    anchor: Anchor, crop: Crop, A: FloatArray, pixel: FloatArray, params: TrackerParams
) -> tuple[Anchor, Crop] | None:
    """The anchor's templates and the new crop normalised over the same part of the scene.

    The local normalisation leaves invalid pixels (saturated, masked) out of its sums, so a
    pixel next to a block that is invalid in one image only is normalised from other pixels
    in each image, and the two no longer match (half a template saturated in the new image
    moved Lucas-Kanade 0.04-0.11 px; 0.001-0.025 px on the raw intensities). With the new
    image's invalid pixels carried into the anchor's crop and the anchor's into the new crop
    (through the warp ``x = A (y - anchor.pixel) + pixel``, ``pixel`` the target's in the
    crop: the coarse search's answer), both are normalised again over the pixels valid in
    both, and the templates are cut again from the anchor's.

    None when nothing needs it: no normalisation, or every pixel valid in both within the
    templates' reach (the largest template, and the normalisation's Gaussian around it).
    """
    p = params
    if p.normalize_sigma_px <= 0 or anchor.crop is None:
        return None
    a_crop = anchor.crop
    a_valid, n_valid = a_crop.masks[0], crop.masks[0]
    A = np.asarray(A, dtype=np.float64)
    grow = float(np.linalg.svd(A, compute_uv=False)[0])
    big = max(p.lk_template_half_px)

    def whole(valid: NDArray[np.bool_], c: FloatArray, r: float) -> bool:
        h, w = valid.shape
        u0, v0 = max(math.floor(c[0] - r), 0), max(math.floor(c[1] - r), 0)
        u1, v1 = min(math.ceil(c[0] + r) + 1, w), min(math.ceil(c[1] + r) + 1, h)
        return bool(valid[v0:v1, u0:u1].all())

    ca = anchor.pixel - a_crop.origin
    cn = np.asarray(pixel, dtype=np.float64)
    reach_a = big + 3.0 * p.normalize_sigma_px * a_crop.scale + 2.0
    reach_n = big * grow + 3.0 * p.normalize_sigma_px * crop.scale + 2.0
    if whole(a_valid, ca, reach_a) and whole(n_valid, cn, reach_n):
        return None
    # Anchor crop pixel y <-> new crop pixel x = A (y - ca) + cn.
    to_new = np.hstack([A, (cn - A @ ca)[:, None]])
    Ainv = np.linalg.inv(A)
    to_anchor = np.hstack([Ainv, (ca - Ainv @ cn)[:, None]])
    a_both = a_valid & ~_carried(~n_valid, to_new, a_valid.shape)
    n_both = n_valid & ~_carried(~a_valid, to_anchor, n_valid.shape)
    a_new = _matched(a_crop.raw, a_both, a_crop.origin, p, a_crop.scale)
    n_new = _matched(crop.raw, n_both, crop.origin, p, crop.scale)
    again = _anchor(a_new, anchor.pixel, p, anchor.ncc_image, anchor.ncc_valid)
    return again, n_new
