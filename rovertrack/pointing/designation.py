"""Designation: a pixel of the left mast image -> a 3D target, with its uncertainty.

The operator designates one pixel ``(u, v)`` in the left image of a mast stereo pair (the
paper's section 2). :func:`designate` finds it in the right image and triangulates it:

1. the pair is rectified (:func:`~rovertrack.calib.stereo.rectify_pair`: two CAHV models with
   aligned rows); the designated pixel's ray gives its rectified pixel ``(u_r, v_r)``;
2. a ``(2k+1)^2`` template centred exactly on ``(u_r, v_r)`` is resampled from the ORIGINAL
   left image, and a band of the same rows from the original right image, through the rectified
   rays and the original models (the remap of :meth:`RectifiedPair.remap_tables`, computed only
   for these pixels);
3. ``cv2.matchTemplate`` (``TM_CCOEFF_NORMED``) scores every disparity allowed by
   ``[min_range_m, max_range_m]``; a low peak, a peak at the end of the range, or a second peak
   within ``ambiguity_margin`` of the first (away from it) is a failure value;
4. the peak is refined to sub-pixel precision: a parabola through the three scores around it,
   then (``subpixel="lk"``, the default) a 1-D Lucas-Kanade fit of the right patch to the
   template with gain and bias. Measured on the ray-traced test scene (``docs/benchmarks.md``),
   Lucas-Kanade is the better one on rocks at 5-20 m (median right-pixel error 0.02-0.04 px
   against 0.02-0.07 px) and equal within the scatter on ground seen obliquely;
5. the rectified right pixel is mapped back to the original right image (its ray at the depth
   of the disparity, projected by the original model) and
   :func:`~rovertrack.calib.stereo.triangulate` intersects the ORIGINAL models' rays, which gives
   the point, its covariance (``sigma_px`` per pixel coordinate) and its range sigma;
6. with a pose, the point and covariance go to the world frame: ``X_w = T X_r`` and
   ``cov_w = R cov_r R^T + J cov_pose J^T`` with ``J = R [I, -skew(X_r)]`` for the right
   perturbation ``T_true = T_est @ exp(delta)``, ``delta = [rho, phi]``.

:func:`designate_from_disparity` takes the disparity from a dense map of the rectified left
image instead of steps 2-4.

The matching of steps 1-4 and the mapping back to the original right image of step 5 live in
:mod:`rovertrack.pointing.epipolar`; this module checks the inputs, triangulates (step 5) and
expresses the result in the world (step 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.stereo import RectifiedPair, rectify_pair, triangulate
from rovertrack.errors import ShapeError
from rovertrack.geometry import check_T, skew
from rovertrack.pointing.epipolar import (
    Subpixel,
    disparity_range,
    match_along_row,
    rectified_pixel,
    right_pixel,
    sample_disparity,
)
from rovertrack.pointing.prediction import check_covariance

__all__ = ["Designation3D", "designate", "designate_from_disparity", "to_world"]

DesignationStatus = Literal["ok", "failed"]


@dataclass(frozen=True, eq=False)
class Designation3D:
    """A designated pixel located in 3D.

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        ``""`` when ok; else ``"no_match"`` (no candidate: a textureless template, no
        disparity of the range inside the right image, the best score at the end of the
        disparity range), ``"low_score"`` (NCC peak below ``min_score``), ``"outside_image"``
        (the template or the matched pixel leaves an image), ``"ambiguous"`` (a second peak
        within ``ambiguity_margin`` of the best) or ``"triangulation_<reason>"``
        (:class:`~rovertrack.calib.stereo.Triangulation`'s reason).
    pixel_left : (2,) ndarray of float64
        The designated pixel.
    pixel_right : (2,) ndarray of float64
        The match in the original right image; NaN on failure.
    score : float
        NCC peak (NaN when no score was computed, e.g. from a disparity map).
    point_rover : (3,) ndarray of float64, metres in the models' frame (rover)
    cov_rover : (3, 3) ndarray of float64, m^2
    range_m : float
        Distance from the left camera centre, metres.
    range_sigma_m : float
        First-order standard deviation of ``range_m``.
    point_world : (3,) ndarray of float64
        NaN when no pose was given.
    cov_world : (3, 3) ndarray of float64
        Includes the pose covariance when given; NaN when no pose was given.
    method : str
        Where the range came from: ``"stereo"`` (this module), or for one camera
        (:mod:`rovertrack.pointing.range_sources`) ``"depth"`` (the capture's range map),
        ``"mesh"``, ``"dem"`` or ``"stated"``.
    """

    status: DesignationStatus
    reason: str
    pixel_left: FloatArray
    pixel_right: FloatArray
    score: float
    point_rover: FloatArray
    cov_rover: FloatArray
    range_m: float
    range_sigma_m: float
    point_world: FloatArray
    cov_world: FloatArray
    method: str = "stereo"

    @property
    def ok(self) -> bool:
        """True when the target was located."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values (NaN stays NaN)."""

        def lst(a: FloatArray) -> Any:
            return np.asarray(a, dtype=np.float64).tolist()

        return {
            "status": self.status,
            "reason": self.reason,
            "pixel_left": lst(self.pixel_left),
            "pixel_right": lst(self.pixel_right),
            "score": float(self.score),
            "point_rover": lst(self.point_rover),
            "cov_rover": lst(self.cov_rover),
            "range_m": float(self.range_m),
            "range_sigma_m": float(self.range_sigma_m),
            "point_world": lst(self.point_world),
            "cov_world": lst(self.cov_world),
            "method": self.method,
        }


# --------------------------------------------------------------------------- checks
def _as_image(img: Any, name: str, model: CameraModel) -> NDArray[np.float32]:
    arr = np.asarray(img)
    real = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    if arr.ndim != 2 or not real:
        msg = f"{name}: expected a 2-D numeric image, got shape {arr.shape} of {arr.dtype}"
        raise ShapeError(msg)
    if arr.shape != (model.height, model.width):
        msg = (
            f"{name}: expected shape ({model.height}, {model.width}) (its model's image), "
            f"got {arr.shape}"
        )
        raise ShapeError(msg)
    out = np.asarray(arr, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        msg = f"{name}: the image has non-finite values"
        raise ShapeError(msg)
    return out


def _as_pixel(pixel: ArrayLike, model: CameraModel) -> FloatArray:
    try:
        q = np.array(pixel, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"pixel: expected (u, v), got {pixel!r:.60}"
        raise ShapeError(msg) from err
    if q.shape != (2,):
        msg = f"pixel: expected shape (2,), got {q.shape}"
        raise ShapeError(msg)
    w, h = model.width, model.height
    if not (np.all(np.isfinite(q)) and -0.5 <= q[0] <= w - 0.5 and -0.5 <= q[1] <= h - 0.5):
        msg = (
            f"pixel: ({q[0]}, {q[1]}) is outside the {w}x{h} left image "
            f"([-0.5, {w - 0.5}] x [-0.5, {h - 0.5}])"
        )
        raise ShapeError(msg)
    return q


def _check_options(
    min_range_m: float, max_range_m: float, sigma_px: float, template_half_px: int | None = None
) -> None:
    if not (np.isfinite(min_range_m) and min_range_m > 0):
        msg = f"min_range_m: expected a positive number of metres, got {min_range_m}"
        raise ValueError(msg)
    if not (max_range_m > min_range_m):
        msg = f"max_range_m: expected more than min_range_m = {min_range_m}, got {max_range_m}"
        raise ValueError(msg)
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        msg = f"sigma_px: expected a positive number of pixels, got {sigma_px}"
        raise ValueError(msg)
    if template_half_px is not None and (
        not isinstance(template_half_px, int | np.integer) or template_half_px < 1
    ):
        msg = f"template_half_px: expected a positive integer, got {template_half_px!r}"
        raise ValueError(msg)


def _check_pose(
    T_world_from_rover: ArrayLike | None, pose_cov: ArrayLike | None
) -> tuple[FloatArray | None, FloatArray | None]:
    T = None if T_world_from_rover is None else check_T(T_world_from_rover, "T_world_from_rover")
    S = check_covariance(pose_cov, 6, "pose_cov")
    if S is not None and T is None:
        msg = "pose_cov: given without T_world_from_rover"
        raise ShapeError(msg)
    return T, S


# --------------------------------------------------------------------------- results
def _nan(*shape: int) -> FloatArray:
    return np.full(shape, np.nan)


def _failure(
    reason: str, pixel: FloatArray, score: float = math.nan, method: str = "stereo"
) -> Designation3D:
    return Designation3D(
        status="failed",
        reason=reason,
        pixel_left=pixel.copy(),
        pixel_right=_nan(2),
        score=float(score),
        point_rover=_nan(3),
        cov_rover=_nan(3, 3),
        range_m=math.nan,
        range_sigma_m=math.nan,
        point_world=_nan(3),
        cov_world=_nan(3, 3),
        method=method,
    )


def to_world(
    point_rover: FloatArray,
    cov_rover: FloatArray,
    T_world_from_rover: FloatArray | None,
    pose_cov: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """Step 6: a rover-frame point and covariance in the world frame (NaN without a pose).

    ``X_w = T X_r``; ``cov_w = R cov_r R^T + J cov_pose J^T`` with ``J = R [I, -skew(X_r)]``
    for the right perturbation ``T_true = T_est @ exp([rho, phi])``.

    Parameters
    ----------
    point_rover : (3,) ndarray of float64, metres
    cov_rover : (3, 3) ndarray of float64, m^2
    T_world_from_rover : (4, 4) ndarray of float64, optional
        Checked by the caller (:func:`rovertrack.geometry.check_T`).
    pose_cov : (6, 6) ndarray of float64, optional
        ``[rho (m), phi (rad)]``; only with a pose.

    Returns
    -------
    point_world : (3,) ndarray of float64
    cov_world : (3, 3) ndarray of float64
    """
    X, C, T = point_rover, cov_rover, T_world_from_rover
    Xw, Cw = _nan(3), _nan(3, 3)
    if T is not None:
        R = T[:3, :3]
        Xw = R @ X + T[:3, 3]
        Cw = R @ C @ R.T
        if pose_cov is not None:
            Jp = R @ np.hstack([np.eye(3), -skew(X)])
            Cw = Cw + Jp @ pose_cov @ Jp.T
        Cw = 0.5 * (Cw + Cw.T)
    return Xw, Cw


def _finish(
    left: CameraModel,
    right: CameraModel,
    pixel: FloatArray,
    pixel_right: FloatArray,
    score: float,
    sigma_px: float,
    T: FloatArray | None,
    S_pose: FloatArray | None,
) -> Designation3D:
    """Triangulate the pair with the original models and express the result in the world."""
    if not np.all(np.isfinite(pixel_right)):
        return _failure("outside_image", pixel, score)
    w, h = right.width, right.height
    if not (-0.5 <= pixel_right[0] <= w - 0.5 and -0.5 <= pixel_right[1] <= h - 0.5):
        return _failure("outside_image", pixel, score)
    tri = triangulate(left, right, pixel, pixel_right, sigma_px=sigma_px)
    if not bool(tri.valid):
        return _failure(f"triangulation_{tri.reason.item()}", pixel, score)
    X = np.asarray(tri.points, dtype=np.float64)
    C = np.asarray(tri.covariance, dtype=np.float64)
    Xw, Cw = to_world(X, C, T, S_pose)
    return Designation3D(
        status="ok",
        reason="",
        pixel_left=pixel.copy(),
        pixel_right=np.asarray(pixel_right, dtype=np.float64).copy(),
        score=float(score),
        point_rover=X,
        cov_rover=C,
        range_m=float(tri.range_m),
        range_sigma_m=float(tri.range_sigma_m),
        point_world=Xw,
        cov_world=Cw,
    )


def designate(
    left_image: NDArray[Any],
    right_image: NDArray[Any],
    left: CameraModel,
    right: CameraModel,
    pixel: ArrayLike,
    *,
    T_world_from_rover: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
    template_half_px: int = 7,
    min_range_m: float = 0.5,
    max_range_m: float = 100.0,
    sigma_px: float = 0.3,
    min_score: float = 0.6,
    ambiguity_margin: float = 0.05,
    subpixel: Subpixel = "lk",
    rectified: RectifiedPair | None = None,
) -> Designation3D:
    """Locate a designated left-image pixel in 3D by stereo matching along the epipolar line.

    Parameters
    ----------
    left_image, right_image : (H, W) ndarray, float or unsigned integer
        The original (distorted) mast images, of their models' sizes.
    left, right : CameraModel
        The two cameras in the ROVER frame for the capture's joint angles.
    pixel : (2,) array_like
        The designated ``(u, v)`` in the left image.
    T_world_from_rover : (4, 4) array_like, optional
        Rover pose, for ``point_world`` and ``cov_world``.
    pose_cov : (6, 6) array_like, optional
        Its covariance, a right perturbation ``[rho (m), phi (rad)]`` in the rover frame.
    template_half_px : int
        Half size of the square template, pixels (7 gives 15x15).
    min_range_m, max_range_m : float
        Ranges along the designated ray that bound the disparity search.
    sigma_px : float
        Matching error per pixel coordinate fed to the triangulation covariance, pixels.
    min_score : float
        Lowest accepted NCC peak.
    ambiguity_margin : float
        A second local peak (more than ``max(2, template_half_px // 2)`` px from the best)
        scoring within this of the best makes the match ambiguous.
    subpixel : {"lk", "parabola"}
        Sub-pixel refinement: the parabola through the NCC scores, followed for ``"lk"`` by a
        1-D Lucas-Kanade fit (falling back to the parabola when it fails).
    rectified : RectifiedPair, optional
        ``rectify_pair(left, right)`` when the caller has it already (its models must be
        ``left`` and ``right``).

    Returns
    -------
    Designation3D
        A failure (no match, low score, ambiguous, outside the image, no triangulation) is a
        value with ``status="failed"`` and a reason.

    Raises
    ------
    ShapeError
        Naming the argument: an image that is not 2-D, not finite or not of its model's size;
        a pixel that is not (2,) or outside the left image; a bad pose or pose covariance.
    ValueError
        For a bad option (non-positive range, ``max_range_m <= min_range_m``, ...).
    """
    L = _as_image(left_image, "left_image", left)
    Rimg = _as_image(right_image, "right_image", right)
    q = _as_pixel(pixel, left)
    _check_options(min_range_m, max_range_m, sigma_px, template_half_px)
    if subpixel not in ("lk", "parabola"):
        msg = f"subpixel: expected 'lk' or 'parabola', got {subpixel!r}"
        raise ValueError(msg)
    T, S_pose = _check_pose(T_world_from_rover, pose_cov)
    if rectified is not None and (
        rectified.original_left is not left or rectified.original_right is not right
    ):
        msg = "rectified: not rectified from these left and right models"
        raise ValueError(msg)
    pair = rectify_pair(left, right) if rectified is None else rectified
    m = match_along_row(
        pair,
        left,
        right,
        L,
        Rimg,
        q,
        template_half_px=int(template_half_px),
        min_range_m=min_range_m,
        max_range_m=max_range_m,
        min_score=min_score,
        ambiguity_margin=ambiguity_margin,
        subpixel=subpixel,
    )
    if not m.ok:
        return _failure(m.reason, q, m.score)
    return _finish(left, right, q, m.pixel_right, m.score, sigma_px, T, S_pose)


def designate_from_disparity(
    pair: RectifiedPair,
    disparity_map: NDArray[Any],
    pixel: ArrayLike,
    left: CameraModel,
    right: CameraModel,
    *,
    T_world_from_rover: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
    min_range_m: float = 0.5,
    max_range_m: float = 100.0,
    sigma_px: float = 0.3,
) -> Designation3D:
    """Locate a designated pixel in 3D from a dense disparity map of the rectified pair.

    The designated pixel is mapped into the rectified left image (through ``pair``'s models,
    which may be in another frame than ``left``/``right``, e.g. the mast head's), its disparity
    is read (bilinear when the four neighbours are valid, else the nearest), the rectified
    right pixel is mapped back to the original right image and triangulated with ``left`` and
    ``right``.

    Parameters
    ----------
    pair : RectifiedPair
        The rectification the disparity map was computed in.
    disparity_map : (H, W) ndarray of float, pixels
        ``u_left - u_right`` per rectified left pixel (OpenCV's SGBM output / 16); NaN,
        ``inf`` or non-positive where unknown.
    pixel : (2,) array_like
        Designated pixel of the original left image.
    left, right : CameraModel
        The cameras in the rover frame (the same cameras as ``pair.original_left`` /
        ``pair.original_right``, same image sizes).
    T_world_from_rover, pose_cov, min_range_m, max_range_m, sigma_px
        As for :func:`designate`; a disparity outside the range gives ``"no_match"``.

    Returns
    -------
    Designation3D
        ``score`` is NaN (no correlation was computed).

    Raises
    ------
    ShapeError
        For a disparity map not of the rectified size, models whose sizes differ from the
        pair's, a pixel outside the left image, a bad pose or pose covariance.
    """
    d_map = np.asarray(disparity_map, dtype=np.float64)
    w, h = pair.image_size
    if d_map.shape != (h, w):
        msg = f"disparity_map: expected shape ({h}, {w}) (the rectified image), got {d_map.shape}"
        raise ShapeError(msg)
    for name, model, orig in (
        ("left", left, pair.original_left),
        ("right", right, pair.original_right),
    ):
        if model.image_size != orig.image_size:
            msg = (
                f"{name}: a {model.width}x{model.height} model, but the pair was rectified "
                f"from a {orig.width}x{orig.height} one"
            )
            raise ShapeError(msg)
    q = _as_pixel(pixel, left)
    _check_options(min_range_m, max_range_m, sigma_px)
    T, S_pose = _check_pose(T_world_from_rover, pose_cov)

    ur, vr = rectified_pixel(pair, pair.original_left, q)
    if not (np.isfinite(ur) and np.isfinite(vr)):
        return _failure("outside_image", q)
    disparity = sample_disparity(d_map, float(ur), float(vr))
    if not np.isfinite(disparity):
        if not (-0.5 <= ur <= w - 0.5 and -0.5 <= vr <= h - 0.5):
            return _failure("outside_image", q)
        return _failure("no_match", q)
    d_lo, d_hi = disparity_range(pair, pair.original_left, q, min_range_m, max_range_m)
    if not (d_lo <= disparity <= d_hi):
        return _failure("no_match", q)
    rect_right = np.array([ur - disparity, vr])
    pixel_right = right_pixel(pair, pair.original_right, rect_right, disparity)
    return _finish(left, right, q, pixel_right, math.nan, sigma_px, T, S_pose)
