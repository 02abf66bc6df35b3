"""Pictures of a handoff (pure arrays; the CLI writes them): the synthetic image, its mask and a
match overlay.

:func:`synthetic_png_arrays` gives the synthetic body image (8-bit, black where there is no
data, as the paper's figure 4) and its mask; :func:`match_overlay` puts a crop of the synthetic
image beside the same crop of the real body image, with the synthetic target (green), the prior
(blue), the answer (red) and the truth (yellow, when known) marked.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.handoff.handoff import HandoffResult

__all__ = ["match_overlay", "synthetic_png_arrays", "to_uint8"]


def to_uint8(image: NDArray[Any], mask: NDArray[np.bool_] | None = None) -> NDArray[np.uint8]:
    """An image in [0, 1] as 8 bits; 0 where ``mask`` is False.

    Examples
    --------
    >>> to_uint8(np.array([[0.0, 0.5, 2.0]])).tolist()
    [[0, 128, 255]]
    """
    a = np.nan_to_num(np.asarray(image, dtype=np.float64), nan=0.0)
    out = np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)
    if mask is not None:
        out[~np.asarray(mask, dtype=np.bool_)] = 0
    return out


def synthetic_png_arrays(
    result: HandoffResult,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]] | None:
    """The synthetic image and its mask (255 = data) as 8-bit arrays; None without one."""
    if result.synthetic is None:
        return None
    r = result.synthetic
    return to_uint8(r.image, r.mask), (r.mask.astype(np.uint8) * 255)


def _mark(img: NDArray[Any], uv: Any, colour: tuple[int, int, int], scale: float) -> None:
    import cv2

    p = np.asarray(uv, dtype=np.float64)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        return
    # Pixel centres of the magnified image: u -> u * scale + (scale - 1) / 2.
    c = (round(float(p[0]) * scale + (scale - 1) / 2), round(float(p[1]) * scale + (scale - 1) / 2))
    cv2.drawMarker(img, c, colour, cv2.MARKER_CROSS, 16, 1, cv2.LINE_AA)


def match_overlay(
    result: HandoffResult,
    body_image: NDArray[Any],
    *,
    truth: Any = None,
    half_px: int = 96,
    scale: int = 2,
) -> NDArray[np.uint8]:
    """Synthetic and real crops side by side (BGR, ``scale`` times magnified), with markers.

    The crop is centred on the answer (the prior when the handoff failed); green: the target in
    the synthetic image, blue: the prior, red: the answer, yellow: ``truth``.
    """
    import cv2

    centre = result.pixel if np.all(np.isfinite(result.pixel)) else result.prior_pixel
    H, W = np.shape(body_image)
    if not np.all(np.isfinite(centre)):
        centre = np.array([(W - 1) / 2.0, (H - 1) / 2.0])
    cu, cv = (round(float(x)) for x in centre)
    u0, v0 = cu - half_px, cv - half_px
    n = 2 * half_px + 1

    def crop(a: NDArray[np.uint8]) -> NDArray[np.uint8]:
        out = np.zeros((n, n), np.uint8)
        a0, a1 = max(v0, 0), min(v0 + n, a.shape[0])
        b0, b1 = max(u0, 0), min(u0 + n, a.shape[1])
        if a0 < a1 and b0 < b1:
            out[a0 - v0 : a1 - v0, b0 - u0 : b1 - u0] = a[a0:a1, b0:b1]
        return out

    real = crop(to_uint8(body_image))
    syn_arrays = synthetic_png_arrays(result)
    syn = crop(syn_arrays[0]) if syn_arrays is not None else np.zeros_like(real)
    panels: list[NDArray[np.uint8]] = []
    off = np.array([u0, v0], dtype=np.float64)
    for k, panel in enumerate((syn, real)):
        big = cv2.resize(panel, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        rgb = np.ascontiguousarray(cv2.cvtColor(big, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        if k == 0:
            _mark(rgb, result.synthetic_pixel - off, (0, 255, 0), scale)
        else:
            _mark(rgb, result.prior_pixel - off, (255, 0, 0), scale)
            if truth is not None:
                _mark(rgb, np.asarray(truth) - off, (0, 255, 255), scale)
            _mark(rgb, result.pixel - off, (0, 0, 255), scale)
        panels.append(rgb)
    return np.concatenate(panels, axis=1)
