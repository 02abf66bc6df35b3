"""The target's surface from body stereo: position and normal, each with a covariance.

:func:`fit_surface` fits a plane to the stereo points around the target, weighting each point by
its range uncertainty along the plane normal (stereo range error grows as ``z^2 / (f B)``:
``sigma_z = z^2 sigma_d / (f B)``, along the point's ray), and intersects the tracked pixel's ray
with the plane. Model: a point's error is along its ray with sigma ``sigma_i``; its distance to
the plane has sigma ``sigma_i |cos(ray, n)|``. The weighted total least-squares plane is the
smallest-eigenvalue direction of the weighted scatter; the normal's covariance is the inverse of
the weighted scatter in the plane's tangent directions (times the residual variance factor when
the surface is rougher than the noise says), the offset's variance ``1 / sum(w)``. The
position's covariance adds, on the ray, the plane's uncertainty at the target (offset and tilt
over the lever from the centroid) and, across the ray, the pixel's angular uncertainty.
:func:`surface_from_stereo` does this on a :class:`~rovertrack.handoff.stereo.StereoCloud`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ShapeError

__all__ = ["SurfaceEstimate", "fit_surface", "surface_from_stereo"]

FloatArray = NDArray[np.float64]
SurfaceStatus = Literal["ok", "failed"]


@dataclass(frozen=True)
class SurfaceEstimate:
    """The target point and the surface normal there, in the points' frame.

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        ``""``; ``"too_few_points"``, ``"ray_parallel_to_surface"`` or ``"no_stereo:<why>"``.
    position : (3,) ndarray of float64, metres
        The tracked pixel's ray on the fitted plane (NaN when failed).
    normal : (3,) ndarray of float64
        Unit normal pointing to the camera's side of the surface (out of the ground).
    cov_position : (3, 3) ndarray of float64, m^2
    cov_normal : (3, 3) ndarray of float64
        Covariance of the unit normal (rank 2, tangent to the unit sphere).
    n_points : int
        Points used in the fit.
    rms_m : float
        Weighted RMS distance of the points to the plane, metres.
    """

    status: SurfaceStatus
    reason: str
    position: FloatArray
    normal: FloatArray
    cov_position: FloatArray
    cov_normal: FloatArray
    n_points: int
    rms_m: float

    @property
    def ok(self) -> bool:
        """True when the fit succeeded."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """Plain values (lists) for a JSON file."""
        return {
            "status": self.status,
            "reason": self.reason,
            "position_m": self.position.tolist(),
            "normal": self.normal.tolist(),
            "cov_position_m2": self.cov_position.tolist(),
            "cov_normal": self.cov_normal.tolist(),
            "n_points": self.n_points,
            "rms_m": self.rms_m,
        }


def _failed(reason: str, n: int = 0) -> SurfaceEstimate:
    nan3 = np.full(3, np.nan)
    return SurfaceEstimate(
        "failed", reason, nan3, nan3.copy(), np.full((3, 3), np.nan), np.full((3, 3), np.nan),
        n, math.nan,
    )  # fmt: skip


def fit_surface(
    points: ArrayLike,
    sigmas_m: ArrayLike,
    ray_origin: ArrayLike,
    ray_direction: ArrayLike,
    *,
    pixel_sigma_rad: float = 0.0,
    min_points: int = 20,
) -> SurfaceEstimate:
    """The plane through stereo points and the target on it, with covariances.

    Parameters
    ----------
    points : (N, 3) array_like, metres
        Stereo points around the target (one frame, e.g. the rover's); NaN rows are dropped.
    sigmas_m : (N,) array_like, metres
        Each point's range sigma along its ray (:func:`surface_from_stereo` uses
        ``z^2 sigma_d / (f B)``).
    ray_origin, ray_direction : (3,) array_like
        The tracked pixel's ray (camera centre and direction), same frame.
    pixel_sigma_rad : float
        Angular sigma of the tracked pixel's ray (the tracker's pixel error over the focal
        length), radians: the position's error across the ray.
    min_points : int
        Fewer usable points: ``status="failed", reason="too_few_points"``.

    Returns
    -------
    SurfaceEstimate
    """
    P = np.asarray(points, dtype=np.float64)
    s = np.asarray(sigmas_m, dtype=np.float64).reshape(-1)
    o = np.asarray(ray_origin, dtype=np.float64).reshape(-1)
    r = np.asarray(ray_direction, dtype=np.float64).reshape(-1)
    if P.ndim != 2 or P.shape[1] != 3 or s.shape != (P.shape[0],):
        msg = f"points, sigmas_m: expected (N, 3) and (N,), got {P.shape} and {s.shape}"
        raise ShapeError(msg)
    if o.shape != (3,) or r.shape != (3,) or not np.all(np.isfinite(np.r_[o, r])):
        msg = f"ray_origin, ray_direction: expected finite 3-vectors, got {o.shape}, {r.shape}"
        raise ShapeError(msg)
    r = r / float(np.linalg.norm(r))
    good = np.all(np.isfinite(P), axis=1) & np.isfinite(s) & (s > 0)
    P, s = P[good], s[good]
    if len(P) < max(min_points, 3):
        return _failed("too_few_points", len(P))
    rays = P - o
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    cos = np.ones(len(P))
    for _ in range(2):  # the weights depend on the normal: refit once with the first normal
        sig_n = s * np.maximum(cos, 0.2)  # grazing rays: keep some weight on their range error
        w = 1.0 / sig_n**2
        c = (w[:, None] * P).sum(0) / w.sum()
        D = P - c
        S = (w[:, None] * D).T @ D
        evals, evecs = np.linalg.eigh(S)
        n = evecs[:, 0]
        if n @ (o - c) < 0:
            n = -n
        cos = np.abs(rays @ n)
    d = D @ n
    dof = max(len(P) - 3, 1)
    chi2 = float((w * d**2).sum()) / dof
    scale = max(chi2, 1.0)  # rougher than the noise model: inflate
    rms = float(math.sqrt((w * d**2).sum() / w.sum()))
    t1, t2 = evecs[:, 1], evecs[:, 2]
    # Tilt of the normal about the tangent directions: information = weighted scatter there.
    var_t = scale / np.array([evals[1], evals[2]])
    cov_n = var_t[0] * np.outer(t1, t1) + var_t[1] * np.outer(t2, t2)
    var_off = scale / float(w.sum())
    denom = float(r @ n)
    if abs(denom) < 0.05:
        return _failed("ray_parallel_to_surface", len(P))
    lam = float((c - o) @ n) / denom
    pos = o + lam * r
    lever = pos - c
    # Plane offset at the target: offset + lever . (normal tilt); along the ray / cos(angle).
    var_plane = var_off + float(lever @ cov_n @ lever)
    cov_ray = var_plane / denom**2
    across = (pixel_sigma_rad * lam) ** 2
    cov_p = cov_ray * np.outer(r, r) + across * (np.eye(3) - np.outer(r, r))
    return SurfaceEstimate("ok", "", pos, n, cov_p, cov_n, len(P), rms)


def surface_from_stereo(
    cloud: Any,
    model_left: Any,
    pixel: ArrayLike,
    *,
    radius_m: float = 0.06,
    disparity_sigma_px: float = 0.25,
    pixel_sigma_px: float = 1.0,
    min_points: int = 20,
) -> SurfaceEstimate:
    """:func:`fit_surface` on the stereo points within ``radius_m`` of the tracked pixel's
    surface point.

    Parameters
    ----------
    cloud : StereoCloud
        :func:`rovertrack.handoff.stereo.dense_stereo` of the body pair (points in the
        models' frame, e.g. the rover's).
    model_left : CameraModel
        The left camera's model in the same frame (the tracked pixel's ray).
    pixel : (2,) array_like
        The tracked pixel ``(u, v)`` in the original left image.
    radius_m : float
        Points farther than this from the pixel's first stereo point are left out (the
        instrument's contact patch and its surroundings: a few centimetres).
    disparity_sigma_px : float
        Sigma of one stereo disparity (SGBM's sub-pixel noise), rectified pixels.
    pixel_sigma_px : float
        Sigma of the tracked pixel, pixels.

    Returns
    -------
    SurfaceEstimate
        ``reason="no_stereo:<cloud's reason>"`` when the cloud failed.
    """
    if not cloud.ok:
        return _failed(f"no_stereo:{cloud.reason}")
    uv = np.asarray(pixel, dtype=np.float64).reshape(2)
    origin, direction = model_left.unproject(uv[None, :])
    o, r = np.asarray(origin, np.float64).reshape(3), np.asarray(direction, np.float64).reshape(3)
    r = r / float(np.linalg.norm(r))
    pair = cloud.pair
    focal = float(pair.focal_px)
    fb = focal * float(pair.baseline_m)
    P = cloud.points[cloud.valid]
    if len(P) < min_points:
        return _failed("too_few_points", len(P))
    try:
        seed = cloud.point_at(uv)
    except (ValueError, ShapeError):
        seed = np.full(3, np.nan)
    if not np.all(np.isfinite(seed)):  # no disparity right at the pixel: nearest to the ray
        v = P - o
        along = v @ r
        off = np.linalg.norm(v - along[:, None] * r, axis=1)
        seed = P[int(np.argmin(off))]
    near = P[np.linalg.norm(P - seed, axis=1) <= radius_m]
    T_rect = np.asarray(pair.T_frame_from_rect, dtype=np.float64)
    z = (near - T_rect[:3, 3]) @ T_rect[:3, 2]  # depth along the rectified axis
    sig = z**2 * disparity_sigma_px / fb
    rng_sig = sig * np.linalg.norm(near - o, axis=1) / np.maximum(z, 1e-6)  # along the ray
    return fit_surface(
        near, rng_sig, o, r, pixel_sigma_rad=pixel_sigma_px / focal, min_points=min_points
    )
