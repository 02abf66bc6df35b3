"""Masked matching of a synthetic view against the real image (rovertrack/handoff/match.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.handoff.match import MatchParams, match_synthetic

SHIFT = np.array([3.3, -2.6])  # real = synthetic moved by this (px)
PARAMS = MatchParams(ncc_template_half_px=16, lk_template_half_px=10, lk_levels=2)


def _scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.random((160, 160)).astype(np.float32), (0, 0), 1.5)
    base = (base - base.min()) / (base.max() - base.min())
    M = np.array([[1.0, 0.0, SHIFT[0]], [0.0, 1.0, SHIFT[1]]])
    real = cv2.warpAffine(base, M, (160, 160), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return base, real


def _masks(seed: int, fill: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic and real images with invalid blocks (filled with ``fill``) on both sides."""
    syn, real = _scene(seed)
    smask = np.ones(syn.shape, bool)
    smask[70:84, 60:76] = False  # no mast data: left of the target, inside the template
    rmask = np.ones(real.shape, bool)
    rmask[86:96, 84:98] = False  # saturated in the real image, inside the template's footprint
    syn, real = syn.copy(), real.copy()
    syn[~smask] = fill
    real[~rmask] = fill
    return syn, smask, real, rmask


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_masked_match_ignores_invalid_pixels_on_both_sides(seed: int) -> None:
    target = np.array([80.4, 79.7])
    truth = target + SHIFT
    answers = []
    for fill in (0.0, 1.0, 7.5):  # whatever the invalid pixels hold
        syn, smask, real, rmask = _masks(seed, fill)
        m = match_synthetic(syn, smask, target, real, target, (8.0, 8.0), image_mask=rmask,
                            params=PARAMS)  # fmt: skip
        assert m.status == "ok", m.reason
        assert float(np.hypot(*(m.pixel - truth))) < 0.05  # px
        answers.append(m.pixel)
    assert np.allclose(answers[0], answers[1], atol=1e-4) and np.allclose(
        answers[0], answers[2], atol=1e-4
    )


def test_without_masks_the_invalid_pixels_corrupt_the_match() -> None:
    """The masks matter: the same images, masks ignored, land off or fail."""
    target = np.array([80.4, 79.7])
    truth = target + SHIFT
    errs = []
    for seed in (0, 1, 2):
        syn, _, real, _ = _masks(seed, 7.5)
        m = match_synthetic(syn, np.ones(syn.shape, bool), target, real, target, (8.0, 8.0),
                            params=PARAMS)  # fmt: skip
        errs.append(float(np.hypot(*(m.pixel - truth))) if m.ok else np.inf)
    assert max(errs) > 0.05


def test_failures_are_results() -> None:
    syn, real = _scene(0)
    target = np.array([80.0, 80.0])
    empty = np.zeros(syn.shape, bool)
    m = match_synthetic(syn, empty, target, real, target, (8.0, 8.0), params=PARAMS)
    assert (m.status, m.reason) == ("failed", "template_without_data") and not m.ok
    flat = np.full(syn.shape, 0.5, np.float32)
    m = match_synthetic(flat, ~empty, target, real, target, (8.0, 8.0), params=PARAMS)
    assert m.status == "failed" and m.reason == "ncc_no_texture"
    other, _ = _scene(9)  # another scene: nothing matches
    m = match_synthetic(other, ~empty, target, real, target, (8.0, 8.0), params=PARAMS)
    assert m.status == "failed" and m.reason.startswith("ncc_"), m.reason
    assert np.isnan(m.pixel).all()


def test_bad_inputs_are_named() -> None:
    syn, real = _scene(0)
    ok = np.ones(syn.shape, bool)
    with pytest.raises(ShapeError, match="synthetic_mask: expected shape"):
        match_synthetic(syn, ok[:10], (80.0, 80.0), real, (80.0, 80.0), (8.0, 8.0))
    with pytest.raises(ShapeError, match="image_mask: expected shape"):
        match_synthetic(syn, ok, (80.0, 80.0), real, (80.0, 80.0), (8.0, 8.0), image_mask=ok[:5])
    with pytest.raises(ShapeError, match="prior_pixel: expected two finite numbers"):
        match_synthetic(syn, ok, (80.0, 80.0), real, (np.nan, 80.0), (8.0, 8.0))
