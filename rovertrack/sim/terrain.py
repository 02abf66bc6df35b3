"""A JPL-Mars-Yard-like field: rough heightfield, rocks, and a far-field ring to the horizon.

World frame (``docs/conventions.md``): x north, y east, z DOWN, so ground heights are z values
and negative z is up. The field is a square of ``size_m`` (centred on the origin by default) of
grid nodes ``resolution_m`` apart: node ``[i, j]`` lies at ``origin_xy + (i, j) * resolution_m``
and has height ``heights[i, j]``. Its relief is

* low-frequency: Gaussian-filtered white noise of rms ``roughness_rms_m`` and correlation length
  ``roughness_corr_m`` (autocorrelation ``exp(-r^2 / corr^2)``), drawn on a coarse grid
  (``far_resolution_m``) that spans ``far_field_factor`` times the field and is interpolated
  (exactly on its triangles) into the field, so the far field continues the relief smoothly;
* fine: a few millimetres rms of roughness with a correlation of a few centimetres, faded out
  over the last 0.25 m before the field's edge so that the field meets the far field exactly.

The far field rises by ``horizon_rise_m`` over its outer half, so that a camera looking at the
horizon sees ground (distant hills) and then sky, never the edge of the world. Under the field
the coarse grid is kept 5 cm below the surface, a skirt that closes any crack along the seam.

Rocks (:mod:`rovertrack.sim.rocks`) follow the Golombek & Rapp size-frequency model with
abundance ``rock_abundance``, uniformly placed over the field, none within ``clear_radius_m`` of
the ``clear_points_xy`` (measured to the rock's edge).

Mesh triangles wind so that their normals ``cross(b - a, c - a)`` point out of the ground and out
of the rocks; ``material`` is 0 for ground and ``i + 1`` for rock ``i``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.sim._checks import ConfigError, check_number, config_from_mapping
from rovertrack.sim.mesh import grid_triangles, grid_z, vertex_normals
from rovertrack.sim.rocks import Rocks, build_rocks, sample_rock_diameters

__all__ = [
    "ConfigError",
    "Terrain",
    "TerrainConfig",
    "grid_triangles",
    "grid_z",
    "make_terrain",
    "vertex_normals",
]

IntArray = NDArray[np.int32]

_SKIRT_M = 0.05  # depth of the coarse grid below the field
_TAPER_M = 0.25  # fine roughness fades out over this distance to the field's edge


@dataclass(frozen=True)
class TerrainConfig:
    """Parameters of a simulated field; every value is checked, errors name the key.

    Attributes
    ----------
    size_m : float
        Side of the square field (metres); a whole number of ``resolution_m``.
    resolution_m : float
        Grid spacing of the field.
    roughness_rms_m, roughness_corr_m : float
        Low-frequency relief: rms height and correlation length.
    rock_abundance : float
        Golombek & Rapp ``k``, total fractional area covered by rocks (Viking 1: 0.069,
        Viking 2: 0.176); 0 for no rocks.
    min_rock_diameter_m, max_rock_diameter_m : float
        Range of sampled rock diameters.
    clear_radius_m : float
        No rock comes within this distance of any of ``make_terrain``'s ``clear_points_xy``.
    fine_roughness_rms_m, fine_roughness_corr_m : float
        Fine roughness on the field's grid.
    far_resolution_m : float
        Grid spacing of the far field (and of the coarse relief), made a whole number of field
        cells that divides the field (:attr:`far_cells`), so that every far node on the seam
        is a field node and the two meshes meet exactly.
    far_field_factor : float
        Side of the far field over the field's side (>= 1).
    horizon_rise_m : float
        How much the outer half of the far field rises towards its edge.
    rock_shapes : (float, float, float, float)
        Weights of the rock shapes round, slab, block, buried
        (:data:`~rovertrack.sim.rocks.ROCK_SHAPES`); (1, 0, 0, 0) is round rocks only.
    """

    size_m: float = 20.0
    resolution_m: float = 0.02
    roughness_rms_m: float = 0.03
    roughness_corr_m: float = 1.5
    rock_abundance: float = 0.069
    min_rock_diameter_m: float = 0.05
    max_rock_diameter_m: float = 1.2
    clear_radius_m: float = 1.5
    fine_roughness_rms_m: float = 0.004
    fine_roughness_corr_m: float = 0.06
    far_resolution_m: float = 0.1
    far_field_factor: float = 3.0
    horizon_rise_m: float = 2.0
    rock_shapes: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        def num(key: str, **bounds: Any) -> float:
            return check_number(f"TerrainConfig.{key}", getattr(self, key), **bounds)

        size = num("size_m", low=0.0, low_open=True)
        res = num("resolution_m", low=0.0, low_open=True, high=size)
        num("roughness_rms_m", low=0.0)
        num("roughness_corr_m", low=0.0, low_open=True)
        num("rock_abundance", low=0.0, high=1.0, high_open=True)
        d0 = num("min_rock_diameter_m", low=0.0, low_open=True)
        num("max_rock_diameter_m", low=d0)
        num("clear_radius_m", low=0.0)
        num("fine_roughness_rms_m", low=0.0)
        num("fine_roughness_corr_m", low=0.0, low_open=True)
        far = num("far_resolution_m", low=res, high=size)
        num("far_field_factor", low=1.0)
        num("horizon_rise_m", low=0.0)
        w = self.rock_shapes
        if len(w) != 4 or any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0:
            msg = (
                "TerrainConfig.rock_shapes: expected 4 weights >= 0 (round, slab, block, "
                f"buried), not all 0, got {list(w)!r}"
            )
            raise ConfigError(msg)
        del far
        cells = size / res
        if abs(cells - round(cells)) > 1e-6 * max(cells, 1.0):
            msg = (
                f"TerrainConfig.size_m: {self.size_m!r} is not a whole number of "
                f"resolution_m ({self.resolution_m!r}) cells"
            )
            raise ConfigError(msg)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, where: str = "terrain") -> TerrainConfig:
        """Build from a mapping (e.g. a YAML preset); unknown keys raise :class:`ConfigError`."""
        return config_from_mapping(cls, values, where)

    @property
    def cells(self) -> int:
        """Number of grid cells along a side of the field."""
        return round(self.size_m / self.resolution_m)

    @property
    def far_cells(self) -> int:
        """Field cells per far-field cell: the divisor of :attr:`cells` nearest to
        ``far_resolution_m / resolution_m`` (the coarser one on a tie)."""
        n = self.cells
        want = self.far_resolution_m / self.resolution_m
        divisors = [k for k in range(1, n + 1) if n % k == 0]
        return min(divisors, key=lambda k: (abs(k - want), -k))

    @property
    def far_step_m(self) -> float:
        """The far field's actual grid spacing (metres)."""
        return self.far_cells * self.resolution_m


def _smooth_noise(
    shape: tuple[int, int], sigma_cells: float, rms: float, rng: np.random.Generator
) -> FloatArray:
    """Gaussian-filtered white noise of the given rms (the noise is drawn even when rms is 0)."""
    white = rng.standard_normal(shape)
    if rms == 0.0:
        return np.zeros(shape)
    field = gaussian_filter(white, sigma_cells, mode="wrap") if sigma_cells > 0.3 else white
    field -= field.mean()
    std = float(field.std())
    return np.asarray(field * (rms / std) if std > 0 else field, dtype=np.float64)


def _smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True, eq=False)
class Terrain:
    """A simulated field: ground heights, rocks and the triangle mesh the renderer casts on.

    Attributes
    ----------
    config : TerrainConfig
    heights : (n, n) ndarray of float64
        Ground z (down, metres) at the field's nodes (no rocks).
    origin_xy : (2,) ndarray of float64
        World x, y of node ``[0, 0]``.
    rocks : Rocks
    vertices : (V, 3) ndarray of float64, world
    triangles : (T, 3) ndarray of int32
    material : (T,) ndarray of int32
        0 for ground (field and far field), ``i + 1`` for rock ``i``.
    vertex_normals : (V, 3) ndarray of float64
        Area-weighted unit normals (out of the ground, out of the rocks).
    far_heights : (m, m) ndarray of float64
        Ground z of the far field's nodes (the coarse relief with the horizon rise).
    far_origin_xy : (2,) ndarray of float64
        World x, y of far node ``[0, 0]``; spacing ``config.far_step_m``.
    """

    config: TerrainConfig
    heights: FloatArray
    origin_xy: FloatArray
    rocks: Rocks
    vertices: FloatArray
    triangles: IntArray
    material: IntArray
    vertex_normals: FloatArray
    far_heights: FloatArray
    far_origin_xy: FloatArray

    def __post_init__(self) -> None:
        for name in (
            "heights",
            "origin_xy",
            "vertices",
            "triangles",
            "material",
            "vertex_normals",
            "far_heights",
            "far_origin_xy",
        ):
            getattr(self, name).setflags(write=False)

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the field (where rocks are)."""
        x0, y0 = (float(c) for c in self.origin_xy)
        s = self.config.size_m
        return (x0, x0 + s, y0, y0 + s)

    def ground_z(self, xy: ArrayLike) -> FloatArray:
        """Ground z (down, metres) at world ``xy`` (..., 2), exactly on the mesh's triangles.

        Rocks are ignored. Inside the field the field's grid gives it, in the far field the
        coarse grid; NaN beyond the far field.
        """
        try:
            p = np.asarray(xy, dtype=np.float64)
        except (TypeError, ValueError) as err:
            msg = f"xy: expected a numeric array of shape (..., 2), got {type(xy).__name__}"
            raise ShapeError(msg) from err
        if p.ndim == 0 or p.shape[-1] != 2:
            msg = f"xy: expected shape (..., 2), got {p.shape}"
            raise ShapeError(msg)
        flat = p.reshape(-1, 2)
        near = grid_z(self.heights, self.origin_xy, self.config.resolution_m, flat)
        far = grid_z(self.far_heights, self.far_origin_xy, self.config.far_step_m, flat)
        return np.where(np.isnan(near), far, near).reshape(p.shape[:-1])

    @staticmethod
    def rock_height_m(diameters: ArrayLike) -> FloatArray:
        """The model's typical exposed rock height (metres) for diameters (half the diameter).

        Sampled rocks stand 0.4 to 0.6 of their diameter out of the ground
        (:attr:`Rocks.heights_m` has each rock's own).
        """
        return 0.5 * np.asarray(diameters, dtype=np.float64)


def _as_xy_rows(x: ArrayLike | None, name: str, cols: tuple[int, ...]) -> FloatArray:
    if x is None:
        return np.zeros((0, cols[0]))
    want = " or ".join(map(str, cols))
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        # Rows of different lengths (e.g. some rocks with a height, some without): pad with NaN.
        try:
            rows = [np.asarray(r, dtype=np.float64).reshape(-1) for r in x]  # type: ignore[union-attr]
            if not all(len(r) in cols for r in rows):
                raise ValueError(name)
            arr = np.array(
                [np.pad(r, (0, max(cols) - len(r)), constant_values=np.nan) for r in rows]
            )
        except (TypeError, ValueError):
            msg = f"{name}: expected a numeric array with rows of {want} numbers"
            raise ShapeError(msg) from err
        return arr
    if arr.ndim == 1 and arr.size in cols:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] not in cols or not np.all(np.isfinite(arr)):
        msg = f"{name}: expected finite rows of {want} numbers, got shape {arr.shape}"
        raise ShapeError(msg)
    return arr


def make_terrain(
    config: TerrainConfig,
    rng: np.random.Generator,
    *,
    clear_points_xy: ArrayLike | None = None,
    extra_rocks: ArrayLike | None = None,
    origin_xy: ArrayLike | None = None,
) -> Terrain:
    """Generate a field, deterministically from ``rng``.

    Parameters
    ----------
    config : TerrainConfig
    rng : numpy.random.Generator
        The only source of randomness: the same state and arguments give identical arrays.
    clear_points_xy : (K, 2) or (2,) array_like, metres, optional
        World points (e.g. the rover's start) that no sampled rock comes within
        ``config.clear_radius_m`` of (measured from the point to the rock's edge).
    extra_rocks : (M, 3) or (M, 4) array_like, optional
        Rocks placed on purpose, rows ``(x, y, diameter)`` or ``(x, y, diameter, height)``
        (metres); they are rocks ``0 .. M - 1`` (materials ``1 .. M``) and ignore the clear
        points.
    origin_xy : (2,) array_like, optional
        World x, y of the field's corner node; ``-size_m / 2`` on both axes by default.

    Returns
    -------
    Terrain

    Examples
    --------
    >>> t = make_terrain(TerrainConfig(size_m=2.0, resolution_m=0.05), np.random.default_rng(0))
    >>> t.heights.shape, t.material.max() == len(t.rocks)
    ((41, 41), np.True_)
    """
    if not isinstance(config, TerrainConfig):
        msg = f"config: expected a TerrainConfig, got {type(config).__name__}"
        raise ConfigError(msg)
    cfg = config
    size, res, far = cfg.size_m, cfg.resolution_m, cfg.far_step_m
    if origin_xy is None:
        o = np.full(2, -size / 2.0)
    else:
        o = _as_xy_rows(origin_xy, "origin_xy", (2,)).reshape(-1)
        if o.shape != (2,):
            msg = f"origin_xy: expected 2 numbers, got shape {np.shape(origin_xy)}"
            raise ShapeError(msg)
    clear = _as_xy_rows(clear_points_xy, "clear_points_xy", (2,))
    extra = _as_xy_rows(extra_rocks, "extra_rocks", (3, 4))
    if extra.shape[1] == 3:
        extra = np.column_stack([extra, np.full(len(extra), np.nan)])
    if np.any(extra[:, 2] <= 0) or np.any(extra[:, 3] <= 0):
        msg = "extra_rocks: diameters and heights must be > 0"
        raise ShapeError(msg)

    # Coarse relief over the far field, on a grid that shares the field's edges.
    n = cfg.cells + 1
    ring = int(np.ceil(size * (cfg.far_field_factor - 1.0) / 2.0 / far - 1e-9))
    m = cfg.cells // cfg.far_cells + 1 + 2 * ring
    far_o = o - ring * far
    relief = _smooth_noise((m, m), cfg.roughness_corr_m / 2.0 / far, cfg.roughness_rms_m, rng)
    gi = np.arange(m) * far
    fx, fy = np.meshgrid(far_o[0] + gi, far_o[1] + gi, indexing="ij")
    centre = o + size / 2.0
    cheb = np.maximum(np.abs(fx - centre[0]), np.abs(fy - centre[1]))
    half_far = size / 2.0 + ring * far
    rise_from = size / 2.0 + 0.5 * (half_far - size / 2.0)
    if half_far > rise_from:
        # A rounded square (a 6-norm) so that the hills have no crease along the diagonals.
        dist = (np.abs(fx - centre[0]) ** 6 + np.abs(fy - centre[1]) ** 6) ** (1.0 / 6.0)
        relief -= cfg.horizon_rise_m * _smoothstep((dist - rise_from) / (half_far - rise_from))
    far_heights = relief

    # The field: coarse relief on its triangles plus tapered fine roughness.
    ni = np.arange(n) * res
    nx, ny = np.meshgrid(o[0] + ni, o[1] + ni, indexing="ij")
    base = grid_z(far_heights, far_o, far, np.column_stack([nx.ravel(), ny.ravel()]))
    fine = _smooth_noise(
        (n, n), cfg.fine_roughness_corr_m / 2.0 / res, cfg.fine_roughness_rms_m, rng
    )
    edge = np.minimum(np.minimum(ni[:, None], ni[::-1, None]), np.minimum(ni[None], ni[None, ::-1]))
    heights = base.reshape(n, n) + fine * _smoothstep(edge / _TAPER_M)

    # Rocks: the ones asked for, then Golombek & Rapp ones away from the clear points.
    if cfg.rock_abundance > 0:
        d = sample_rock_diameters(
            size * size,
            rng,
            k=cfg.rock_abundance,
            min_diameter_m=cfg.min_rock_diameter_m,
            max_diameter_m=cfg.max_rock_diameter_m,
        )
        xy = o + rng.uniform(0.0, size, (len(d), 2))
        if len(clear) and len(d):
            dist = np.linalg.norm(xy[:, None, :] - clear[None], axis=2).min(axis=1)
            keep = dist >= cfg.clear_radius_m + d / 2.0
            xy, d = xy[keep], d[keep]
    else:
        d, xy = np.zeros(0), np.zeros((0, 2))
    rock_xy = np.concatenate([extra[:, :2], xy])
    rock_d = np.concatenate([extra[:, 2], d])
    frac = np.concatenate([extra[:, 3] / extra[:, 2], np.full(len(d), np.nan)])
    z_at = grid_z(heights, o, res, rock_xy)
    z_at = np.where(np.isnan(z_at), grid_z(far_heights, far_o, far, rock_xy), z_at)
    rocks, rock_v, rock_t, rock_of = build_rocks(
        rock_xy, z_at, rock_d, rng, height_fraction=frac, shape_weights=cfg.rock_shapes
    )

    # One mesh: field, far field (a skirt under the field), rocks.
    near_v = np.column_stack([nx.ravel(), ny.ravel(), heights.ravel()])
    skirt = (cheb < size / 2.0 - far / 2.0) * _SKIRT_M  # nodes strictly inside the field
    far_v = np.column_stack([fx.ravel(), fy.ravel(), (far_heights + skirt).ravel()])
    vertices = np.concatenate([near_v, far_v, rock_v])
    near_t = grid_triangles(n, n)
    far_t = grid_triangles(m, m) + len(near_v)
    triangles = np.concatenate([near_t, far_t, rock_t.astype(np.int64) + len(near_v) + len(far_v)])
    material = np.concatenate(
        [np.zeros(len(near_t) + len(far_t), dtype=np.int32), rock_of.astype(np.int32) + 1]
    )
    return Terrain(
        config=cfg,
        heights=heights,
        origin_xy=o,
        rocks=rocks,
        vertices=vertices,
        triangles=triangles.astype(np.int32),
        material=material,
        vertex_normals=vertex_normals(vertices, triangles),
        far_heights=far_heights,
        far_origin_xy=far_o,
    )
