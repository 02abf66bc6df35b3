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
stops; :attr:`Crop.raw` keeps the raw level-0 intensities).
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

__all__ = ["Anchor", "Crop", "cut_anchor", "cut_crop", "ncc_template", "pyramid_levels"]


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
    # The level-0 crop the templates were cut from (what LK matches: locally normalised),
    # and its validity; pixel p of the image is p - origin there.
    image0: NDArray[np.float32] | None = None
    mask0: NDArray[np.bool_] | None = None


@dataclass(frozen=True, eq=False)
class Crop:
    """The pyramid of a crop of an image; pixel ``p`` of the image is ``p - origin`` here."""

    origin: FloatArray  # (u, v) of the crop's top-left pixel, multiples of 2**(levels - 1)
    raw: NDArray[np.float32]  # the level-0 crop's raw intensities
    masks: list[NDArray[np.bool_]]
    lk_images: list[NDArray[np.float32]]  # what NCC and LK match (locally normalised)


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
    from rovertrack.tracking.pyramid import build_pyramid, valid_mask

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
    matched = part
    every = bool(valid.all())
    if params.normalize_sigma_px > 0:
        from rovertrack.tracking.photometric import local_normalize

        matched = local_normalize(
            part,
            sigma_px=params.normalize_sigma_px * float(scale),
            valid=None if every else valid,
            floor=params.normalize_floor,
        )
    pyr, masks = build_pyramid(matched, n, mask=None if every else valid)
    origin = np.array([c0, r0], dtype=np.float64)
    return Crop(origin, part, list(masks), list(pyr))


def cut_anchor(
    img: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    pixel: FloatArray,
    params: TrackerParams,
) -> Anchor:
    """Cut the templates of a new anchor at ``pixel`` of ``img``."""
    from rovertrack.tracking.lk import make_template

    p = params
    L, k = p.ncc_level, p.lk_levels
    big = max(p.lk_template_half_px)
    reach = max(p.ncc_template_half_px * p.reanchor_scale**2, (big + 3) * 2 ** (k - 1))
    reach += 4 * 2 ** (pyramid_levels(params) - 1) + 4
    crop = cut_crop(img, mask, pixel, (reach, reach), params)
    assert crop is not None  # the pixel is on the image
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
        ncc_image=np.ascontiguousarray(crop.lk_images[L], dtype=np.float32),
        ncc_valid=np.asarray(crop.masks[L], dtype=np.float32),
        lk=lk,
        lk_fine=fine,
        small=small,
        image0=crop.lk_images[0],
        mask0=crop.masks[0],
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
