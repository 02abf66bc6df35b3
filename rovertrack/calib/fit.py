"""Fit an OpenCV pinhole model (with distortion) to any camera model, with its residual.

A CAHVOR or CAHVORE model has no exact OpenCV equivalent: :func:`fit_pinhole` finds the pinhole
model that best reproduces it. A grid of pixels covering the whole image (its edges included,
where distortion is largest) is unprojected through the source model to points ``range_m`` along
each ray; the pinhole's intrinsics, distortion and orientation are fitted by least squares
(``scipy.optimize.least_squares`` with ``cv2.projectPoints``' analytic Jacobian) so that it
projects those points back onto their pixels. The camera centre is kept at the source's ``C``
(for CAHVORE, whose ray origins move with the angle, the pinhole is central and the residual
says what that costs at ``range_m``). Rays more than ``max_angle_deg`` off the axis cannot be
seen by a pinhole camera and are left out (and counted). The residual is measured with
:meth:`PinholeModel.project` over the grid, so pixels the fitted model cannot reach count too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.move import linear_part
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError

__all__ = ["DISTORTION_MODELS", "PinholeFit", "fit_pinhole"]

Distortion = Literal["plumb_bob", "rational_polynomial"]

#: Distortion models a fit can use -> number of OpenCV coefficients (k1, k2, p1, p2, k3[, k4..k6]).
DISTORTION_MODELS: dict[str, int] = {"plumb_bob": 5, "rational_polynomial": 8}

# Weight (pixels per unit) of a residual pulling the rational denominator (k4, k5, k6) to zero:
# negligible against thousands of pixel residuals, decisive where the data leave it free.
_DAMPING_PX = 1.0


@dataclass(frozen=True)
class PinholeFit:
    """A fitted pinhole model and how well it reproduces the source model.

    Attributes
    ----------
    model : PinholeModel
        Intrinsics, distortion and pose ``T_frame_from_cam`` in the source model's frame.
    rms_px, max_px : float
        Reprojection error over the grid pixels that were fitted (pixels).
    n_points : int
        Grid pixels fitted.
    n_left_out : int
        Grid pixels left out: their ray is more than ``max_angle_deg`` off the axis, outside the
        source model's domain, or outside the fitted model's domain.
    range_m : float
        Distance along each ray of the fitted points (metres).
    grid_shape : (int, int)
        Grid pixels across and down the image.
    """

    model: PinholeModel
    rms_px: float
    max_px: float
    n_points: int
    n_left_out: int
    range_m: float
    grid_shape: tuple[int, int]


def _initial(model: CameraModel) -> tuple[FloatArray, FloatArray]:
    """Initial camera matrix and pose ``T_frame_from_cam`` from the model's linear part."""
    if isinstance(model, PinholeModel):
        return model.K.copy(), np.array(model.T_frame_from_cam)
    try:
        return linear_part(model).intrinsics()
    except CalibrationError:
        K, T = model.linearized().intrinsics()  # type: ignore[attr-defined]
        return np.asarray(K, dtype=np.float64), np.asarray(T, dtype=np.float64)


def _grid(width: int, height: int, n: int) -> tuple[FloatArray, tuple[int, int]]:
    u = np.linspace(0.0, width - 1.0, max(2, min(n, width)))
    v = np.linspace(0.0, height - 1.0, max(2, min(n, height)))
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], axis=1), (u.size, v.size)


def fit_pinhole(
    model: CameraModel,
    *,
    distortion: Distortion = "plumb_bob",
    grid: int = 64,
    range_m: float = 10.0,
    max_angle_deg: float = 85.0,
) -> PinholeFit:
    """Fit an OpenCV pinhole model with distortion to ``model`` over its whole image.

    Parameters
    ----------
    model : CameraModel
        The source (CAHVOR, CAHVORE, CAHV or a pinhole with another distortion).
    distortion : {"plumb_bob", "rational_polynomial"}
        OpenCV's 5-coefficient model (what most tools read) or the 8-coefficient rational one
        (better for wide-angle lenses).
    grid : int
        Pixels per image side of the fitting grid (edges included).
    range_m : float
        Distance of the fitted points along each ray, metres (matters only for non-central
        models such as CAHVORE).
    max_angle_deg : float
        Rays farther off the axis than this are left out (a pinhole sees less than 90 deg).

    Returns
    -------
    PinholeFit
        The model (in ``model.frame``, same image size) and its residual in pixels.

    Raises
    ------
    CalibrationError
        For an unknown distortion model, bad numbers, or when fewer than 20 grid pixels can be
        fitted (the model sees almost nothing a pinhole can).
    """
    import cv2
    from scipy.optimize import least_squares

    if distortion not in DISTORTION_MODELS:
        msg = f"distortion: expected one of {sorted(DISTORTION_MODELS)}, got {distortion!r}"
        raise CalibrationError(msg)
    if not (isinstance(grid, int) and grid >= 4):
        msg = f"grid: expected an integer >= 4, got {grid!r}"
        raise CalibrationError(msg)
    if not (math.isfinite(range_m) and range_m > 0.0):
        msg = f"range_m: expected a positive distance in metres, got {range_m!r}"
        raise CalibrationError(msg)
    if not 0.0 < max_angle_deg < 90.0:
        msg = f"max_angle_deg: expected an angle in (0, 90) degrees, got {max_angle_deg!r}"
        raise CalibrationError(msg)
    n_dist = DISTORTION_MODELS[distortion]
    K0, T0 = _initial(model)
    centre = T0[:3, 3].copy()
    R0 = T0[:3, :3].T  # R_cam_from_frame
    pixels, shape = _grid(model.width, model.height, grid)
    origins, dirs = model.unproject(pixels)
    points = origins + range_m * dirs
    with np.errstate(invalid="ignore"):
        cos_axis = (points - centre) @ R0[2] / np.linalg.norm(points - centre, axis=1)
        keep = np.isfinite(cos_axis) & (cos_axis > math.cos(math.radians(max_angle_deg)))
    if int(keep.sum()) < 20:
        msg = (
            f"fit: only {int(keep.sum())} of {len(pixels)} grid pixels have rays within "
            f"{max_angle_deg:g} deg of the axis; a pinhole model cannot be fitted"
        )
        raise CalibrationError(msg)
    obj = np.ascontiguousarray(points[keep] - centre)
    target = pixels[keep].ravel()
    rvec0 = cv2.Rodrigues(R0)[0].ravel()
    x0 = np.concatenate([rvec0, [K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2]], np.zeros(5)])
    tvec = np.zeros(3)

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        K = np.array([[x[3], 0.0, x[5]], [0.0, x[4], x[6]], [0.0, 0.0, 1.0]])
        return x[:3], K, x[7:]

    def residual(x: FloatArray) -> FloatArray:
        rvec, K, d = unpack(x)
        uv, _ = cv2.projectPoints(obj, rvec, tvec, K, d)
        res = np.asarray(uv, dtype=np.float64).ravel() - target
        return np.concatenate([res, _DAMPING_PX * x[12:]])

    def jacobian(x: FloatArray) -> FloatArray:
        rvec, K, d = unpack(x)
        _, jac = cv2.projectPoints(obj, rvec, tvec, K, d)
        damping = np.zeros((x.size - 12, x.size))
        damping[:, 12:] = _DAMPING_PX * np.eye(x.size - 12)
        return np.vstack([np.asarray(jac, dtype=np.float64)[:, cols], damping])

    # The rational model starts from the plumb_bob fit: its denominator (k4, k5, k6) can cancel
    # the numerator where the data do not pin it down, which the damping above prevents.
    for n in sorted({5, n_dist}):
        cols = np.r_[0:3, 6:10, 10 : 10 + n]
        start = np.concatenate([x0, np.zeros(7 + n - x0.size)])
        sol = least_squares(
            residual, start, jac=jacobian, method="lm", x_scale="jac", max_nfev=2000
        )
        x0 = sol.x
    rvec, K, d = unpack(sol.x)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0].T
    T[:3, 3] = centre
    try:
        fitted = PinholeModel(
            float(K[0, 0]),
            float(K[1, 1]),
            float(K[0, 2]),
            float(K[1, 2]),
            distortion=d,
            width=model.width,
            height=model.height,
            T_frame_from_cam=T,
            frame=model.frame,
        )
    except CalibrationError as err:
        msg = f"fit: the fitted parameters are not a camera ({err})"
        raise CalibrationError(msg) from err
    err_px = np.linalg.norm(fitted.project(points[keep]) - pixels[keep], axis=1)
    ok = np.isfinite(err_px)
    if not ok.any():
        msg = "fit: the fitted model projects none of the grid points"
        raise CalibrationError(msg)
    return PinholeFit(
        model=fitted,
        rms_px=float(np.sqrt(np.mean(err_px[ok] ** 2))),
        max_px=float(np.max(err_px[ok])),
        n_points=int(ok.sum()),
        n_left_out=int(len(pixels) - ok.sum()),
        range_m=float(range_m),
        grid_shape=shape,
    )
