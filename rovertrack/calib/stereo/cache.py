"""A cache of rectifications for stereo pairs that move rigidly (:class:`RectificationCache`)."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.stereo.rectify import (
    _MIN_BASELINE_M,
    _MIN_SIN_BASELINE_AXIS,
    RectifiedPair,
    _centre_and_axis,
    rectify_pair,
)

__all__ = ["RectificationCache"]

# Points (the pair's frame: x along the baseline, z along the left axis) whose pixels in both
# models identify a pair's geometry, and the rounding of those pixels.
_SIGNATURE_POINTS = np.array(
    [[x * r, y * r, r] for r in (1.0, 10.0) for x in (-0.3, 0.0, 0.3) for y in (-0.3, 0.0, 0.3)]
)
_SIGNATURE_PX = 1e-6


def _pair_frame(left: CameraModel, right: CameraModel) -> FloatArray | None:
    """``T_frame_from_pair``: origin at the left centre, x along the baseline, z along the left
    optical axis made perpendicular to it (moves rigidly with the two cameras). None for a
    pair :func:`rectify_pair` refuses (no baseline, or one along the view)."""
    c_l, a_l = _centre_and_axis(left, "left")
    c_r, _ = _centre_and_axis(right, "right")
    b = c_r - c_l
    nb = float(np.linalg.norm(b))
    if nb < _MIN_BASELINE_M:
        return None
    x = b / nb
    z = a_l - float(a_l @ x) * x
    nz = float(np.linalg.norm(z))
    if nz < _MIN_SIN_BASELINE_AXIS:
        return None
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z / nz, x), z / nz])
    T[:3, 3] = c_l
    return T


def _signature(model: CameraModel) -> tuple[Any, ...]:
    """What identifies a model (in the pair's frame): its type, size and the pixels of fixed
    points, rounded to 1e-6 px."""
    uv = np.nan_to_num(np.asarray(model.project(_SIGNATURE_POINTS)), nan=-1e9)
    return (type(model).__name__, model.width, model.height, *np.round(uv / _SIGNATURE_PX).ravel())


class RectificationCache:
    """:func:`rectify_pair` for pairs that move rigidly: computed once per pair geometry.

    A mast's stereo pair turns with its pan-tilt head and the body cameras move with the rover,
    but each pair's geometry relative to itself stays put, and rectification commutes with a
    rigid motion of both cameras (:meth:`RectifiedPair.moved`). Each pair is expressed in its
    own frame (left centre, baseline, left optical axis), identified by where both models put
    fixed points of that frame (to 1e-6 px), rectified there once and moved to where it is.
    The answer equals :func:`rectify_pair`'s to rounding (~1e-12 m, 1e-9 px); finding the
    field of view is what it saves (~20 ms for a 1024x1024 CAHVOR pair).

    Parameters
    ----------
    size : int
        Pair geometries kept (least recently used dropped first).
    """

    def __init__(self, size: int = 4) -> None:
        self._size = int(size)
        self._pairs: OrderedDict[tuple[Any, ...], RectifiedPair] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __call__(self, left: CameraModel, right: CameraModel, **options: Any) -> RectifiedPair:
        """``rectify_pair(left, right, **options)``, from the cache when it can."""
        T = _pair_frame(left, right) if left.frame == right.frame else None
        if T is None:
            return rectify_pair(left, right, **options)  # raises, saying why
        T_pair_from_frame = np.linalg.inv(T)
        l0 = left.transformed(T_pair_from_frame, frame="pair")
        r0 = right.transformed(T_pair_from_frame, frame="pair")
        key = (_signature(l0), _signature(r0), tuple(sorted(options.items())))
        base = self._pairs.get(key)
        if base is None:
            self.misses += 1
            base = rectify_pair(l0, r0, **options)
            self._pairs[key] = base
            while len(self._pairs) > self._size:
                self._pairs.popitem(last=False)
        else:
            self.hits += 1
            self._pairs.move_to_end(key)
        return base.moved(T, left, right)
