"""Disparity and depth (``z = f B / d``), and a rectified disparity map's points and ranges."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray
from rovertrack.calib.stereo.rectify import RectifiedPair
from rovertrack.errors import ShapeError

__all__ = [
    "depth_to_disparity",
    "disparity_to_depth",
    "disparity_to_points",
    "disparity_to_range",
]


def _check_fb(focal_px: float, baseline_m: float) -> float:
    if not (np.isfinite(focal_px) and focal_px > 0):
        msg = f"focal_px: expected a positive focal length in pixels, got {focal_px}"
        raise ValueError(msg)
    if not (np.isfinite(baseline_m) and baseline_m > 0):
        msg = f"baseline_m: expected a positive baseline in metres, got {baseline_m}"
        raise ValueError(msg)
    return float(focal_px) * float(baseline_m)


def _reciprocal_fb(x: ArrayLike, fb: float) -> FloatArray:
    arr = np.asarray(x, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(np.isfinite(arr) & (arr > 0), fb / arr, np.nan)
    return np.asarray(out, dtype=np.float64)


def disparity_to_depth(disparity: ArrayLike, focal_px: float, baseline_m: float) -> FloatArray:
    """Depth along the rectified optical axis of a disparity: ``z = f B / d``.

    Parameters
    ----------
    disparity : array_like of float, pixels
        ``u_left - u_right`` in rectified images (OpenCV's SGBM output divided by 16).
    focal_px : float
        Rectified focal length, pixels.
    baseline_m : float
        Baseline, metres.

    Returns
    -------
    depth_m : ndarray of float64, the shape of ``disparity``
        NaN where the disparity is not positive and finite.

    Examples
    --------
    >>> disparity_to_depth([50.0, 0.0, -1.0], 1000.0, 0.2).tolist()
    [4.0, nan, nan]
    """
    return _reciprocal_fb(disparity, _check_fb(focal_px, baseline_m))


def depth_to_disparity(depth_m: ArrayLike, focal_px: float, baseline_m: float) -> FloatArray:
    """Disparity of a depth along the rectified optical axis: ``d = f B / z``.

    Parameters
    ----------
    depth_m : array_like of float, metres
    focal_px : float
        Rectified focal length, pixels.
    baseline_m : float
        Baseline, metres.

    Returns
    -------
    disparity : ndarray of float64, pixels, the shape of ``depth_m``
        NaN where the depth is not positive and finite.
    """
    return _reciprocal_fb(depth_m, _check_fb(focal_px, baseline_m))


def _rect_depth_and_xy(pair: RectifiedPair, disparity_map: ArrayLike) -> tuple[FloatArray, ...]:
    d = np.asarray(disparity_map, dtype=np.float64)
    w, h = pair.image_size
    if d.shape != (h, w):
        msg = f"disparity_map: expected shape ({h}, {w}) (the rectified image), got {d.shape}"
        raise ShapeError(msg)
    z = disparity_to_depth(d, pair.focal_px, pair.baseline_m)
    cx, cy = pair.principal_point
    x = (np.arange(w, dtype=np.float64) - cx) / pair.focal_px
    y = (np.arange(h, dtype=np.float64) - cy) / pair.focal_px
    return z, x[None, :], y[:, None]


def disparity_to_points(pair: RectifiedPair, disparity_map: ArrayLike) -> FloatArray:
    """3D points of a disparity map of the rectified left image, in the models' frame.

    The depth ``z = f B / d`` is along the rectified optical axis; the point is
    ``C_left + R_rect (x z, y z, z)`` with ``(x, y)`` the normalised pixel coordinates.

    Parameters
    ----------
    pair : RectifiedPair
    disparity_map : (H, W) array_like of float, pixels
        ``u_left - u_right`` for each pixel of the rectified left image.

    Returns
    -------
    points : (H, W, 3) ndarray of float64, metres in ``pair.frame``
        NaN where the disparity is not positive and finite.

    Raises
    ------
    ShapeError
        If ``disparity_map`` is not of the rectified image size.
    """
    z, x, y = _rect_depth_and_xy(pair, disparity_map)
    p_rect = np.stack([x * z, y * z, z], axis=-1)
    T = pair.T_frame_from_rect
    return np.asarray(p_rect @ T[:3, :3].T + T[:3, 3], dtype=np.float64)


def disparity_to_range(pair: RectifiedPair, disparity_map: ArrayLike) -> FloatArray:
    """Range (distance along the ray from the left centre) of a rectified disparity map.

    ``range = z sqrt(1 + x^2 + y^2)`` with the depth ``z = f B / d`` and ``(x, y)`` the
    normalised pixel coordinates; the norm of :func:`disparity_to_points` less ``C_left``.

    Returns
    -------
    range_m : (H, W) ndarray of float64, metres
        NaN where the disparity is not positive and finite.

    Raises
    ------
    ShapeError
        If ``disparity_map`` is not of the rectified image size.
    """
    z, x, y = _rect_depth_and_xy(pair, disparity_map)
    return np.asarray(z * np.sqrt(1.0 + x * x + y * y), dtype=np.float64)
