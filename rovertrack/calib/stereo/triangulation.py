"""Triangulation of pixel pairs with a first-order uncertainty (:func:`triangulate`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray, as_pixels
from rovertrack.errors import CalibrationError, ShapeError

__all__ = ["Triangulation", "triangulate"]

# Rays closer to parallel than this (1 - cos^2 of their angle, i.e. ~1e-6 rad) do not meet.
_MIN_SIN2_RAYS = 1e-12


@dataclass(frozen=True, eq=False, repr=False)
class Triangulation:
    """3D points triangulated from pixel pairs, with their uncertainty.

    Every array has the leading shape ``S`` of the pixels given (``(N,)`` for ``(N, 2)``);
    float values are NaN where ``valid`` is False.

    Attributes
    ----------
    points : (S..., 3) ndarray of float64, metres in the models' frame
    range_m : (S...) ndarray of float64
        Distance from the origin of the left pixel's ray (the left camera centre for a central
        model) to the point, metres.
    range_sigma_m : (S...) ndarray of float64
        Standard deviation of ``range_m`` (first order, from ``covariance``), metres.
    covariance : (S..., 3, 3) ndarray of float64
        ``sigma_px**2 (J^T J)^-1`` with ``J`` the stacked (4, 3) Jacobian of both projections,
        square metres.
    reprojection_error_px : (S...) ndarray of float64
        ``sqrt((|r_left|^2 + |r_right|^2) / 2)``: the RMS over the two images of the distance
        between the measured pixel and the projection of the point.
    ray_gap_m : (S...) ndarray of float64
        Distance between the two rays at their closest approach, metres.
    valid : (S...) ndarray of bool
    reason : (S...) ndarray of str
        ``"ok"``, ``"no_ray"`` (a pixel outside its model's domain or NaN), ``"parallel"``
        (rays within ~1e-6 rad), ``"diverging"`` (the rays meet behind a camera),
        ``"behind_camera"`` (the refined point does not project into both images) or
        ``"singular"`` (the Jacobian has no full rank).
    """

    points: FloatArray
    range_m: FloatArray
    range_sigma_m: FloatArray
    covariance: FloatArray
    reprojection_error_px: FloatArray
    ray_gap_m: FloatArray
    valid: NDArray[np.bool_]
    reason: NDArray[np.str_]

    def __len__(self) -> int:
        return int(self.valid.size)

    def __repr__(self) -> str:
        return f"<Triangulation {self.valid.size} points, {int(self.valid.sum())} valid>"


def _stacked_residuals(
    left: CameraModel, right: CameraModel, X: FloatArray, ql: FloatArray, qr: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Residuals (M, 4) = projections - measurements and their Jacobian (M, 4, 3)."""
    ul, jl = left.project_jacobian(X)
    ur, jr = right.project_jacobian(X)
    return np.concatenate([ul - ql, ur - qr], axis=1), np.concatenate([jl, jr], axis=1)


def _well_conditioned(A: FloatArray) -> NDArray[np.bool_]:
    """True where the (M, 3, 3) matrices are finite and invertible to working precision."""
    ok = np.all(np.isfinite(A), axis=(1, 2))
    cond = np.full(len(A), np.inf)
    if np.any(ok):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            cond[ok] = np.linalg.cond(A[ok])
    return np.asarray(ok & np.isfinite(cond) & (cond < 1e14), dtype=np.bool_)


def triangulate(
    left: CameraModel,
    right: CameraModel,
    pixels_left: ArrayLike,
    pixels_right: ArrayLike,
    *,
    sigma_px: float = 0.3,
    iterations: int = 10,
) -> Triangulation:
    """Triangulate pixel pairs into 3D points, with their covariance.

    The start is the midpoint of the two rays' closest approach (rays from ``unproject``, so
    non-central models work); a few Gauss-Newton steps then minimise the reprojection error in
    both images with the models' ``project_jacobian`` (a step is kept only where it lowers the
    error).

    Parameters
    ----------
    left, right : CameraModel
        The two cameras, in the same frame (original or rectified models).
    pixels_left, pixels_right : (..., 2) array_like of float64
        Matching pixels ``(u, v)``, the same shape.
    sigma_px : float
        Standard deviation of each pixel coordinate, pixels (for the covariance).
    iterations : int
        Most Gauss-Newton steps.

    Returns
    -------
    Triangulation
        Points in the models' frame; an invalid pair is a value (``valid`` False, a
        ``reason``, NaN numbers), not an exception.

    Raises
    ------
    ShapeError
        If a pixel array is not ``(..., 2)`` or the two shapes differ.
    CalibrationError
        If the models are in different frames.

    Examples
    --------
    >>> from rovertrack.calib.cahv import CAHV
    >>> K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    >>> T = np.eye(4); T[0, 3] = 0.2
    >>> cl = CAHV.from_intrinsics(K, np.eye(4), width=640, height=480)
    >>> cr = CAHV.from_intrinsics(K, T, width=640, height=480)
    >>> tri = triangulate(cl, cr, [[345.0, 250.0]], [[325.0, 250.0]])
    >>> tri.points.round(9).tolist(), tri.valid.tolist()
    ([[0.25, 0.1, 5.0]], [True])
    """
    ql, lead = as_pixels(pixels_left, "pixels_left")
    qr, lead_r = as_pixels(pixels_right, "pixels_right")
    if lead_r != lead:
        msg = f"pixels_right: expected the shape of pixels_left {(*lead, 2)}, got {(*lead_r, 2)}"
        raise ShapeError(msg)
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        msg = f"sigma_px: expected a positive number of pixels, got {sigma_px}"
        raise ValueError(msg)
    if left.frame != right.frame:
        msg = f"triangulate: models in different frames ({left.frame!r} and {right.frame!r})"
        raise CalibrationError(msg)
    n = len(ql)
    reason = np.full(n, "ok", dtype="<U13")

    # Midpoint of the closest approach of o1 + s d1 and o2 + t d2.
    o1, d1 = left.unproject(ql)
    o2, d2 = right.unproject(qr)
    w = o1 - o2
    b = np.einsum("ij,ij->i", d1, d2)
    e1 = np.einsum("ij,ij->i", d1, w)
    e2 = np.einsum("ij,ij->i", d2, w)
    den = 1.0 - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * e2 - e1) / den
        t = (e2 - b * e1) / den
    no_ray = ~(np.all(np.isfinite(d1), axis=1) & np.all(np.isfinite(d2), axis=1))
    no_ray |= ~(np.all(np.isfinite(o1), axis=1) & np.all(np.isfinite(o2), axis=1))
    reason[no_ray] = "no_ray"
    with np.errstate(invalid="ignore"):
        parallel = ~no_ray & ~(den > _MIN_SIN2_RAYS)
        reason[parallel] = "parallel"
        diverging = (reason == "ok") & ~((s > 0) & (t > 0))
    reason[diverging] = "diverging"
    p1 = o1 + s[:, None] * d1
    p2 = o2 + t[:, None] * d2
    gap = np.linalg.norm(p1 - p2, axis=1)
    X = 0.5 * (p1 + p2)

    # Gauss-Newton on the stacked reprojection error.
    act = np.flatnonzero(reason == "ok")
    Xa, qla, qra = X[act], ql[act], qr[act]
    r, J = _stacked_residuals(left, right, Xa, qla, qra)
    cost = np.einsum("ij,ij->i", r, r)
    for _ in range(max(int(iterations), 0)):
        JtJ = np.einsum("nki,nkj->nij", J, J)
        Jtr = np.einsum("nki,nk->ni", J, r)
        ok = _well_conditioned(JtJ) & np.isfinite(cost)
        if not np.any(ok):
            break
        delta = np.zeros_like(Xa)
        delta[ok] = -np.linalg.solve(JtJ[ok], Jtr[ok][..., None])[..., 0]
        Xn = Xa + delta
        rn, Jn = _stacked_residuals(left, right, Xn, qla, qra)
        cn = np.einsum("ij,ij->i", rn, rn)
        with np.errstate(invalid="ignore"):
            better = ok & (cn < cost)
        Xa[better], r[better], J[better], cost[better] = (
            Xn[better],
            rn[better],
            Jn[better],
            cn[better],
        )
        step = np.linalg.norm(delta[better], axis=1)
        if np.all(step <= 1e-12 * (1.0 + np.linalg.norm(Xa[better], axis=1))):
            break

    # Uncertainty and final checks at the refined points.
    JtJ = np.einsum("nki,nkj->nij", J, J)
    ok = _well_conditioned(JtJ)
    cov = np.full((len(act), 3, 3), np.nan)
    cov[ok] = sigma_px**2 * np.linalg.inv(JtJ[ok])
    with np.errstate(invalid="ignore"):
        projects = np.isfinite(cost)
        ahead = (np.einsum("ij,ij->i", Xa - o1[act], d1[act]) > 0) & (
            np.einsum("ij,ij->i", Xa - o2[act], d2[act]) > 0
        )
    sub = reason[act]
    sub[~(projects & ahead)] = "behind_camera"
    sub[(sub == "ok") & ~ok] = "singular"
    reason[act] = sub

    valid = reason == "ok"
    points = np.full((n, 3), np.nan)
    points[act] = Xa
    covariance = np.full((n, 3, 3), np.nan)
    covariance[act] = cov
    rep = np.full(n, np.nan)
    rep[act] = np.sqrt(cost / 2.0)
    vec = points - o1
    rng = np.linalg.norm(vec, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = vec / rng[:, None]
        rng_sigma = np.sqrt(np.einsum("ni,nij,nj->n", u, covariance, u))
    gap_out = np.where(valid, gap, np.nan)
    points[~valid] = np.nan
    covariance[~valid] = np.nan
    rep[~valid] = np.nan
    rng[~valid] = np.nan
    rng_sigma[~valid] = np.nan
    return Triangulation(
        points=points.reshape(*lead, 3),
        range_m=rng.reshape(lead),
        range_sigma_m=rng_sigma.reshape(lead),
        covariance=covariance.reshape(*lead, 3, 3),
        reprojection_error_px=rep.reshape(lead),
        ray_gap_m=gap_out.reshape(lead),
        valid=valid.reshape(lead),
        reason=reason.reshape(lead),
    )
