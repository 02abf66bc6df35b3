"""Point clouds as plain arrays: checked inputs, clouds from range maps, crops.

Pure numpy, no Open3D. A cloud is an ``(N, 3)`` float64 array of points in metres, with
optional per-point colours: ``(N,)`` intensities or ``(N, 3)`` RGB, both in ``[0, 1]``.
Rows with a non-finite point or colour are *missing data* (a pixel where stereo failed), not
an error: :func:`as_cloud` drops them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ShapeError

__all__ = ["as_cloud", "bounds", "box_mask", "points_from_range"]

BoolArray = NDArray[np.bool_]


def _as_float(x: ArrayLike, name: str) -> FloatArray:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name}: expected a numeric array, got {type(x).__name__}"
        raise ShapeError(msg) from err


def as_cloud(
    points: ArrayLike,
    colors: ArrayLike | None = None,
    *,
    name: str = "points",
    colors_name: str = "colors",
) -> tuple[FloatArray, FloatArray | None]:
    """Check a cloud and drop its rows with a non-finite point or colour.

    Parameters
    ----------
    points : (N, 3) array_like of float, metres
    colors : (N,) or (N, 3) array_like of float in [0, 1], optional
        Intensities or RGB colours of the points.
    name, colors_name : str
        The arguments' names for error messages.

    Returns
    -------
    points : (M, 3) ndarray of float64, metres
        The finite rows, ``M <= N`` (the input itself when every row is finite and float64:
        treat it as read-only).
    colors : (M,) or (M, 3) ndarray of float64, or None

    Raises
    ------
    ShapeError
        If ``points`` is not ``(N, 3)``, ``colors`` is not ``(N,)`` / ``(N, 3)`` with the same
        ``N``, or a finite colour lies outside ``[0, 1]``.

    Examples
    --------
    >>> p, c = as_cloud([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]], [0.5, 0.2])
    >>> p.shape, c.tolist()
    ((1, 3), [0.5])
    >>> as_cloud(np.zeros((4, 2)), name="source_points")
    Traceback (most recent call last):
    ...
    rovertrack.errors.ShapeError: source_points: expected shape (N, 3), got (4, 2)
    """
    p = _as_float(points, name)
    if p.ndim != 2 or p.shape[1] != 3:
        msg = f"{name}: expected shape (N, 3), got {p.shape}"
        raise ShapeError(msg)
    keep = np.isfinite(p[:, 0] + p[:, 1] + p[:, 2])  # one pass; NaN and inf propagate
    c: FloatArray | None = None
    if colors is not None:
        c = _as_float(colors, colors_name)
        if c.ndim not in (1, 2) or len(c) != len(p) or (c.ndim == 2 and c.shape[1] != 3):
            msg = f"{colors_name}: expected shape ({len(p)},) or ({len(p)}, 3), got {c.shape}"
            raise ShapeError(msg)
        finite = np.isfinite(c if c.ndim == 1 else c[:, 0] + c[:, 1] + c[:, 2])
        keep &= finite
        kept = c if keep.all() else c[keep]
        if kept.size and (kept.min() < 0.0 or kept.max() > 1.0):
            msg = (
                f"{colors_name}: expected values in [0, 1], "
                f"got [{kept.min():.6g}, {kept.max():.6g}]"
            )
            raise ShapeError(msg)
        c = kept if not keep.all() else c
    return (p if keep.all() else p[keep]), c


def points_from_range(
    model: CameraModel,
    range_m: ArrayLike,
    image: ArrayLike | None = None,
    *,
    step: int = 1,
) -> tuple[FloatArray, FloatArray | None]:
    """The 3D points of a range map, in the camera model's frame (``model.frame``).

    Each pixel's point is ``origin + range * direction`` of ``model.unproject`` (the range is
    metres along the unit ray from its origin, as :meth:`Traverse.depth
    <rovertrack.datasets.traverse.Traverse.depth>` and the simulator define it), so a
    CAHVORE fish-eye's moving entrance pupil is honoured.

    Parameters
    ----------
    model : CameraModel
        The camera of the range map; its frame is the points' frame (e.g. ``"rover"``).
    range_m : (H, W) array_like of float, metres
        NaN (or any non-finite value, or a value <= 0) where there is no data.
    image : (H, W) or (H, W, 3) array_like of float in [0, 1], optional
        Intensities or colours of the same pixels.
    step : int
        Take every ``step``-th row and column (1: every pixel).

    Returns
    -------
    points : (M, 3) ndarray of float64, metres in ``model.frame``
        One row per pixel with data, in row-major pixel order.
    colors : (M,) or (M, 3) ndarray of float64, or None
        The image values of those pixels (None without ``image``).

    Raises
    ------
    ShapeError
        If ``range_m`` is not the model's image size, ``image`` not the same size or
        ``step`` not a positive integer.
    """
    r = _as_float(range_m, "range_m")
    if r.shape != (model.height, model.width):
        size = (model.height, model.width)
        msg = f"range_m: expected the model's image size {size}, got {r.shape}"
        raise ShapeError(msg)
    if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < 1:
        msg = f"step: expected a positive integer, got {step!r}"
        raise ShapeError(msg)
    img: FloatArray | None = None
    if image is not None:
        img = _as_float(image, "image")
        if img.shape[:2] != r.shape or img.ndim not in (2, 3) or img.shape[2:] not in ((), (3,)):
            msg = f"image: expected shape {r.shape} or {(*r.shape, 3)}, got {img.shape}"
            raise ShapeError(msg)
    step = int(step)
    vv, uu = np.mgrid[0 : r.shape[0] : step, 0 : r.shape[1] : step]
    rs = r[::step, ::step].ravel()
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(rs) & (rs > 0.0)
    pixels = np.stack([uu.ravel()[ok], vv.ravel()[ok]], axis=1).astype(np.float64)
    origins, directions = model.unproject(pixels)
    points = origins + rs[ok, None] * directions
    colors: FloatArray | None = None
    if img is not None:
        flat = img[::step, ::step].reshape(len(rs), -1)[ok]
        colors = flat[:, 0].copy() if img.ndim == 2 else flat
    return np.asarray(points, dtype=np.float64), colors


def _columns(points: FloatArray, T: FloatArray | None) -> list[FloatArray]:
    """The x, y, z columns of ``T @ points`` (column by column: much faster than a matmul
    of a tall (N, 3) array)."""
    if T is None or np.array_equal(T, np.eye(4)):
        return [points[:, k] for k in range(3)]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return [T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3] for k in range(3)]


def box_mask(
    points: ArrayLike,
    lo: ArrayLike,
    hi: ArrayLike,
    *,
    margin_m: float = 0.0,
    T: ArrayLike | None = None,
) -> BoolArray:
    """Which points lie inside the axis-aligned box ``[lo - margin, hi + margin]``.

    Parameters
    ----------
    points : (N, 3) array_like of float64, metres
    lo, hi : (3,) array_like of float64, metres
        Corners of the box, in the frame of ``T @ points``.
    margin_m : float
        Grow the box by this much on every side.
    T : (4, 4) array_like, optional
        Move the points by this rigid transform first (``T_box_from_points``).

    Returns
    -------
    inside : (N,) ndarray of bool

    Examples
    --------
    >>> box_mask([[0.0, 0, 0], [2.0, 0, 0]], [0, 0, 0], [1, 1, 1], margin_m=0.5).tolist()
    [True, False]
    """
    p = _as_float(points, "points").reshape(-1, 3)
    a = _as_float(lo, "lo") - margin_m
    b = _as_float(hi, "hi") + margin_m
    inside = np.ones(len(p), dtype=np.bool_)
    for k, col in enumerate(_columns(p, None if T is None else _as_float(T, "T"))):
        inside &= (col >= a[k]) & (col <= b[k])
    return inside


def bounds(points: ArrayLike, T: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
    """Corners ``(lo, hi)`` of the axis-aligned bounding box of ``T @ points``.

    Examples
    --------
    >>> lo, hi = bounds([[0.0, 1, 2], [3.0, -1, 0]])
    >>> lo.tolist(), hi.tolist()
    ([0.0, -1.0, 0.0], [3.0, 1.0, 2.0])
    """
    p = _as_float(points, "points").reshape(-1, 3)
    cols = _columns(p, None if T is None else _as_float(T, "T"))
    return np.array([c.min() for c in cols]), np.array([c.max() for c in cols])
