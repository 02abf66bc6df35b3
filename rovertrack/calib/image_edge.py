"""The pixels on an image's edge, and the pinhole scale whose edge fits inside a camera.

Shared by the distortion models' ``linearized`` (pinhole, fisheye) and by rectification, which
all ask where an image's border goes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import CalibrationError

__all__ = ["edge_pixels", "edge_scale"]

BoolArray = NDArray[np.bool_]


def edge_pixels(width: int, height: int, step: float = 1.0) -> FloatArray:
    """Pixel centres along the border of a ``width x height`` image, (N, 2).

    Top, bottom, left and right rows in that order, every ``step`` pixels, the corners included.
    """
    u = np.append(np.arange(0.0, width - 1, step), width - 1.0)
    v = np.append(np.arange(0.0, height - 1, step), height - 1.0)
    top = np.column_stack([u, np.zeros_like(u)])
    bottom = np.column_stack([u, np.full_like(u, height - 1.0)])
    left = np.column_stack([np.zeros_like(v), v])
    right = np.column_stack([np.full_like(v, width - 1.0), v])
    return np.concatenate([top, bottom, left, right])


def edge_scale(model: Any, w: int, h: int) -> float:
    """Smallest scale whose ``w x h`` centred pinhole image edge projects inside ``model``.

    ``model`` is a pinhole-like camera (``fx``, ``fy``, ``width``, ``height`` and
    ``_project_cam``): the edge's rays at a scale are bracketed by doubling, then bisected.
    """
    b = edge_pixels(w, h)
    # Rays of the new image's edge at scale 1: x = (u - cx') / fx, y = (v - cy') / fy.
    bx = (b[:, 0] - (w - 1) / 2.0) / model.fx
    by = (b[:, 1] - (h - 1) / 2.0) / model.fy

    def inside(lam: FloatArray) -> BoolArray:
        pc = np.stack([lam * bx, lam * by, np.ones_like(lam)], axis=1)
        uv = model._project_cam(pc)[0]
        with np.errstate(invalid="ignore"):
            res: BoolArray = (
                (uv[:, 0] >= 0.0)
                & (uv[:, 0] <= model.width - 1.0)
                & (uv[:, 1] >= 0.0)
                & (uv[:, 1] <= model.height - 1.0)
            )
        return res

    axis = model._project_cam(np.array([[0.0, 0.0, 1.0]]))[0][0]
    if not (0.0 <= axis[0] <= model.width - 1.0 and 0.0 <= axis[1] <= model.height - 1.0):
        msg = "linearized: the optical axis does not project inside the image"
        raise CalibrationError(msg)
    lo = np.zeros(bx.size)
    hi = np.ones(bx.size)
    for _ in range(80):
        out = ~inside(hi)
        if out.all():
            break
        lo = np.where(out, lo, hi)
        hi = np.where(out, hi, 2.0 * hi)
    else:
        msg = "linearized: the image has no edge in some direction"
        raise CalibrationError(msg)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = inside(mid)
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return float(np.max(1.0 / lo))
