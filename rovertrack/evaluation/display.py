"""The display stretch of a grey image, shared by the contact sheet and the overlays.

:func:`display_stretch`: the image stretched linearly between its 0.5th and 99.5th percentiles
(finite pixels), then brightened by a gamma that puts its median at mid-grey (gamma between 0.4
and 1; never darkened). A flight product fills a fraction of its bit depth (the MSL Navcam NRB
product holds 35..793 of 4095, median 133, with a few bright arm highlights), so a linear
stretch alone leaves most of the scene in the darkest quarter. Display only: no measurement
reads these pixels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["GAMMA_RANGE", "STRETCH_PERCENTILES", "display_stretch"]

#: Percentiles of an image mapped to black and white.
STRETCH_PERCENTILES = (0.5, 99.5)
#: Bounds of the gamma that puts the stretched median at mid-grey (< 1 brightens).
GAMMA_RANGE = (0.4, 1.0)


def display_stretch(image: NDArray[Any]) -> NDArray[np.uint8]:
    """A grey image as uint8 for display: percentile stretch, then a gamma to a mid-grey median.

    Parameters
    ----------
    image : (H, W) array_like of numbers
        Any range (a traverse image in [0, 1], raw 12-bit counts...); NaN pixels become black.

    Returns
    -------
    (H, W) ndarray of uint8
        The :data:`STRETCH_PERCENTILES` of the finite pixels at 0 and 255, the median at 128
        when a gamma in :data:`GAMMA_RANGE` can put it there. A constant image is all black.

    Examples
    --------
    >>> out = display_stretch(np.linspace(0.0, 0.1, 100).reshape(10, 10))
    >>> int(out.min()), int(out.max())
    (0, 255)
    """
    img = np.asarray(image, dtype=np.float64)
    finite = img[np.isfinite(img)]
    if finite.size == 0:
        return np.zeros(img.shape, dtype=np.uint8)
    lo, hi = np.percentile(finite, STRETCH_PERCENTILES)
    if not hi > lo:
        return np.zeros(img.shape, dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        x = np.clip((np.nan_to_num(img, nan=float(lo)) - lo) / (hi - lo), 0.0, 1.0)
    median = float(np.clip((np.median(finite) - lo) / (hi - lo), 1e-6, 1.0 - 1e-6))
    gamma = float(np.clip(np.log(0.5) / np.log(median), *GAMMA_RANGE))
    return np.asarray(np.round(255.0 * x**gamma), dtype=np.uint8)
