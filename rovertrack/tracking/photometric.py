"""Illumination-robust images for matching: local contrast normalisation.

NCC (zero mean, unit norm over the template) and Lucas-Kanade with gain and bias absorb an
illumination change that is the same over the whole template. A moving sun changes the
*shading* of a rock across it instead: the lit side moves, a gradient of brightness turns
round, and both matchers then lock onto the shading rather than the texture. Subtracting the
local mean (a Gaussian of ``sigma_px``) and dividing by the local standard deviation (over the
same Gaussian, twice as wide) removes the low frequencies the shading lives in and keeps the
surface texture, which does not move with the sun.

Invalid pixels (saturated, masked) are left out of the local sums (normalised convolution), so
they neither darken nor brighten their neighbours; their output is 0. The filter runs on the
crop the tracker works on, never on a whole image.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import ShapeError

__all__ = ["local_normalize"]

# Weight below which a pixel's Gaussian neighbourhood is treated as empty.
_MIN_WEIGHT = 1e-3
# Standard deviation (pixels of the shrunk image) at which wide blurs are computed.
_SHRUNK_SIGMA = 3.0


def _blur(a: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
    """Gaussian blur of standard deviation ``sigma`` (pixels), reflected borders.

    A wide Gaussian only passes low frequencies, so it is computed on the image shrunk by
    ``f = 2**k`` (area averaging, ``sigma / f`` about 2 px there) and enlarged back
    bilinearly: the same field within ~1 % of its range, at a cost that no longer grows with
    ``sigma`` (an 8 px local normalisation of a 320x320 crop: 3 ms exact, ~0.5 ms so).
    """
    import cv2

    h, w = a.shape
    k = int(np.floor(np.log2(sigma / _SHRUNK_SIGMA))) if sigma > 2 * _SHRUNK_SIGMA else 0
    f = 2**k
    if k == 0 or min(h, w) < 4 * f:
        n = 2 * max(1, round(3.0 * sigma)) + 1
        return np.asarray(
            cv2.GaussianBlur(a, (n, n), sigma, borderType=cv2.BORDER_REFLECT), dtype=np.float32
        )
    hs, ws = -(-h // f), -(-w // f)
    # Pad to a multiple of f by reflection so that area averaging keeps the pixel grid.
    padded = cv2.copyMakeBorder(a, 0, hs * f - h, 0, ws * f - w, cv2.BORDER_REFLECT)
    small = cv2.resize(padded, (ws, hs), interpolation=cv2.INTER_AREA)
    # Area averaging over f x f blurs by f / sqrt(12) (level-0 pixels) already.
    s = float(np.sqrt(max(sigma**2 - f * f / 12.0, 0.25))) / f
    n = 2 * max(1, round(3.0 * s)) + 1
    small = cv2.GaussianBlur(small, (n, n), s, borderType=cv2.BORDER_REFLECT)
    # Shrunk pixel j covers level-0 pixels [f j, f j + f): its centre is f j + (f - 1) / 2.
    M = np.array([[f, 0.0, (f - 1.0) / 2.0], [0.0, f, (f - 1.0) / 2.0]])
    big = cv2.warpAffine(small, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.asarray(big, dtype=np.float32)


def local_normalize(
    image: Any,
    *,
    sigma_px: float = 3.0,
    valid: NDArray[np.bool_] | None = None,
    floor: float = 0.01,
) -> NDArray[np.float32]:
    """The image less its local mean, divided by its local standard deviation.

    Parameters
    ----------
    image : (H, W) ndarray
        Intensities (any scale; ``floor`` is in the same units).
    sigma_px : float
        Standard deviation of the Gaussian of the local mean, pixels (the local standard
        deviation uses ``2 * sigma_px``). Shading varying over more than a few ``sigma_px`` is
        removed.
    valid : (H, W) ndarray of bool, optional
        True where pixels carry information; others are left out of the local sums and are 0.
    floor : float
        Lowest local standard deviation divided by (keeps flat, noisy areas from being blown
        up), in image units.

    Returns
    -------
    (H, W) ndarray of float32
        Unitless, about zero mean and unit local variance where there is texture.

    Raises
    ------
    ShapeError
        For an image that is not 2-D, a mask of another shape, a non-positive ``sigma_px`` or
        ``floor``.

    Examples
    --------
    A texture under a brightness ramp and a gain is the same texture after normalisation:

    >>> rng = np.random.default_rng(0)
    >>> import cv2
    >>> tex = cv2.GaussianBlur(rng.random((64, 64)).astype(np.float32), (0, 0), 1.0)
    >>> ramp = np.linspace(0.0, 0.5, 64, dtype=np.float32)[None, :]
    >>> a, b = local_normalize(tex), local_normalize(0.6 * tex + ramp + 0.1)
    >>> bool(np.abs(a - b)[16:-16, 16:-16].max() < 0.15)
    True
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        msg = f"image: expected a 2-D image, got shape {img.shape}"
        raise ShapeError(msg)
    if not (np.isfinite(sigma_px) and sigma_px > 0 and np.isfinite(floor) and floor > 0):
        msg = f"sigma_px, floor: expected positive numbers, got {sigma_px!r}, {floor!r}"
        raise ShapeError(msg)
    if valid is None:
        finite = np.isfinite(img)
        w = finite.astype(np.float32) if not finite.all() else None
    else:
        v = np.asarray(valid)
        if v.shape != img.shape:
            msg = f"valid: expected shape {img.shape} (the image's), got {v.shape}"
            raise ShapeError(msg)
        w = (v.astype(np.bool_) & np.isfinite(img)).astype(np.float32)
    if w is None:
        d = img - _blur(img, sigma_px)
        var = _blur(d * d, 2.0 * sigma_px)
        out = d / np.sqrt(np.maximum(var, 0.0) + floor * floor)
        return np.asarray(out, dtype=np.float32)
    x = np.where(w > 0, img, 0.0).astype(np.float32)
    W1 = _blur(w, sigma_px)
    mean = _blur(x, sigma_px) / np.maximum(W1, _MIN_WEIGHT)
    d = np.asarray((x - mean) * w, dtype=np.float32)
    W2 = _blur(w, 2.0 * sigma_px)
    local_var = _blur(d * d, 2.0 * sigma_px) / np.maximum(W2, _MIN_WEIGHT)
    norm = d / np.sqrt(np.maximum(local_var, 0.0) + floor * floor)
    return np.asarray(np.where((W1 < _MIN_WEIGHT) | (w == 0), 0.0, norm), dtype=np.float32)
