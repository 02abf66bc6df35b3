"""Crops, pyramids and templates of the tracker (rovertrack/tracking/templates.py)."""

from __future__ import annotations

import cv2
import numpy as np

from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.photometric import local_normalize
from rovertrack.tracking.templates import (
    consistent,
    cut_anchor,
    cut_crop,
    ncc_template,
    pyramid_levels,
)


def image(seed: int = 0, size: int = 200) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((size, size), dtype=np.float32), (0, 0), 1.5)
    return np.asarray(np.clip(0.5 + 2.0 * (img - img.mean()), 0.0, 1.0), dtype=np.float32)


def test_crop_lies_on_the_image_pyramid_grid() -> None:
    p = TrackerParams(normalize_sigma_px=0.0)
    img = image()
    crop = cut_crop(img, None, np.array([97.3, 101.8]), (30.0, 20.0), p)
    assert crop is not None and len(crop.lk_images) == pyramid_levels(p) == 3
    step = 2 ** (pyramid_levels(p) - 1)
    assert np.all(crop.origin % step == 0)
    c0, r0 = (int(x) for x in crop.origin)
    h, w = crop.raw.shape
    assert np.array_equal(crop.raw, img[r0 : r0 + h, c0 : c0 + w])
    # Without normalisation NCC and LK match the raw pixels.
    assert np.array_equal(crop.lk_images[0], crop.raw)
    assert cut_crop(img, None, np.array([500.0, 500.0]), (10.0, 10.0), p) is None


def test_normalised_crop_feeds_ncc_and_lucas_kanade() -> None:
    p = TrackerParams(normalize_sigma_px=4.0)
    img = image(1)
    crop = cut_crop(img, None, np.array([100.0, 100.0]), (40.0, 40.0), p)
    assert crop is not None
    c0, r0 = (int(x) for x in crop.origin)
    h, w = crop.raw.shape
    part = img[r0 : r0 + h, c0 : c0 + w]
    assert np.array_equal(crop.raw, part)
    expected = local_normalize(part, sigma_px=4.0, floor=p.normalize_floor)
    assert np.allclose(crop.lk_images[0], expected, atol=1e-6)


def test_saturated_pixels_are_invalid_in_every_level() -> None:
    p = TrackerParams()
    img = image(2)
    img[90:100, 90:100] = 1.0
    crop = cut_crop(img, None, np.array([100.0, 100.0]), (40.0, 40.0), p)
    assert crop is not None
    c0, r0 = (int(x) for x in crop.origin)
    assert not crop.masks[0][95 - r0, 95 - c0] and crop.masks[0][60 - r0, 60 - c0]
    assert not crop.masks[2][95 // 4 - r0 // 4, 95 // 4 - c0 // 4]


def test_ncc_template_of_identity_is_the_anchor_image_around_the_pixel() -> None:
    p = TrackerParams()
    img = image(3)
    anchor = cut_anchor(img, None, np.array([100.0, 96.0]), p)
    assert len(anchor.lk) == len(p.lk_template_half_px)
    tpl, valid = ncc_template(anchor, np.eye(2), p)
    h = round(p.ncc_template_half_px / 2**p.ncc_level)
    assert tpl.shape == (2 * h + 1, 2 * h + 1) and valid.all()
    c = ((np.array([100.0, 96.0]) - anchor.origin) / 2**p.ncc_level).round().astype(int)
    expected = anchor.ncc_image[c[1] - h : c[1] + h + 1, c[0] - h : c[0] + h + 1]
    assert np.allclose(tpl, expected, atol=1e-5)


def test_consistent_normalises_both_images_over_the_pixels_valid_in_both() -> None:
    """A block saturated in the new image only: both crops are normalised again without it,
    and then agree pixel for pixel where they show the same scene (an integer shift)."""
    p = TrackerParams()
    img = np.asarray(0.1 + 0.8 * image(4, size=320), dtype=np.float32)
    d = np.array([8, -12])  # a multiple of the pyramid's step: the crops' grids line up
    new = np.roll(img, (int(d[1]), int(d[0])), axis=(0, 1))
    P = np.array([160.0, 160.0])
    anchor = cut_anchor(img, None, P, p)
    clean = cut_crop(new, None, P + d, (90.0, 90.0), p)
    assert clean is not None
    local = P + d - clean.origin
    assert consistent(anchor, clean, np.eye(2), local, p) is None  # nothing to do
    u, v = (int(x) for x in P + d)
    new[v - 20 : v + 20, u - 30 : u - 3] = 1.0  # saturated, in the new image only
    crop = cut_crop(new, None, P + d, (90.0, 90.0), p)
    assert crop is not None
    got = consistent(anchor, crop, np.eye(2), local, p)
    assert got is not None
    again, both = got
    # The same scene pixels, within 15 px of the target (away from the crops' borders).
    ys, xs = np.mgrid[-15:16, -15:16]
    ay, ax = (ys + P[1] - anchor.origin[1]).astype(int), (xs + P[0] - anchor.origin[0]).astype(int)
    ny, nx = (
        (ys + P[1] + d[1] - crop.origin[1]).astype(int),
        (xs + P[0] + d[0] - crop.origin[0]).astype(int),
    )
    assert again.mask0 is not None and again.image0 is not None
    valid = again.mask0[ay, ax] & both.masks[0][ny, nx]
    assert np.array_equal(again.mask0[ay, ax], both.masks[0][ny, nx])  # the same pixels left out
    assert 0.3 < valid.mean() < 0.9
    diff = np.abs(again.image0[ay, ax] - both.lk_images[0][ny, nx])[valid]
    assert float(diff.max()) < 1e-3
    # Normalised each over its own valid pixels they differ next to the block.
    assert anchor.image0 is not None
    before = np.abs(anchor.image0[ay, ax] - crop.lk_images[0][ny, nx])[valid]
    assert float(before.max()) > 0.05
    # The templates are cut again from the re-normalised anchor, at the same pixel.
    assert len(again.lk) == len(anchor.lk) and np.array_equal(again.pixel, anchor.pixel)
