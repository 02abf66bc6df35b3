"""Rocks of a Mars-Yard-like field: the Golombek & Rapp size-frequency model and rock meshes.

Golombek & Rapp (1997), fitted to the Viking lander sites, give the cumulative fractional area
covered by rocks of diameter ``>= D`` as::

    F(D) = k exp(-q D),        q = 1.79 + 0.152 / k

with ``k`` the total rock abundance (Viking 1: 0.069, Viking 2: 0.176). A rock of diameter ``D``
covers ``pi D^2 / 4``, so the number of rocks per square metre and per metre of diameter is::

    n(D) = -F'(D) / (pi D^2 / 4) = (4 k q / pi) exp(-q D) / D^2

and the number per square metre of rocks of diameter ``>= D`` is, with ``E1`` the exponential
integral, ``N(D) = (4 k q / pi) (exp(-q D) / D - q E1(q D))``.

Rocks are randomly deformed, partly buried ellipsoids: an icosphere whose radius carries smooth
bumps and a few flat cuts (angular faces), flattened and stretched to the sampled size, yawed,
and seated at the local ground height so that its exposed height is 0.4-0.6 of its diameter.
Small rocks get 80 triangles, rocks over 0.15 m 320 and rocks over 0.4 m 1280.

Besides these ``round`` rocks, a mix (:data:`ROCK_SHAPES`, weights ``terrain.rock_shapes``) may
hold ``slab`` (flat-topped, low and long), ``block`` (angular: twelve flat cuts, few bumps, tall)
and ``buried`` (mostly under the ground: a low, wide cap) rocks. The default mix, round only,
draws exactly what it always drew.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import exp1

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.sim._checks import check_number

__all__ = [
    "ROCK_SHAPES",
    "Rock",
    "Rocks",
    "build_rocks",
    "cumulative_area_fraction",
    "cumulative_number",
    "golombek_rapp_q",
    "icosphere",
    "sample_rock_diameters",
]

IntArray = NDArray[np.int32]

# Icosphere subdivision level by diameter: (upper diameter bound in metres, level).
_LEVELS = ((0.15, 1), (0.40, 2), (np.inf, 3))

#: Rock shapes, in the order of ``terrain.rock_shapes``'s weights (index = ``Rocks.shape``).
ROCK_SHAPES = ("round", "slab", "block", "buried")
# Per shape: exposed height / diameter, elongation, centre depth (fraction of the upward
# extent) as (low, high) ranges the round rock's uniform draws are mapped onto.
_SHAPE_RANGES = {
    1: ((0.15, 0.3), (1.4, 2.4), (0.0, 0.2)),
    2: ((0.5, 0.8), (1.0, 1.4), (0.05, 0.25)),
    3: ((0.15, 0.3), (1.0, 1.6), (0.55, 0.8)),
}


def golombek_rapp_q(k: float) -> float:
    """The decay ``q = 1.79 + 0.152 / k`` (1/m) of the Golombek & Rapp model for abundance k."""
    k = check_number("rock_abundance", k, low=0.0, low_open=True, high=1.0)
    return 1.79 + 0.152 / k


def cumulative_area_fraction(diameter_m: ArrayLike, k: float) -> FloatArray:
    """``F(D) = k exp(-q D)``: fraction of the ground covered by rocks of diameter >= D.

    Examples
    --------
    >>> round(float(cumulative_area_fraction(0.0, 0.069)), 3)
    0.069
    """
    d = np.asarray(diameter_m, dtype=np.float64)
    return np.asarray(k * np.exp(-golombek_rapp_q(k) * d), dtype=np.float64)


def cumulative_number(diameter_m: ArrayLike, k: float) -> FloatArray:
    """Number of rocks per square metre with diameter >= D (D > 0, metres)."""
    d = np.asarray(diameter_m, dtype=np.float64)
    q = golombek_rapp_q(k)
    with np.errstate(divide="ignore"):
        out = (4.0 * k * q / np.pi) * (np.exp(-q * d) / d - q * exp1(q * d))
    return np.asarray(out, dtype=np.float64)


def sample_rock_diameters(
    area_m2: float,
    rng: np.random.Generator,
    *,
    k: float,
    min_diameter_m: float,
    max_diameter_m: float,
) -> FloatArray:
    """Diameters of the rocks on ``area_m2`` square metres, drawn from the Golombek & Rapp model.

    The count is Poisson with mean ``area * (N(min) - N(max))``; each diameter is drawn by
    inverting the cumulative count on a fine logarithmic grid.

    Returns
    -------
    diameters : (M,) ndarray of float64, metres, in ``[min_diameter_m, max_diameter_m]``
    """
    area = check_number("area_m2", area_m2, low=0.0)
    d0 = check_number("min_rock_diameter_m", min_diameter_m, low=0.0, low_open=True)
    d1 = check_number("max_rock_diameter_m", max_diameter_m, low=d0)
    grid = np.geomspace(d0, d1, 4097) if d1 > d0 else np.array([d0, d0])
    counts = cumulative_number(grid, k)  # decreasing
    mean = area * float(counts[0] - counts[-1])
    n = int(rng.poisson(mean)) if mean > 0 else 0
    u = rng.uniform(0.0, 1.0, n)
    # Cumulative count from the small end, increasing, as np.interp wants it.
    below = counts[0] - counts
    return np.interp(u * below[-1], below, grid) if d1 > d0 else np.full(n, d0)


@dataclass(frozen=True, eq=False)
class Rocks:
    """Arrays over the rocks of a terrain (index ``i`` is material ``i + 1`` of the mesh).

    Attributes
    ----------
    centres : (N, 3) ndarray of float64, metres, world
        Centre of each rock's footprint on the ground: ``(x, y, ground z)``.
    radii_m : (N,) ndarray of float64
        Half the diameter (the Golombek & Rapp size: the footprint covers ``pi radius^2``).
    heights_m : (N,) ndarray of float64
        Exposed height: ground z at the centre minus the z of the rock's top.
    tops : (N, 3) ndarray of float64, metres, world
        The highest vertex of each rock (smallest z; z is down).
    yaw_rad : (N,) ndarray of float64
        Rotation of the rock's long axis from north (x) towards east (y).
    albedo : (N,) ndarray of float64
        Per-rock albedo factor (about 1), applied by the renderer's rock texture.
    shape : (N,) ndarray of int32, optional
        Index into :data:`ROCK_SHAPES` (all 0, round, when not given).
    """

    centres: FloatArray
    radii_m: FloatArray
    heights_m: FloatArray
    tops: FloatArray
    yaw_rad: FloatArray
    albedo: FloatArray
    shape: IntArray | None = None

    def __post_init__(self) -> None:
        n = len(self.radii_m)
        kind = np.zeros(n, np.int32) if self.shape is None else np.array(self.shape, np.int32)
        if kind.shape != (n,) or np.any((kind < 0) | (kind >= len(ROCK_SHAPES))):
            msg = f"Rocks.shape: expected {n} indices into {ROCK_SHAPES}, got {kind.tolist()!r:.80}"
            raise ShapeError(msg)
        kind.setflags(write=False)
        object.__setattr__(self, "shape", kind)
        for name in ("centres", "radii_m", "heights_m", "tops", "yaw_rad", "albedo"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            want = (n, 3) if name in ("centres", "tops") else (n,)
            if arr.shape != want:
                msg = f"Rocks.{name}: expected shape {want}, got {arr.shape}"
                raise ShapeError(msg)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.radii_m)

    @property
    def diameters_m(self) -> FloatArray:
        """Rock diameters (metres)."""
        return 2.0 * self.radii_m

    @classmethod
    def empty(cls) -> Rocks:
        """No rocks."""
        z3, z1 = np.zeros((0, 3)), np.zeros(0)
        return cls(z3, z1, z1, z3, z1, z1)


Rock = Rocks  # the interface's first spelling


@cache
def icosphere(level: int) -> tuple[FloatArray, IntArray]:
    """Unit icosphere subdivided ``level`` times: (V, 3) vertices, (20 * 4**level, 3) faces.

    Faces wind counter-clockwise seen from outside (normals ``cross(b - a, c - a)`` outward).
    """
    t = (1.0 + np.sqrt(5.0)) / 2.0
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        dtype=np.float64,
    )
    f = np.array(
        [
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
            [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
            [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
            [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ],
        dtype=np.int64,
    )  # fmt: skip
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(level):
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        edges.sort(axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1) + len(v)  # midpoints of edges ab, bc, ca per face
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        ab, bc, ca = m[0], m[1], m[2]
        f = np.concatenate(
            [
                np.stack([a, ab, ca], 1),
                np.stack([ab, b, bc], 1),
                np.stack([ca, bc, c], 1),
                np.stack([ab, bc, ca], 1),
            ]
        )
        v = np.concatenate([v, mid])
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", normal, v[f[:, 0]]) < 0
    f[flip] = f[flip][:, ::-1]
    v.setflags(write=False)
    f32 = f.astype(np.int32)
    f32.setflags(write=False)
    return v, f32


def _unit_vectors(rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
    x = rng.normal(size=(*shape, 3))
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def _deformed_radius(
    unit: FloatArray, rng: np.random.Generator, n: int, kinds: IntArray | None = None
) -> FloatArray:
    """(n, V) radius factors: smooth bumps, a few flat cuts and a little vertex noise.

    ``kinds`` (shape indices) given, blocks get six more cuts, nearer the centre, and weaker
    bumps; slabs a flat top (a horizontal cut); the extra draws come after the round ones.
    """
    n_bumps, n_cuts = 6, 6
    c = _unit_vectors(rng, (n, n_bumps))
    g = rng.normal(0.0, 0.10, (n, n_bumps))
    if kinds is not None:
        g = g * np.where(kinds == 2, 0.3, 1.0)[:, None]
    r = 1.0 + np.einsum("nj,njv->nv", g, np.exp((np.einsum("njk,vk->njv", c, unit) - 1.0) / 0.35))
    normals = _unit_vectors(rng, (n, n_cuts))
    dist = rng.uniform(0.55, 0.9, (n, n_cuts))
    if kinds is not None:
        block = (kinds == 2)[:, None]
        extra_n = _unit_vectors(rng, (n, n_cuts))
        extra_d = rng.uniform(0.55, 0.75, (n, n_cuts))
        extra_d = np.where(block, extra_d, np.inf)
        dist = np.where(block, 0.55 + (dist - 0.55) * 0.6, dist)
        top = np.zeros((n, 1, 3))
        top[:, 0, 2] = -1.0  # up (z is down)
        top_d = np.where(kinds[:, None] == 1, 0.6, np.inf)
        normals = np.concatenate([normals, extra_n, top], axis=1)
        dist = np.concatenate([dist, extra_d, top_d], axis=1)
    cosang = np.einsum("njk,vk->njv", normals, unit)
    cut = np.where(cosang > 1e-3, dist[:, :, None] / np.maximum(cosang, 1e-3), np.inf)
    r = np.minimum(r, cut.min(axis=1))
    r *= 1.0 + rng.normal(0.0, 0.02, r.shape)
    return np.asarray(np.clip(r, 0.55, 1.45), dtype=np.float64)


def _draw_shapes(weights: ArrayLike | None, rng: np.random.Generator, n: int) -> IntArray | None:
    """Each rock's shape index, or None for round only (nothing drawn)."""
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (len(ROCK_SHAPES),) or np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
        msg = f"rock_shapes: expected {len(ROCK_SHAPES)} weights >= 0, not all 0, got {w.tolist()}"
        raise ShapeError(msg)
    if np.all(w[1:] == 0):
        return None
    return rng.choice(len(ROCK_SHAPES), size=n, p=w / w.sum()).astype(np.int32)


def _shape_ranges(
    kinds: IntArray, frac: FloatArray, elong: FloatArray, burial: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The round rock's uniform draws mapped onto each shape's ranges (:data:`_SHAPE_RANGES`)."""
    out = [frac.copy(), elong.copy(), burial.copy()]
    base = ((0.4, 0.6), (1.0, 1.6), (0.1, 0.4))
    for kind, ranges in _SHAPE_RANGES.items():
        sel = kinds == kind
        for k, ((lo, hi), (b0, b1)) in enumerate(zip(ranges, base, strict=True)):
            out[k][sel] = lo + (out[k][sel] - b0) / (b1 - b0) * (hi - lo)
    return out[0], out[1], out[2]


def build_rocks(
    xy: ArrayLike,
    ground_z: ArrayLike,
    diameters_m: ArrayLike,
    rng: np.random.Generator,
    *,
    height_fraction: ArrayLike | None = None,
    shape_weights: ArrayLike | None = None,
) -> tuple[Rocks, FloatArray, IntArray, IntArray]:
    """Rock shapes and their meshes, all drawn from ``rng`` (deterministic for a given state).

    Parameters
    ----------
    xy : (N, 2) array_like of float64, metres, world
        Footprint centres.
    ground_z : (N,) array_like of float64
        Ground z (down) at the centres.
    diameters_m : (N,) array_like of float64
    rng : numpy.random.Generator
    height_fraction : (N,) array_like, optional
        Exposed height over diameter; drawn from the shape's range where NaN or not given
        (round: U(0.4, 0.6)).
    shape_weights : (4,) array_like, optional
        Weights of :data:`ROCK_SHAPES` (normalised here); each rock's shape is drawn first.
        None or round only draws exactly what round rocks always drew.

    Returns
    -------
    rocks : Rocks
    vertices : (V, 3) ndarray of float64, world
    triangles : (T, 3) ndarray of int32
        Indices into ``vertices`` (outward winding).
    rock_of_triangle : (T,) ndarray of int32
        Rock index of each triangle.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    z0 = np.asarray(ground_z, dtype=np.float64).reshape(n)
    d = np.asarray(diameters_m, dtype=np.float64).reshape(n)
    kinds = _draw_shapes(shape_weights, rng, n)
    frac = rng.uniform(0.4, 0.6, n)
    elong = rng.uniform(1.0, 1.6, n)
    burial = rng.uniform(0.1, 0.4, n)  # centre depth as a fraction of the upward extent
    if kinds is not None:
        frac, elong, burial = _shape_ranges(kinds, frac, elong, burial)
    if height_fraction is not None:
        given = np.asarray(height_fraction, dtype=np.float64).reshape(n)
        frac = np.where(np.isfinite(given), given, frac)
    h = frac * d
    yaw = rng.uniform(0.0, 2.0 * np.pi, n)
    albedo = np.exp(rng.normal(0.0, 0.12, n))
    # Horizontal semi-axes: the cross-section at the ground covers pi D^2 / 4.
    widen = 1.0 / np.sqrt(1.0 - burial**2)
    semi_a = 0.5 * d * np.sqrt(elong) * widen
    semi_b = 0.5 * d / np.sqrt(elong) * widen
    up = h / (1.0 - burial)  # extent from the ellipsoid centre to the top
    centre_z = z0 + burial * up  # the centre is below the ground (z down)

    level = np.select([d < b for b, _ in _LEVELS], [lv for _, lv in _LEVELS])
    verts: list[FloatArray] = []
    tris: list[IntArray] = []
    owner: list[IntArray] = []
    tops = np.zeros((n, 3))
    base = 0
    for lv in sorted({lv for _, lv in _LEVELS}):
        idx = np.flatnonzero(level == lv)
        if idx.size == 0:
            continue
        unit, faces = icosphere(lv)
        r = _deformed_radius(unit, rng, idx.size, None if kinds is None else kinds[idx])
        local = r[:, :, None] * unit[None]  # (m, V, 3), z down
        upward = np.max(-local[:, :, 2], axis=1)
        local[:, :, 0] *= semi_a[idx, None]
        local[:, :, 1] *= semi_b[idx, None]
        local[:, :, 2] *= (up[idx] / upward)[:, None]
        cy, sy = np.cos(yaw[idx])[:, None], np.sin(yaw[idx])[:, None]
        world = np.empty_like(local)
        world[:, :, 0] = cy * local[:, :, 0] - sy * local[:, :, 1] + p[idx, 0, None]
        world[:, :, 1] = sy * local[:, :, 0] + cy * local[:, :, 1] + p[idx, 1, None]
        world[:, :, 2] = local[:, :, 2] + centre_z[idx, None]
        top = np.argmin(world[:, :, 2], axis=1)
        tops[idx] = world[np.arange(idx.size), top]
        nv = unit.shape[0]
        offsets = base + nv * np.arange(idx.size, dtype=np.int64)
        tris.append((faces[None].astype(np.int64) + offsets[:, None, None]).reshape(-1, 3))
        owner.append(np.repeat(idx.astype(np.int32), len(faces)))
        verts.append(world.reshape(-1, 3))
        base += nv * idx.size
    # Meshes in rock order (index i = material i + 1), whatever the level grouping.
    if verts:
        vertices = np.concatenate(verts)
        triangles = np.concatenate(tris)
        rock_of = np.concatenate(owner)
        order = np.argsort(rock_of, kind="stable")
        triangles, rock_of = triangles[order], rock_of[order]
    else:
        vertices = np.zeros((0, 3))
        triangles = np.zeros((0, 3), dtype=np.int64)
        rock_of = np.zeros(0, dtype=np.int32)
    rocks = Rocks(
        centres=np.column_stack([p, z0]),
        radii_m=0.5 * d,
        heights_m=z0 - tops[:, 2],
        tops=tops,
        yaw_rad=yaw,
        albedo=albedo,
        shape=None if kinds is None else kinds,
    )
    return rocks, vertices, triangles.astype(np.int32), rock_of.astype(np.int32)
