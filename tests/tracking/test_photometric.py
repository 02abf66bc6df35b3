"""Local contrast normalisation (rovertrack/tracking/photometric.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from rovertrack.errors import ShapeError
from rovertrack.tracking.photometric import local_normalize


def texture(seed: int, shape: tuple[int, int] = (96, 96)) -> NDArray[np.float32]:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random(shape, dtype=np.float32), (0, 0), 1.2)
    return np.asarray(0.5 + 2.0 * (img - img.mean()), dtype=np.float32)


def test_gain_bias_and_shading_ramp_are_removed() -> None:
    tex = texture(0)
    yy, xx = np.mgrid[0:96, 0:96].astype(np.float32)
    shading = 0.004 * xx - 0.003 * yy  # a lit side that changes across the patch
    a = local_normalize(tex, sigma_px=3.0)
    b = local_normalize(0.5 * tex + shading + 0.2, sigma_px=3.0)
    inner = (slice(12, -12), slice(12, -12))
    assert np.abs(a - b)[inner].max() < 0.1  # unitless, against local std ~1
    assert 0.7 < float(a[inner].std()) < 1.3
    # The raw images differ by far more than the texture's contrast.
    assert np.abs(tex - (0.5 * tex + shading + 0.2)).max() > tex.std()


def test_invalid_pixels_do_not_leak_into_valid_ones() -> None:
    tex = texture(1)
    valid = np.ones(tex.shape, dtype=bool)
    valid[40:50, 30:60] = False
    dark, bright = tex.copy(), tex.copy()
    dark[~valid], bright[~valid] = 0.0, 1.0
    a = local_normalize(dark, sigma_px=3.0, valid=valid)
    b = local_normalize(bright, sigma_px=3.0, valid=valid)
    assert np.abs(a - b).max() < 1e-5
    assert np.all(a[~valid] == 0.0)
    # Non-finite pixels are invalid when no mask is given.
    c = tex.copy()
    c[~valid] = np.nan
    assert np.abs(local_normalize(c, sigma_px=3.0) - a).max() < 1e-5


def test_flat_image_is_not_blown_up() -> None:
    rng = np.random.default_rng(2)
    flat = (0.3 + 0.001 * rng.standard_normal((64, 64))).astype(np.float32)
    out = local_normalize(flat, sigma_px=3.0, floor=0.01)
    assert float(np.abs(out).max()) < 0.5  # noise of 0.001 over the floor of 0.01


def test_bad_input() -> None:
    with pytest.raises(ShapeError, match="2-D"):
        local_normalize(np.zeros((4, 4, 3)))
    with pytest.raises(ShapeError, match="sigma_px"):
        local_normalize(np.zeros((8, 8)), sigma_px=0.0)
    with pytest.raises(ShapeError, match=r"valid: expected shape \(8, 8\)"):
        local_normalize(np.zeros((8, 8)), valid=np.ones((4, 4), dtype=bool))


@pytest.mark.parametrize("sigma", [2.0, 5.0, 8.0, 16.0, 30.0])
def test_wide_blurs_on_a_shrunk_image_match_the_exact_gaussian(sigma: float) -> None:
    import cv2

    from rovertrack.tracking.photometric import _blur

    rng = np.random.default_rng(4)
    noise = rng.random((317, 301)).astype(np.float32)
    img = np.asarray(cv2.GaussianBlur(noise, (0, 0), 1.0), dtype=np.float32)
    n = 2 * max(1, round(3 * sigma)) + 1
    exact = cv2.GaussianBlur(img, (n, n), sigma, borderType=cv2.BORDER_REFLECT)
    m = round(3 * sigma)  # away from the borders, which both reflect differently
    err = np.abs(_blur(img, sigma) - exact)[m:-m, m:-m].max()
    # next to the texture the normalisation keeps (the image's own contrast)
    assert err < 0.01 * float(img.std())
