"""A Morphin-style traversability map from the stereo point cloud of one stop.

:func:`build_grid_map` bins the points into a square grid in the stop's *map frame* (origin
at the rover, x along its heading, z down along gravity: :func:`map_frame`) and evaluates, for
each cell, the rover's footprint (a disc of ``footprint_radius_m``) centred on it, as Morphin
does (Simmons et al. 1995): a least-squares plane through the footprint's points gives the
**slope** (its tilt from level) and the **roughness** (the rms residual); the **step** is the
largest jump of the cell mean heights over any 3x3 block of cells inside the footprint. A cell
is ``UNKNOWN`` when too little of its footprint was seen, ``OBSTACLE`` when a statistic passes
its limit, else ``TRAVERSABLE`` with a goodness in [0, 1] (1 - the largest ratio of statistic
to limit). Sums over the footprint are convolutions of per-cell moment images, so one map costs
a few bincounts and filters whatever the number of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError

__all__ = [
    "OBSTACLE",
    "TRAVERSABLE",
    "UNKNOWN",
    "GridMap",
    "GridParams",
    "build_grid_map",
    "map_frame",
]

#: Cell states of :attr:`GridMap.state`.
UNKNOWN, TRAVERSABLE, OBSTACLE = 0, 1, 2


@dataclass(frozen=True)
class GridParams:
    """Grid geometry and the rover's limits (defaults: Rocky 8 as the paper describes it).

    Attributes
    ----------
    cell_m : float
        Side of a square cell, metres.
    x_range_m, y_range_m : (float, float)
        Extent of the map in the map frame (x forward, y right), metres.
    footprint_radius_m : float
        Radius of the disc the rover stands on, metres.
    max_slope_rad : float
        Steepest plane the rover may stand on (tilt from level).
    max_step_m : float
        Largest step it climbs (the paper: 0.2 m for Rocky 8).
    max_roughness_m : float
        Largest rms residual of the footprint's plane.
    min_cell_points : int
        A cell with fewer points has no height (empty).
    min_known_fraction : float
        Fraction of a footprint's cells that must have a height for the cell to be known.
    max_points : int
        Larger clouds are subsampled (evenly, by stride) to this many points.
    max_range_sigma_m : float
        Points with a larger range sigma are left out.
    """

    cell_m: float = 0.1
    x_range_m: tuple[float, float] = (-1.0, 4.0)
    y_range_m: tuple[float, float] = (-2.5, 2.5)
    footprint_radius_m: float = 0.5
    max_slope_rad: float = math.radians(25.0)
    max_step_m: float = 0.2
    max_roughness_m: float = 0.06
    min_cell_points: int = 3
    min_known_fraction: float = 0.5
    max_points: int = 300_000
    max_range_sigma_m: float = 0.1

    def __post_init__(self) -> None:
        def bad(key: str, expected: str) -> None:
            msg = f"GridParams.{key}: expected {expected}, got {getattr(self, key)!r}"
            raise ValueError(msg)

        if not self.cell_m > 0:
            bad("cell_m", "a cell size > 0 m")
        for key in ("x_range_m", "y_range_m"):
            lo, hi = getattr(self, key)
            if not (math.isfinite(lo) and math.isfinite(hi) and hi - lo >= 2 * self.cell_m):
                bad(key, "(low, high) at least two cells apart")
        if not self.footprint_radius_m >= self.cell_m:
            bad("footprint_radius_m", "a radius of at least one cell")
        if not 0 < self.max_slope_rad < math.pi / 2:
            bad("max_slope_rad", "an angle in (0, pi/2)")
        for key in ("max_step_m", "max_roughness_m", "max_range_sigma_m"):
            if not getattr(self, key) > 0:
                bad(key, "a value > 0 m")
        if self.min_cell_points < 1:
            bad("min_cell_points", "an integer >= 1")
        if not 0 < self.min_known_fraction <= 1:
            bad("min_known_fraction", "a fraction in (0, 1]")
        if self.max_points < 100:
            bad("max_points", "at least 100 points")

    @property
    def shape(self) -> tuple[int, int]:
        """``(nx, ny)``: cells along x (rows of the arrays) and along y (columns)."""
        nx = round((self.x_range_m[1] - self.x_range_m[0]) / self.cell_m)
        ny = round((self.y_range_m[1] - self.y_range_m[0]) / self.cell_m)
        return nx, ny


@dataclass(frozen=True, eq=False)
class GridMap:
    """The traversability map of one stop; arrays are ``(nx, ny)``, index ``[i, j]`` is the
    cell centred at ``x = x0 + (i + 0.5) cell``, ``y = y0 + (j + 0.5) cell`` (map frame).

    Attributes
    ----------
    params : GridParams
    count : (nx, ny) ndarray of int64
        Points in each cell.
    height_m : (nx, ny) ndarray of float64
        Mean height of each cell's points, metres UP (``-z``); NaN for an empty cell.
    slope_rad, roughness_m, step_m : (nx, ny) ndarray of float64
        Footprint statistics (NaN where unknown).
    known_fraction : (nx, ny) ndarray of float64
        Fraction of the footprint's cells with a height.
    state : (nx, ny) ndarray of int8
        :data:`UNKNOWN`, :data:`TRAVERSABLE` or :data:`OBSTACLE`.
    goodness : (nx, ny) ndarray of float64
        In [0, 1] for traversable cells, 0 for obstacles, NaN for unknown cells.
    n_points : int
        Points used (after subsampling and the sigma cut).
    """

    params: GridParams
    count: NDArray[np.int64] = field(repr=False)
    height_m: FloatArray = field(repr=False)
    slope_rad: FloatArray = field(repr=False)
    roughness_m: FloatArray = field(repr=False)
    step_m: FloatArray = field(repr=False)
    known_fraction: FloatArray = field(repr=False)
    state: NDArray[np.int8] = field(repr=False)
    goodness: FloatArray = field(repr=False)
    n_points: int = 0

    @property
    def n_unknown(self) -> int:
        """Number of unknown cells."""
        return int((self.state == UNKNOWN).sum())

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """Cell-centre coordinates ``(x (nx,), y (ny,))`` in the map frame, metres."""
        p = self.params
        nx, ny = p.shape
        x = p.x_range_m[0] + (np.arange(nx) + 0.5) * p.cell_m
        y = p.y_range_m[0] + (np.arange(ny) + 0.5) * p.cell_m
        return x, y

    def cell_of(self, xy: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Cell indices ``(..., 2)`` of map-frame points ``(..., 2)`` and whether each is inside."""
        p = self.params
        q = np.asarray(xy, dtype=np.float64)
        finite = np.all(np.isfinite(q), axis=-1)
        q = np.where(finite[..., None], q, 0.0)
        ij = np.floor((q - np.array([p.x_range_m[0], p.y_range_m[0]])) / p.cell_m).astype(np.int64)
        nx, ny = p.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        inside &= finite
        return np.where(inside[..., None], ij, 0), inside


def map_frame(T_world_from_rover: ArrayLike) -> FloatArray:
    """``T_world_from_map``: the rover's origin, its heading, and the world's (gravity) z axis.

    The map frame is the rover frame without its roll and pitch, so that slopes are measured
    from level whatever the rover stands on.
    """
    T = np.asarray(T_world_from_rover, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        msg = f"T_world_from_rover: expected a finite (4, 4) transform, got shape {T.shape}"
        raise ShapeError(msg)
    yaw = math.atan2(T[1, 0], T[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = T[:3, 3]
    return out


def _disc(radius_cells: float) -> NDArray[np.float64]:
    r = math.floor(radius_cells)
    i, j = np.mgrid[-r : r + 1, -r : r + 1]
    return (i * i + j * j <= radius_cells * radius_cells + 1e-9).astype(np.float64)


def build_grid_map(
    points: ArrayLike,
    *,
    T_map_from_points: ArrayLike | None = None,
    range_sigma_m: ArrayLike | None = None,
    params: GridParams | None = None,
) -> GridMap:
    """The traversability map of a point cloud.

    Parameters
    ----------
    points : (N, 3) array_like of float, metres
        The stop's cloud (NaN rows are ignored), in the map frame or in the frame
        ``T_map_from_points`` maps from (the rover frame of the stop, or the world).
    T_map_from_points : (4, 4) array_like, optional
        E.g. ``invert(map_frame(T_world_from_rover)) @ T_world_from_rover`` for rover-frame
        points; identity when omitted.
    range_sigma_m : (N,) array_like, optional
        Per-point range standard deviation: points above ``params.max_range_sigma_m`` are left
        out and the plane fit weights the others by ``1 / sigma^2``.
    params : GridParams, optional

    Returns
    -------
    GridMap

    Raises
    ------
    ShapeError
        For points that are not (N, 3), a transform that is not (4, 4), or sigmas that are not
        (N,).
    """
    p = GridParams() if params is None else params
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        msg = f"points: expected an (N, 3) array of metres, got shape {P.shape}"
        raise ShapeError(msg)
    w = np.ones(len(P))
    keep = np.all(np.isfinite(P), axis=1)
    if range_sigma_m is not None:
        sig = np.asarray(range_sigma_m, dtype=np.float64)
        if sig.shape != (len(P),):
            msg = f"range_sigma_m: expected shape ({len(P)},) (one per point), got {sig.shape}"
            raise ShapeError(msg)
        with np.errstate(invalid="ignore"):
            keep &= np.isfinite(sig) & (sig > 0) & (sig <= p.max_range_sigma_m)
        # Relative weights, so that the sums keep the scale of the unweighted ones.
        w = np.where(keep, 1.0 / np.maximum(sig, 1e-6) ** 2, 0.0)
    idx = np.flatnonzero(keep)
    if len(idx) > p.max_points:
        idx = idx[np.linspace(0, len(idx) - 1, p.max_points).astype(np.int64)]
    P, w = P[idx], w[idx]
    if len(P) and w.max() > 0:
        w = w / np.mean(w)
    if T_map_from_points is not None:
        T = np.asarray(T_map_from_points, dtype=np.float64)
        if T.shape != (4, 4):
            msg = f"T_map_from_points: expected a (4, 4) transform, got shape {T.shape}"
            raise ShapeError(msg)
        P = P @ T[:3, :3].T + T[:3, 3]
    nx, ny = p.shape
    x0, y0 = p.x_range_m[0], p.y_range_m[0]
    i = np.floor((P[:, 0] - x0) / p.cell_m).astype(np.int64)
    j = np.floor((P[:, 1] - y0) / p.cell_m).astype(np.int64)
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    i, j, P, w = i[inside], j[inside], P[inside], w[inside]
    flat = i * ny + j
    size = nx * ny
    # Coordinates relative to each point's cell centre (small numbers: well-conditioned sums).
    x = P[:, 0] - (x0 + (i + 0.5) * p.cell_m)
    y = P[:, 1] - (y0 + (j + 0.5) * p.cell_m)
    h = -P[:, 2]
    count = np.bincount(flat, minlength=size).reshape(nx, ny)
    sum_h = np.bincount(flat, weights=h, minlength=size).reshape(nx, ny)
    has = count >= p.min_cell_points
    with np.errstate(invalid="ignore", divide="ignore"):
        height = np.where(has, sum_h / np.maximum(count, 1), np.nan)
    # Weighted moments of the cells with a height, in cell-local coordinates.
    use = has.ravel()[flat]
    fl, wx = flat[use], w[use]
    xl, yl, hl = x[use], y[use], h[use]
    mom: dict[str, FloatArray] = {
        k: np.bincount(fl, weights=wx * v, minlength=size).reshape(nx, ny).astype(np.float64)
        for k, v in {
            "n": np.ones_like(xl),
            "x": xl,
            "y": yl,
            "h": hl,
            "xx": xl * xl,
            "xy": xl * yl,
            "yy": yl * yl,
            "xh": xl * hl,
            "yh": yl * hl,
            "hh": hl * hl,
        }.items()
    }
    r = p.footprint_radius_m / p.cell_m
    kern = _disc(r)
    half = kern.shape[0] // 2
    # Cell offsets inside the footprint: a point's coordinate relative to the footprint centre
    # is its local coordinate plus its cell's offset, so the shifted moments follow from
    # convolutions with the kernel weighted by the offsets (exact, no per-point work).
    di, dj = np.mgrid[-half : half + 1, -half : half + 1].astype(np.float64) * p.cell_m

    # ndimage.correlate: out[c] = sum_k kern[k] in[c + k - half], so the offset of the cell
    # read is (+di, +dj).
    def corr(a: NDArray[np.float64], k: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = ndimage.correlate(a, k, mode="constant", cval=0.0)
        return out

    K, Kx, Ky = kern, kern * di, kern * dj
    Kxx, Kxy, Kyy = kern * di * di, kern * di * dj, kern * dj * dj
    m = mom
    N = corr(m["n"], K)
    Sx = corr(m["x"], K) + corr(m["n"], Kx)
    Sy = corr(m["y"], K) + corr(m["n"], Ky)
    Sh = corr(m["h"], K)
    Sxx = corr(m["xx"], K) + 2 * corr(m["x"], Kx) + corr(m["n"], Kxx)
    Syy = corr(m["yy"], K) + 2 * corr(m["y"], Ky) + corr(m["n"], Kyy)
    Sxy = corr(m["xy"], K) + corr(m["x"], Ky) + corr(m["y"], Kx) + corr(m["n"], Kxy)
    Sxh = corr(m["xh"], K) + corr(m["h"], Kx)
    Syh = corr(m["yh"], K) + corr(m["h"], Ky)
    Shh = corr(m["hh"], K)
    known = corr(has.astype(np.float64), K) / kern.sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my, mh = Sx / N, Sy / N, Sh / N
        cxx, cyy, cxy = Sxx / N - mx * mx, Syy / N - my * my, Sxy / N - mx * my
        cxh, cyh, chh = Sxh / N - mx * mh, Syh / N - my * mh, Shh / N - mh * mh
        det = cxx * cyy - cxy * cxy
        gx = (cyy * cxh - cxy * cyh) / det
        gy = (cxx * cyh - cxy * cxh) / det
        resid = chh - gx * cxh - gy * cyh
    spread = p.cell_m**2 * 1e-2
    ok = (known >= p.min_known_fraction) & (N > 0) & (det > spread * spread)
    slope = np.where(ok, np.arctan(np.hypot(gx, gy)), np.nan)
    rough = np.where(ok, np.sqrt(np.maximum(resid, 0.0)), np.nan)
    hi = ndimage.maximum_filter(
        np.where(has, height, -np.inf), size=3, mode="constant", cval=-np.inf
    )
    lo = ndimage.minimum_filter(np.where(has, height, np.inf), size=3, mode="constant", cval=np.inf)
    with np.errstate(invalid="ignore"):
        jump = np.where(np.isfinite(hi) & np.isfinite(lo), hi - lo, 0.0)
    # Every 3x3 block that lies inside the footprint (centred within one cell less).
    inner = _disc(max(r - 1.0, 0.0)).astype(bool)
    step = ndimage.maximum_filter(jump, footprint=inner, mode="constant", cval=0.0)
    step = np.where(ok, step, np.nan)
    ratio = np.maximum.reduce(
        [slope / p.max_slope_rad, step / p.max_step_m, rough / p.max_roughness_m]
    )
    state = np.full((nx, ny), UNKNOWN, np.int8)
    state[ok] = TRAVERSABLE
    with np.errstate(invalid="ignore"):
        state[ok & (ratio >= 1.0)] = OBSTACLE
    goodness = np.where(ok, np.clip(1.0 - ratio, 0.0, 1.0), np.nan)
    return GridMap(
        params=p,
        count=count.astype(np.int64),
        height_m=height,
        slope_rad=slope,
        roughness_m=rough,
        step_m=step,
        known_fraction=known,
        state=state,
        goodness=goodness,
        n_points=len(P),
    )
