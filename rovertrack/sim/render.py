"""Ray-cast rendering of a simulated field through the exact camera models.

Each pixel's ray comes from the camera model's own ``unproject`` (so CAHVOR distortion and the
moving entrance pupil of CAHVORE fish-eyes are exactly those of the model), cached per model
object and moved into the world with ``T_world_from_camera``. Open3D's ``RaycastingScene``
(Embree) finds the first hit; the range is the distance from the ray's origin along its unit
direction, as ``model.unproject`` defines it, so ``origin + range * direction`` is the hit.

Shading is Lambertian with ambient light and cast shadows::

    value = albedo * albedo_scale * (ambient + (1 - ambient) * max(0, n . sun) * lit)

with ``n`` the smooth normal (vertex normals interpolated with the hit's barycentric
coordinates) and ``lit`` 0 where a ray from the hit (lifted 1 mm along the face normal) towards
the sun hits anything. Where nothing is hit the sky shows, a little brighter near the horizon.
With ``haze`` > 0 an airlight that grows with range (the horizon sky's brightness) replaces part
of the light from each hit, lowering the contrast of far ground.
The sensor turns ``exposure * value`` of full scale into electrons (``gain_e_per_dn``), adds
Poisson shot noise and Gaussian read noise from the caller's generator, clips and quantises to
``bits`` (12 by default: values 0 .. 4095 in uint16).

Open3D is imported only when a :class:`Renderer` is built.
"""

from __future__ import annotations

from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ShapeError
from rovertrack.geometry.se3 import check_T
from rovertrack.sim._checks import ConfigError, check_int, check_number, config_from_mapping
from rovertrack.sim.rays import Clock, RayCache, rows3
from rovertrack.sim.terrain import Terrain
from rovertrack.sim.texture import TextureSet

__all__ = ["RenderConfig", "Renderer", "Rendering", "sun_direction"]

IntArray = NDArray[np.int32]

_SHADOW_OFFSET_M = 1e-3
_RAY_CACHE_SIZE = 8


@dataclass(frozen=True)
class RenderConfig:
    """Lighting and sensor parameters; every value is checked, errors name the key.

    Attributes
    ----------
    sun_azimuth_rad : float
        Sun azimuth from north (x) towards east (y).
    sun_elevation_rad : float
        Sun elevation above the horizon.
    ambient : float
        Fraction of the light that is ambient, in [0, 1].
    albedo_scale : float
        Multiplies every albedo.
    exposure : float
        Fraction of full scale reached by albedo 1 lit head-on.
    read_noise_dn : float
        Gaussian read noise (DN, rms).
    gain_e_per_dn : float
        Electrons per DN (shot noise is Poisson in electrons).
    bits : int
        Image bit depth (values 0 .. 2**bits - 1).
    threads : int
        Open3D threads for the scene build and the casts, 0 for its default (all cores).
    sky_horizon, sky_zenith : float
        Sky brightness (in units of a lit albedo) at the horizon and straight up.
    soil_albedo, rock_albedo, texture_contrast : float
        Passed to :class:`~rovertrack.sim.texture.TextureSet`.
    albedo_source : str
        ``builtin`` (the procedural mix of :class:`~rovertrack.sim.texture.TextureSet`),
        ``skimage`` (scikit-image's offline regolith-like photographs) or a folder of images
        (PNG, TIFF, PDS3 IMG): :class:`~rovertrack.sim.albedo.PhotoTextureSet`.
    albedo_texel_m : float
        Metres per texel of the photographs on the ground and rocks (not for ``builtin``).
    albedo_seed : int
        Which photographs, windows, rotations and offsets (not for ``builtin``).
    mipmap : bool
        Filter the texture to each pixel's footprint (False samples the full-resolution
        texture: aliasing that differs between the two eyes; for comparisons).
    haze : float
        Fraction of the light from 10 m away replaced by airlight (the horizon sky's
        brightness): ``value = T value + (1 - T) sky_horizon``, ``T = (1 - haze)**(r / 10 m)``.
    """

    sun_azimuth_rad: float = 2.4
    sun_elevation_rad: float = 0.7
    ambient: float = 0.25
    albedo_scale: float = 1.0
    exposure: float = 0.8
    read_noise_dn: float = 2.0
    gain_e_per_dn: float = 4.0
    bits: int = 12
    threads: int = 0
    sky_horizon: float = 0.55
    sky_zenith: float = 0.35
    soil_albedo: float = 0.55
    rock_albedo: float = 0.65
    texture_contrast: float = 1.0
    albedo_source: str = "builtin"
    albedo_texel_m: float = 0.003
    albedo_seed: int = 0
    mipmap: bool = True
    haze: float = 0.0

    def __post_init__(self) -> None:
        def num(key: str, **bounds: Any) -> float:
            return check_number(f"RenderConfig.{key}", getattr(self, key), **bounds)

        num("sun_azimuth_rad")
        num("sun_elevation_rad", low=-np.pi / 2, high=np.pi / 2)
        num("ambient", low=0.0, high=1.0)
        num("albedo_scale", low=0.0)
        num("exposure", low=0.0, low_open=True)
        num("read_noise_dn", low=0.0)
        num("gain_e_per_dn", low=0.0, low_open=True)
        check_int("RenderConfig.bits", self.bits, low=1, high=16)
        check_int("RenderConfig.threads", self.threads, low=0)
        num("sky_horizon", low=0.0)
        num("sky_zenith", low=0.0)
        num("soil_albedo", low=0.0, high=1.0)
        num("rock_albedo", low=0.0, high=1.0)
        num("texture_contrast", low=0.0)
        num("albedo_texel_m", low=1e-4, high=0.1)
        check_int("RenderConfig.albedo_seed", self.albedo_seed, low=0)
        num("haze", low=0.0, high=0.99)
        if not isinstance(self.albedo_source, str) or not self.albedo_source:
            msg = (
                "RenderConfig.albedo_source: expected builtin, skimage or a folder, "
                f"got {self.albedo_source!r}"
            )
            raise ConfigError(msg)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, where: str = "render") -> RenderConfig:
        """Build from a mapping (e.g. a YAML preset); unknown keys raise :class:`ConfigError`."""
        return config_from_mapping(cls, values, where)

    @property
    def full_scale(self) -> int:
        """Largest pixel value, ``2**bits - 1``."""
        return int(2**self.bits - 1)


def _textures(cfg: RenderConfig, seed: int) -> TextureSet:
    """The texture set a config asks for (the procedural one, or photographs)."""
    if cfg.albedo_source == "builtin":
        return TextureSet(
            seed,
            soil_albedo=cfg.soil_albedo,
            rock_albedo=cfg.rock_albedo,
            contrast=cfg.texture_contrast,
        )
    from rovertrack.sim.albedo import PhotoTextureSet

    return PhotoTextureSet(
        cfg.albedo_source,
        cfg.albedo_seed + seed,
        texel_m=cfg.albedo_texel_m,
        soil_albedo=cfg.soil_albedo,
        rock_albedo=cfg.rock_albedo,
        contrast=cfg.texture_contrast,
    )


def sun_direction(azimuth_rad: float, elevation_rad: float) -> FloatArray:
    """Unit vector towards the sun in the world frame (x north, y east, z down).

    Examples
    --------
    >>> sun_direction(0.0, np.pi / 2).round(12) + 0.0
    array([ 0.,  0., -1.])
    """
    az = check_number("azimuth_rad", azimuth_rad)
    el = check_number("elevation_rad", elevation_rad, low=-np.pi / 2, high=np.pi / 2)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])


@dataclass(frozen=True, eq=False)
class Rendering:
    """One rendered image with its ground truth.

    Attributes
    ----------
    image : (h, w) ndarray of uint16
        Pixel values 0 .. 2**bits - 1.
    range_m : (h, w) ndarray of float32
        Distance from each pixel's ray origin along its unit direction to the hit (metres),
        NaN where nothing is hit or the pixel is outside the model's domain.
    material : (h, w) ndarray of int32
        -1 where nothing is hit, 0 ground, ``i + 1`` rock ``i``.
    """

    image: NDArray[np.uint16]
    range_m: NDArray[np.float32]
    material: IntArray


class Renderer:
    """Ray-casting renderer of a :class:`~rovertrack.sim.terrain.Terrain`.

    Parameters
    ----------
    terrain : Terrain
    config : RenderConfig
    seed_texture : int
        Seed of the procedural texture layers (:class:`~rovertrack.sim.texture.TextureSet`).

    Notes
    -----
    The scene (Embree's BVH) is built here, with ``config.threads`` threads; pixel rays are
    unprojected once per camera model object (the last few are cached) and reused.
    """

    def __init__(
        self, terrain: Terrain, config: RenderConfig | None = None, *, seed_texture: int = 0
    ) -> None:
        import open3d as o3d

        if not isinstance(terrain, Terrain):
            msg = f"terrain: expected a Terrain, got {type(terrain).__name__}"
            raise ConfigError(msg)
        cfg = RenderConfig() if config is None else config
        if not isinstance(cfg, RenderConfig):
            msg = f"config: expected a RenderConfig, got {type(cfg).__name__}"
            raise ConfigError(msg)
        self.terrain = terrain
        self.config = cfg
        self.textures = _textures(cfg, check_int("seed_texture", seed_texture, low=0))
        self._o3c: Any = o3d.core  # its stubs want dtype and device that have defaults
        self._scene = o3d.t.geometry.RaycastingScene(nthreads=cfg.threads)
        self._scene.add_triangles(
            self._o3c.Tensor(np.ascontiguousarray(terrain.vertices, dtype=np.float32)),
            self._o3c.Tensor(np.ascontiguousarray(terrain.triangles, dtype=np.uint32)),
        )
        self._material = terrain.material
        # Vertex normals at each triangle's corners, component-major: (9, T) for
        # (corner 0 x, y, z, corner 1 x, y, z, corner 2 x, y, z).
        corners = terrain.vertex_normals.astype(np.float32)[terrain.triangles]  # (T, 3, 3)
        self._corner_normals = np.ascontiguousarray(corners.reshape(-1, 9).T)
        self._rock_centres = terrain.rocks.centres
        self._rock_albedo = terrain.rocks.albedo
        self._rays = RayCache(_RAY_CACHE_SIZE)
        # Embree builds its BVH on the first query: do it now so that renders time only casts.
        self.cast(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))

    # ------------------------------------------------------------------ casting
    def _tensor(self, rays: NDArray[np.float32]) -> Any:
        return self._o3c.Tensor(np.ascontiguousarray(rays, dtype=np.float32))

    def _cast_rays(self, rays: NDArray[np.float32]) -> dict[str, Any]:
        ans = self._scene.cast_rays(self._tensor(rays), nthreads=self.config.threads)
        return {k: v.numpy() for k, v in ans.items()}

    def _hit_normals(
        self, prim: NDArray[np.uint32], uv: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """(3, N) smooth unit normals at hits: vertex normals interpolated barycentrically."""
        u = np.ascontiguousarray(uv[:, 0])
        v = np.ascontiguousarray(uv[:, 1])
        w = 1.0 - u - v
        cn = self._corner_normals
        n = np.empty((3, len(prim)), dtype=np.float32)
        for k in range(3):
            n[k] = np.take(cn[k], prim) * w
            n[k] += np.take(cn[3 + k], prim) * u
            n[k] += np.take(cn[6 + k], prim) * v
        n *= 1.0 / np.maximum(np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-12)
        return n

    def cast(
        self, origins: ArrayLike, directions: ArrayLike
    ) -> tuple[FloatArray, FloatArray, IntArray]:
        """Cast rays into the scene.

        Parameters
        ----------
        origins : (N, 3) array_like of float64, metres, world
        directions : (N, 3) array_like of float64
            Need not be unit; ranges are metres along the normalised direction.

        Returns
        -------
        range_m : (N,) ndarray of float64
            Distance to the first hit, ``inf`` on a miss.
        normals : (N, 3) ndarray of float64
            Smooth unit surface normal at the hit, turned towards the ray's origin; NaN on a miss.
        material : (N,) ndarray of int32
            -1 on a miss, 0 ground, ``i + 1`` rock ``i``.
        """
        o = rows3(origins, "origins")
        d = rows3(directions, "directions")
        if len(o) != len(d):
            msg = (
                "origins and directions: expected the same number of rows, "
                f"got {len(o)} and {len(d)}"
            )
            raise ShapeError(msg)
        norm = np.linalg.norm(d, axis=1)
        if np.any(norm <= 0):
            msg = "directions: expected non-zero vectors"
            raise ShapeError(msg)
        d = d / norm[:, None]
        ans = self._cast_rays(np.concatenate([o, d], axis=1).astype(np.float32))
        t = ans["t_hit"].astype(np.float64)
        hit = np.isfinite(t)
        normals = np.full((len(o), 3), np.nan)
        material = np.full(len(o), -1, dtype=np.int32)
        if hit.any():
            prim = ans["primitive_ids"][hit]
            n = self._hit_normals(prim, ans["primitive_uvs"][hit]).T
            face = ans["primitive_normals"][hit]
            back = np.einsum("ij,ij->i", face, d[hit]) > 0  # seen from inside
            normals[hit] = np.where(back[:, None], -n, n)
            material[hit] = self._material[prim]
        return t, normals, material

    def visible(
        self, points_world: ArrayLike, from_world: ArrayLike, *, tol_m: float = 0.01
    ) -> NDArray[np.bool_]:
        """Whether the segment from ``from_world`` to each point is unobstructed.

        Parameters
        ----------
        points_world : (N, 3) or (3,) array_like of float64, metres
        from_world : (3,) or (N, 3) array_like of float64, metres
            The viewpoint(s), e.g. a camera centre.
        tol_m : float
            The last ``tol_m`` of each segment is not tested (the point's own surface).

        Returns
        -------
        visible : (N,) ndarray of bool
        """
        p = rows3(points_world, "points_world")
        f = rows3(from_world, "from_world")
        if len(p) != len(f) and 1 not in (len(p), len(f)):
            msg = (
                f"from_world: expected (3,) or as many rows as points_world ({len(p)}), "
                f"got shape {np.shape(from_world)}"
            )
            raise ShapeError(msg)
        tol = check_number("tol_m", tol_m, low=0.0)
        p, f = np.broadcast_arrays(p, f)
        seg = p - f
        dist = np.linalg.norm(seg, axis=1)
        out = np.ones(len(p), dtype=bool)
        test = dist > tol
        if test.any():
            # Scale each direction so that t = 1 is tol_m short of the point (one tfar for all).
            dirs = seg[test] * ((dist[test] - tol) / dist[test])[:, None]
            rays = np.concatenate([f[test], dirs], axis=1).astype(np.float32)
            occ = self._scene.test_occlusions(
                self._tensor(rays), tnear=0.0, tfar=1.0, nthreads=self.config.threads
            ).numpy()
            out[test] = ~occ.astype(bool)
        return out

    def surface_z(self, xy: ArrayLike) -> tuple[FloatArray, IntArray]:
        """Top surface (ground or rock) z at world ``xy`` (N, 2), by vertical rays.

        Returns
        -------
        z : (N,) ndarray of float64
            NaN where nothing is below.
        material : (N,) ndarray of int32
        """
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        top = float(np.min(self.terrain.vertices[:, 2])) - 1.0
        o = np.column_stack([p, np.full(len(p), top)])
        d = np.tile([0.0, 0.0, 1.0], (len(p), 1))
        t, _, mat = self.cast(o, d)
        return np.where(np.isfinite(t), top + t, np.nan), mat

    # ---------------------------------------------------------------- rendering
    def render(
        self,
        camera: CameraModel,
        T_world_from_camera: ArrayLike,
        *,
        rng: np.random.Generator,
        sun_dir_world: ArrayLike | None = None,
        timings: MutableMapping[str, float] | None = None,
    ) -> Rendering:
        """Render one image with its range and material maps.

        Parameters
        ----------
        camera : CameraModel
            The camera's model in ITS OWN frame; its pixel rays are unprojected once per model
            object and cached.
        T_world_from_camera : (4, 4) array_like
            Pose of that frame in the world.
        rng : numpy.random.Generator
            Source of the sensor noise (the only randomness of a render).
        sun_dir_world : (3,) array_like, optional
            Direction towards the sun (normalised here); from the config's azimuth and
            elevation by default.
        timings : mutable mapping, optional
            Filled with the seconds spent in ``rays``, ``cast``, ``shadows``, ``shading``
            and ``noise``.

        Returns
        -------
        Rendering
        """
        if not isinstance(camera, CameraModel):
            msg = f"camera: expected a CameraModel, got {type(camera).__name__}"
            raise ShapeError(msg)
        T = check_T(T_world_from_camera, "T_world_from_camera")
        sun = self._sun(sun_dir_world)
        clock = Clock(timings)
        cfg = self.config
        rays = self._rays(camera)
        R = T[:3, :3].astype(np.float32)
        n_px = len(rays.valid)
        o_w = T[:3, :3] @ rays.origins + T[:3, 3:4]  # (3, N) or (3, 1)
        dc = rays.directions
        d = [R[k, 0] * dc[0] + R[k, 1] * dc[1] + R[k, 2] * dc[2] for k in range(3)]
        ray32 = np.empty((n_px, 6), dtype=np.float32)
        for k in range(3):
            ray32[:, k] = o_w[k]
            ray32[:, 3 + k] = d[k]
        if not rays.all_valid:  # any ray will do; these pixels are masked below
            ray32[~rays.valid, 3:] = (0.0, 0.0, -1.0)
        clock("rays")

        ans = self._cast_rays(ray32)
        t_hit = ans["t_hit"]
        hit = np.isfinite(t_hit)
        if not rays.all_valid:
            hit &= rays.valid
        # Every pixel goes through (a miss as a hit at range 0 of some triangle); masked at the
        # end, which is cheaper than gathering the hits.
        prim = np.minimum(ans["primitive_ids"], np.uint32(len(self._material) - 1))
        t = np.where(hit, t_hit, np.float32(0.0))
        p = [(o_w[k].astype(np.float32) + t * d[k]) for k in range(3)]
        n = self._hit_normals(prim, ans["primitive_uvs"])
        face = ans["primitive_normals"]
        f = [face[:, k] for k in range(3)]
        f_dot_d = f[0] * d[0] + f[1] * d[1] + f[2] * d[2]
        if np.any(f_dot_d[hit] > 0):  # a face seen from inside: turn its normals around
            flip = np.where(f_dot_d > 0, np.float32(-1.0), np.float32(1.0))
            n *= flip
            f = [fk * flip for fk in f]
        mat = np.where(hit, np.take(self._material, prim), np.int32(-1))
        clock("cast")

        s32 = sun.astype(np.float32)
        cos_sun = s32[0] * n[0] + s32[1] * n[1] + s32[2] * n[2]
        lit = (cos_sun > 0) & hit
        idx = np.flatnonzero(lit)
        if idx.size:
            srays = np.empty((idx.size, 6), dtype=np.float32)
            for k in range(3):
                srays[:, k] = np.take(p[k], idx) + np.float32(_SHADOW_OFFSET_M) * np.take(f[k], idx)
                srays[:, 3 + k] = s32[k]
            occluded = self._scene.test_occlusions(
                self._tensor(srays), nthreads=cfg.threads
            ).numpy()
            lit[idx[occluded.astype(bool)]] = False
        clock("shadows")

        cos_incidence = np.maximum(np.abs(f_dot_d), np.float32(0.05))
        footprint = t * rays.pixel_angle / np.sqrt(cos_incidence)
        if not cfg.mipmap:
            footprint = np.zeros_like(footprint)
        albedo = self.textures.ground_albedo_at(p[0], p[1], footprint)
        ridx = np.flatnonzero(mat > 0)
        if ridx.size:
            rock = np.take(mat, ridx) - 1
            local = np.stack([np.take(p[k], ridx) for k in range(3)], axis=1)
            local -= np.take(self._rock_centres, rock, axis=0)
            albedo[ridx] = self.textures.rock_albedo(
                local,
                np.take(n, ridx, axis=1).T,
                np.take(footprint, ridx),
                rock,
                np.take(self._rock_albedo, rock),
            )
        shade = np.where(lit, cos_sun, np.float32(0.0))
        shade *= np.float32(1.0 - cfg.ambient)
        shade += np.float32(cfg.ambient)
        shade *= albedo
        shade *= np.float32(cfg.albedo_scale)
        up = np.minimum(np.maximum(-d[2], np.float32(0.0)), np.float32(1.0))
        sky = np.float32(cfg.sky_horizon) + np.float32(cfg.sky_zenith - cfg.sky_horizon) * up
        if cfg.haze > 0:
            # Airlight: T = (1 - haze) ** (range / 10 m) of the light comes through.
            trans = np.exp(t * np.float32(np.log1p(-cfg.haze) / 10.0))
            shade *= trans
            shade += np.float32(cfg.sky_horizon) * (np.float32(1.0) - trans)
        value = np.where(hit, shade, sky)
        if not rays.all_valid:
            value[~rays.valid] = 0.0
        clock("shading")

        full = cfg.full_scale
        gain = cfg.gain_e_per_dn
        electrons = value.astype(np.float64)
        electrons *= cfg.exposure * full * gain
        np.minimum(electrons, 4.0 * full * gain, out=electrons)  # far past saturation
        dn = rng.poisson(electrons).astype(np.float64)
        dn /= gain
        dn += rng.normal(0.0, 1.0, n_px) * cfg.read_noise_dn
        np.rint(dn, out=dn)
        np.minimum(np.maximum(dn, 0.0, out=dn), full, out=dn)
        image = dn.astype(np.uint16)
        clock("noise")

        h, w = camera.height, camera.width
        range_m = np.where(hit, t_hit, np.float32(np.nan))
        return Rendering(
            image=image.reshape(h, w),
            range_m=range_m.reshape(h, w),
            material=mat.reshape(h, w),
        )

    def _sun(self, sun_dir_world: ArrayLike | None) -> FloatArray:
        if sun_dir_world is None:
            return sun_direction(self.config.sun_azimuth_rad, self.config.sun_elevation_rad)
        try:
            s = np.asarray(sun_dir_world, dtype=np.float64)
        except (TypeError, ValueError) as err:
            msg = f"sun_dir_world: expected 3 numbers, got {sun_dir_world!r}"
            raise ShapeError(msg) from err
        norm = float(np.linalg.norm(s)) if s.shape == (3,) else 0.0
        if s.shape != (3,) or not np.isfinite(norm) or norm == 0.0:
            msg = f"sun_dir_world: expected a finite non-zero (3,) vector, got {s.tolist()!r}"
            raise ShapeError(msg)
        return s / norm
