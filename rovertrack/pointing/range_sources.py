"""Designation from one camera: the designated pixel's ray, and its range from another source.

Without a stereo partner the range along the designated ray comes from elsewhere; each source
gives the same :class:`~rovertrack.pointing.designation.Designation3D` (``method`` naming it):

* :func:`designate_at_range`: a stated range and its sigma (``method="stated"``);
* :func:`designate_from_range_map`: the capture's range map (``"depth"``), read at the pixel
  (bilinear), its slope there carried into the covariance;
* :func:`designate_on_surface`: the ray cast on a terrain mesh or DEM (``"mesh"`` / ``"dem"``,
  a :class:`TriangleSurface`; :func:`dem_surface` makes one from a height grid).

Covariance: the pixel's angular uncertainty ``sigma_px`` (per coordinate) moves the point by
``J_q = dX/dq`` (on a sphere of the range for a stated range; along the range map's or the
surface's slope otherwise), the range or surface uncertainty lies along the ray, then the pose
covariance is added exactly as for stereo (:func:`~rovertrack.pointing.designation.to_world`).
A point on a world-fixed surface is treated there as carried by the rover, which overstates
its uncertainty along the surface normal (conservative). Readers of mesh and DEM files live in
:mod:`rovertrack.datasets.terrain`; this module is array code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ConfigError, ShapeError
from rovertrack.pointing.designation import (
    Designation3D,
    _as_pixel,
    _check_pose,
    _failure,
    to_world,
)

__all__ = [
    "RANGE_SOURCES",
    "TriangleSurface",
    "dem_surface",
    "designate_at_range",
    "designate_from_range_map",
    "designate_on_surface",
    "ray_jacobian",
]

#: Range sources of a one-camera designation (``Designation3D.method``).
RANGE_SOURCES = ("depth", "mesh", "dem", "stated")

# Hits closer to the surface's plane than this cosine are refused: the range would be set by
# the surface's sigma over ~0 ("grazing_incidence").
_MIN_COS_INCIDENCE = 0.01
_STEP_PX = 0.25  # finite-difference step of the ray's direction, pixels


def _check_sigma(name: str, value: float, *, positive: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        kind = "a positive" if positive else "a non-negative"
        msg = f"{name}: expected {kind} number, got {value!r}"
        raise ConfigError(msg)
    return v


def ray_jacobian(model: CameraModel, pixel: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The pixel's ray and the derivative of its direction with respect to the pixel.

    Parameters
    ----------
    model : CameraModel
    pixel : (2,) array_like, pixels

    Returns
    -------
    origin : (3,) ndarray of float64, metres in ``model.frame``
    direction : (3,) ndarray of float64, unit
    d_direction_d_pixel : (3, 2) ndarray of float64, per pixel
        Central differences of ``±0.25`` px (NaN where a neighbour leaves the model's domain).
    """
    q = np.asarray(pixel, dtype=np.float64).reshape(2)
    h = _STEP_PX
    qs = q + np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    o, d = model.unproject(qs)
    J = np.stack([(d[1] - d[2]) / (2 * h), (d[3] - d[4]) / (2 * h)], axis=1)
    return np.asarray(o[0], dtype=np.float64), np.asarray(d[0], dtype=np.float64), J


def _result(
    pixel: FloatArray,
    X: FloatArray,
    C: FloatArray,
    origin: FloatArray,
    T: FloatArray | None,
    S_pose: FloatArray | None,
    method: str,
) -> Designation3D:
    C = 0.5 * (C + C.T)
    u = (X - origin) / np.linalg.norm(X - origin)
    Xw, Cw = to_world(X, C, T, S_pose)
    return Designation3D(
        status="ok",
        reason="",
        pixel_left=pixel.copy(),
        pixel_right=np.full(2, np.nan),
        score=math.nan,
        point_rover=X,
        cov_rover=C,
        range_m=float(np.linalg.norm(X - origin)),
        range_sigma_m=float(np.sqrt(max(float(u @ C @ u), 0.0))),
        point_world=Xw,
        cov_world=Cw,
        method=method,
    )


def designate_at_range(
    model: CameraModel,
    pixel: ArrayLike,
    range_m: float,
    range_sigma_m: float,
    *,
    sigma_px: float = 0.3,
    range_gradient: ArrayLike | None = None,
    T_world_from_rover: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
    method: str = "stated",
) -> Designation3D:
    """Locate a designated pixel at a given range along its ray.

    ``X = o + r d``; ``cov = sigma_px^2 J J^T + range_sigma_m^2 d d^T`` with
    ``J = r dd/dq + d (dr/dq)^T`` (``dr/dq`` = ``range_gradient``, zero for a stated range).

    Parameters
    ----------
    model : CameraModel
        The designation camera in the ROVER frame (for the capture's joint angles).
    pixel : (2,) array_like
        The designated ``(u, v)``.
    range_m : float
        Distance along the ray from the camera centre, metres; not finite or not positive
        gives the failure ``"no_range"``.
    range_sigma_m : float
        Its standard deviation, metres (>= 0).
    sigma_px : float
        Designation error per pixel coordinate, pixels.
    range_gradient : (2,) array_like, optional
        ``(dr/du, dr/dv)`` of the surface's range at the pixel, metres per pixel.
    T_world_from_rover, pose_cov
        As :func:`~rovertrack.pointing.designate`.
    method : str
        ``Designation3D.method`` of the result.

    Returns
    -------
    Designation3D
        ``pixel_right`` and ``score`` are NaN; ``"outside_model"`` when the pixel has no ray.

    Raises
    ------
    ShapeError
        A pixel outside the image, a bad pose or pose covariance.
    ConfigError
        A negative or non-finite sigma.
    """
    q = _as_pixel(pixel, model)
    rs = _check_sigma("range_sigma_m", range_sigma_m)
    spx = _check_sigma("sigma_px", sigma_px, positive=True)
    T, S_pose = _check_pose(T_world_from_rover, pose_cov)
    r = float(range_m)
    if not (math.isfinite(r) and r > 0):
        return _failure("no_range", q, method=method)
    o, d, Jd = ray_jacobian(model, q)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(Jd))):
        return _failure("outside_model", q, method=method)
    g = np.zeros(2) if range_gradient is None else np.asarray(range_gradient, dtype=np.float64)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        msg = f"range_gradient: expected finite (dr/du, dr/dv), got {range_gradient!r}"
        raise ShapeError(msg)
    J = r * Jd + np.outer(d, g)
    C = spx**2 * (J @ J.T) + rs**2 * np.outer(d, d)
    return _result(q, o + r * d, C, o, T, S_pose, method)


def designate_from_range_map(
    model: CameraModel,
    range_map: NDArray[Any],
    pixel: ArrayLike,
    *,
    range_sigma_m: float,
    sigma_px: float = 0.3,
    T_world_from_rover: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
) -> Designation3D:
    """Locate a designated pixel with the capture's range map (the ``depth`` column).

    The range is interpolated bilinearly between the four pixels around ``pixel`` and its
    slope there is carried into the covariance (:func:`designate_at_range`); where one of them
    is NaN the nearest pixel's range is used with no slope.

    Parameters
    ----------
    model : CameraModel
        The camera in the rover frame.
    range_map : (H, W) ndarray of float, metres along each pixel's ray
        Of the model's image size; NaN where unknown.
    pixel, range_sigma_m, sigma_px, T_world_from_rover, pose_cov
        As :func:`designate_at_range`; ``range_sigma_m`` is the map's own error.

    Returns
    -------
    Designation3D
        ``method="depth"``; failures ``"range_map_nan"`` (no range at the pixel),
        ``"no_range"`` (a range <= 0).

    Raises
    ------
    ShapeError
        A map that is not 2-D or not of the model's size, a pixel outside the image.
    """
    D = np.asarray(range_map, dtype=np.float64)
    if D.shape != (model.height, model.width):
        msg = (
            f"range_map: expected shape ({model.height}, {model.width}) (its model's image), "
            f"got {D.shape}"
        )
        raise ShapeError(msg)
    q = _as_pixel(pixel, model)
    h, w = D.shape
    u0 = int(np.clip(np.floor(q[0]), 0, max(w - 2, 0)))
    v0 = int(np.clip(np.floor(q[1]), 0, max(h - 2, 0)))
    fu, fv = q[0] - u0, q[1] - v0
    quad = D[v0 : v0 + 2, u0 : u0 + 2]
    gradient: FloatArray | None = None
    if quad.shape == (2, 2) and np.all(np.isfinite(quad)):
        top = quad[0, 0] * (1 - fu) + quad[0, 1] * fu
        bottom = quad[1, 0] * (1 - fu) + quad[1, 1] * fu
        r = float(top * (1 - fv) + bottom * fv)
        du = (1 - fv) * (quad[0, 1] - quad[0, 0]) + fv * (quad[1, 1] - quad[1, 0])
        dv = bottom - top
        gradient = np.array([du, dv], dtype=np.float64)
    else:
        r = float(D[int(np.clip(round(q[1]), 0, h - 1)), int(np.clip(round(q[0]), 0, w - 1))])
        if not math.isfinite(r):
            return _failure("range_map_nan", q, method="depth")
    return designate_at_range(
        model,
        q,
        r,
        range_sigma_m,
        sigma_px=sigma_px,
        range_gradient=gradient,
        T_world_from_rover=T_world_from_rover,
        pose_cov=pose_cov,
        method="depth",
    )


@dataclass(frozen=True, eq=False)
class TriangleSurface:
    """A terrain surface as triangles, for casting designated rays on it.

    Attributes
    ----------
    vertices : (V, 3) ndarray of float64, metres
        In the world frame (the frame of ``T_world_from_rover``).
    triangles : (F, 3) ndarray of int64
        Vertex indices.
    sigma_m : float
        The surface's own error along its normal, metres.
    kind : {"mesh", "dem"}
        ``Designation3D.method`` of designations on it.
    source : str
        Where it came from (a file name), for messages.
    """

    vertices: FloatArray
    triangles: NDArray[np.int64]
    sigma_m: float
    kind: str = "mesh"
    source: str = ""
    _scene: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        V = np.asarray(self.vertices, dtype=np.float64)
        F = np.asarray(self.triangles)
        if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
            msg = f"{self.source or 'surface'}: vertices: expected finite (V, 3), got {V.shape}"
            raise ShapeError(msg)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            msg = f"{self.source or 'surface'}: triangles: expected (F, 3), F > 0, got {F.shape}"
            raise ShapeError(msg)
        if not np.issubdtype(F.dtype, np.integer) or F.min() < 0 or F.max() >= len(V):
            msg = f"{self.source or 'surface'}: triangles: indices outside 0..{len(V) - 1}"
            raise ShapeError(msg)
        if self.kind not in ("mesh", "dem"):
            msg = f"kind: expected 'mesh' or 'dem', got {self.kind!r}"
            raise ConfigError(msg)
        _check_sigma("sigma_m", self.sigma_m)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "triangles", F.astype(np.int64))

    def cast(self, origin: FloatArray, direction: FloatArray) -> tuple[float, int]:
        """The first hit of a ray: its distance along the unit ``direction`` (inf when it
        misses) and the triangle's index (-1)."""
        import open3d as o3d

        # The scene is built once, in float32 around the surface's centre (millimetres
        # at a few km); the hit is then refined in float64 on its triangle.
        if "scene" not in self._scene:
            centre = self.vertices.mean(axis=0)
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(
                o3d.core.Tensor.from_numpy((self.vertices - centre).astype(np.float32)),
                o3d.core.Tensor.from_numpy(self.triangles.astype(np.uint32)),
            )
            self._scene.update(scene=scene, centre=centre)
        scene, centre = self._scene["scene"], self._scene["centre"]
        ray = np.concatenate([origin - centre, direction]).astype(np.float32)[None]
        ans = scene.cast_rays(o3d.core.Tensor.from_numpy(ray))
        t = float(ans["t_hit"].numpy()[0])
        tri = int(ans["primitive_ids"].numpy()[0])
        if not math.isfinite(t) or tri < 0 or tri >= len(self.triangles):
            return math.inf, -1
        return t, tri

    def plane(self, index: int) -> tuple[FloatArray, FloatArray]:
        """A point of triangle ``index`` and its unit normal (float64)."""
        a, b, c = self.vertices[self.triangles[index]]
        n = np.cross(b - a, c - a)
        return a, n / np.linalg.norm(n)


def designate_on_surface(
    model: CameraModel,
    pixel: ArrayLike,
    surface: TriangleSurface,
    *,
    sigma_px: float = 0.3,
    T_world_from_rover: ArrayLike | None = None,
    pose_cov: ArrayLike | None = None,
) -> Designation3D:
    """Locate a designated pixel where its ray meets a terrain mesh or DEM.

    The ray (through the estimated pose into the world) is cast on ``surface``; on the hit
    triangle (plane point ``p``, normal ``n``) the point moves with the pixel by
    ``J = t (I - d n^T / (n.d)) dd/dq`` and the surface's ``sigma_m`` along the normal is
    ``sigma_m / |n.d|`` along the ray.

    Parameters
    ----------
    model : CameraModel
        The camera in the rover frame.
    pixel : (2,) array_like
    surface : TriangleSurface
        In the world frame when ``T_world_from_rover`` is given, else in the rover frame.
    sigma_px, T_world_from_rover, pose_cov
        As :func:`designate_at_range`.

    Returns
    -------
    Designation3D
        ``method`` is the surface's kind; failures ``"ray_misses_surface"``,
        ``"grazing_incidence"`` (``|n.d| < 0.01``), ``"outside_model"``.
    """
    q = _as_pixel(pixel, model)
    spx = _check_sigma("sigma_px", sigma_px, positive=True)
    T, S_pose = _check_pose(T_world_from_rover, pose_cov)
    kind = surface.kind
    o, d, Jd = ray_jacobian(model, q)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(Jd))):
        return _failure("outside_model", q, method=kind)
    R = np.eye(3) if T is None else T[:3, :3]
    t_w = np.zeros(3) if T is None else T[:3, 3]
    o_w, d_w = R @ o + t_w, R @ d
    t, tri = surface.cast(o_w, d_w)
    if tri < 0:
        return _failure("ray_misses_surface", q, method=kind)
    p_w, n_w = surface.plane(tri)
    cos = float(n_w @ d_w)
    if abs(cos) < _MIN_COS_INCIDENCE:
        return _failure("grazing_incidence", q, method=kind)
    t = float(n_w @ (p_w - o_w)) / cos  # the float32 hit refined on its plane
    n = R.T @ n_w
    X = o + t * d
    J = t * (np.eye(3) - np.outer(d, n) / cos) @ Jd
    C = spx**2 * (J @ J.T) + (surface.sigma_m / abs(cos)) ** 2 * np.outer(d, d)
    return _result(q, X, C, o, T, S_pose, kind)


def dem_surface(
    heights: NDArray[Any],
    x_east_m: ArrayLike,
    y_north_m: ArrayLike,
    *,
    sigma_m: float,
    origin_enu_m: ArrayLike = (0.0, 0.0, 0.0),
    nodata: float | None = None,
    source: str = "",
) -> TriangleSurface:
    """A DEM's height grid as a :class:`TriangleSurface` in the world frame.

    The DEM's map axes are east, north and up; the world frame is north, east, down
    (``docs/conventions.md``) with its origin at ``origin_enu_m`` of the map:
    ``world = (N - N0, E - E0, -(h - h0))``. Two triangles per cell whose four corners are
    all valid.

    Parameters
    ----------
    heights : (H, W) ndarray of float, metres up
        Row ``i``, column ``j`` at ``(x_east_m[j], y_north_m[i])``; NaN or ``nodata`` unknown.
    x_east_m : (W,) array_like, metres
    y_north_m : (H,) array_like, metres
    sigma_m : float
        Vertical error of the DEM, metres.
    origin_enu_m : (3,) array_like
        The world origin in the DEM's map coordinates (easting, northing, height).
    nodata : float, optional
        The DEM's no-data value.
    source : str
        Its file name, for messages.

    Raises
    ------
    ShapeError
        Mismatched axes, or fewer than one valid cell.
    """
    Z = np.array(heights, dtype=np.float64)
    xs = np.asarray(x_east_m, dtype=np.float64).reshape(-1)
    ys = np.asarray(y_north_m, dtype=np.float64).reshape(-1)
    if Z.ndim != 2 or Z.shape != (len(ys), len(xs)) or min(Z.shape) < 2:
        msg = f"{source or 'dem'}: heights {Z.shape} do not match axes ({len(ys)}, {len(xs)})"
        raise ShapeError(msg)
    e0, n0, h0 = np.asarray(origin_enu_m, dtype=np.float64).reshape(3)
    if nodata is not None:
        Z[np.equal(Z, nodata)] = np.nan
    E, N = np.meshgrid(xs - e0, ys - n0)
    V = np.stack([N, E, -(Z - h0)], axis=-1).reshape(-1, 3)
    H, W = Z.shape
    idx = np.arange(H * W).reshape(H, W)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, e = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    ok = np.isfinite(V[a, 2]) & np.isfinite(V[b, 2]) & np.isfinite(V[c, 2]) & np.isfinite(V[e, 2])
    if not ok.any():
        msg = f"{source or 'dem'}: no cell with four valid heights"
        raise ShapeError(msg)
    tris = np.concatenate([np.stack([a, b, e], 1)[ok], np.stack([a, e, c], 1)[ok]])
    used = np.unique(tris)
    remap = np.full(H * W, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return TriangleSurface(V[used], remap[tris], sigma_m, kind="dem", source=source)
