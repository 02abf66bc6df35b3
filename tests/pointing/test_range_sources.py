"""Tests of rovertrack.pointing.range_sources (one-camera designation) and the terrain readers,
against the exact geometry of the plane scene (tests/support/plane_scene.py)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.base import CameraModel
from rovertrack.calib.rig import Rig
from rovertrack.datasets.terrain import read_dem, read_mesh
from rovertrack.errors import ConfigError, DatasetError, ShapeError
from rovertrack.geometry import R_from_rpy, make_T
from rovertrack.pointing.range_sources import (
    TriangleSurface,
    dem_surface,
    designate_at_range,
    designate_from_range_map,
    designate_on_surface,
    ray_jacobian,
)
from rovertrack.sim.rover import default_rig
from tests.support.plane_scene import PlaneScene, aim_mast

SIGMA_PX = 0.3
# A rover pose: the world frame (north, east, down) 40 m north, 12 m east, tilted a little.
T_WORLD = make_T(R_from_rpy([0.02, -0.03, 0.7]), [40.0, 12.0, -0.4])


@pytest.fixture(scope="module")
def rig() -> Rig:
    return default_rig()


@pytest.fixture(scope="module")
def scene() -> PlaneScene:
    return PlaneScene(rock_centre_xy=(7.8, 1.6), rock_radius_m=0.25)


@pytest.fixture(scope="module")
def left(rig: Rig, scene: PlaneScene) -> CameraModel:
    """The left mast camera looking at the rock 8 m ahead."""
    return rig.camera_in("mast_left", joints=aim_mast(rig, scene.rock_centre, pixel=(400, 500)))


def range_map(model: CameraModel, scene: PlaneScene) -> np.ndarray:
    u, v = np.meshgrid(np.arange(model.width, dtype=float), np.arange(model.height, dtype=float))
    o, d = model.unproject(np.stack([u.ravel(), v.ravel()], axis=1))
    t, _ = scene.intersect(o, d)
    return np.where(np.isfinite(t), t, np.nan).reshape(model.height, model.width)


def ground_mesh(half_m: float = 60.0, step_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The plane z = 0 of the rover frame as a grid mesh (rover frame)."""
    xs = np.arange(-half_m, half_m + step_m / 2, step_m)
    X, Y = np.meshgrid(xs, xs)
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    n = len(xs)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, e = (
        idx[:-1, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
    )
    return V, np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, c], 1)])


def mahalanobis(err: np.ndarray, C: np.ndarray) -> float:
    return float(np.sqrt(err @ np.linalg.solve(C, err)))


# ------------------------------------------------------------------------------ stated range
def test_stated_range_puts_the_point_on_the_ray_with_its_sigma_along_it(
    left: CameraModel, scene: PlaneScene
) -> None:
    pixel = np.array([400.0, 500.0])
    truth = scene.surface_points(left, pixel)[0]
    o, d = left.unproject(pixel)
    r_true = float(np.linalg.norm(truth - o))
    d3 = designate_at_range(left, pixel, r_true, 0.5, sigma_px=SIGMA_PX)
    assert d3.ok and d3.method == "stated"
    np.testing.assert_allclose(d3.point_rover, truth, atol=1e-9)
    assert d3.range_m == pytest.approx(r_true)
    # The stated sigma is the covariance along the ray; across it, r * sigma_px / f.
    assert float(d @ d3.cov_rover @ d) == pytest.approx(0.25, rel=1e-6)
    assert d3.range_sigma_m == pytest.approx(0.5, rel=1e-6)
    across = np.linalg.eigvalsh(d3.cov_rover)[:2]
    f = np.linalg.norm(ray_jacobian(left, pixel)[2], axis=0)  # rad per pixel
    np.testing.assert_allclose(np.sqrt(across), r_true * SIGMA_PX * np.sort(f), rtol=0.02)


def test_stated_range_scatter_matches_its_covariance(left: CameraModel) -> None:
    """Monte Carlo: pixel and range drawn with their sigmas land as the covariance says."""
    rng = np.random.default_rng(0)
    pixel = np.array([700.0, 300.0])
    r, s = 20.0, 0.8
    d0 = designate_at_range(left, pixel, r, s, sigma_px=SIGMA_PX, T_world_from_rover=T_WORLD)
    o, dirs = left.unproject(pixel + SIGMA_PX * rng.standard_normal((4000, 2)))
    pts = o + (r + s * rng.standard_normal(4000))[:, None] * dirs
    pts_w = pts @ T_WORLD[:3, :3].T + T_WORLD[:3, 3]
    np.testing.assert_allclose(pts_w.mean(axis=0), d0.point_world, atol=0.05)
    emp = np.cov(pts_w.T)
    for axis in np.linalg.eigh(d0.cov_world)[1].T:
        assert float(axis @ emp @ axis) == pytest.approx(float(axis @ d0.cov_world @ axis), rel=0.1)


def test_pose_covariance_is_added_as_for_stereo(left: CameraModel) -> None:
    from rovertrack.pointing.designation import to_world

    pixel = np.array([500.0, 520.0])
    S = np.diag([0.04, 0.04, 0.01, 1e-5, 1e-5, 4e-4])
    d3 = designate_at_range(left, pixel, 9.0, 0.1, T_world_from_rover=T_WORLD, pose_cov=S)
    Xw, Cw = to_world(d3.point_rover, d3.cov_rover, T_WORLD, S)
    np.testing.assert_allclose(d3.point_world, Xw)
    np.testing.assert_allclose(d3.cov_world, Cw)
    assert np.all(np.linalg.eigvalsh(d3.cov_world - d3.cov_rover) > -1e-12)


def test_stated_range_failures_and_bad_input(left: CameraModel) -> None:
    got = designate_at_range(left, [10.0, 10.0], math.nan, 0.1)
    assert (got.status, got.reason, got.method) == ("failed", "no_range", "stated")
    assert np.all(np.isnan(got.point_rover))
    assert designate_at_range(left, [10.0, 10.0], -2.0, 0.1).reason == "no_range"
    with pytest.raises(ConfigError, match="range_sigma_m"):
        designate_at_range(left, [10.0, 10.0], 5.0, -0.1)
    with pytest.raises(ShapeError, match="outside"):
        designate_at_range(left, [-5.0, 10.0], 5.0, 0.1)
    with pytest.raises(ShapeError, match="pose_cov"):
        designate_at_range(left, [10.0, 10.0], 5.0, 0.1, pose_cov=np.eye(6))


# ------------------------------------------------------------------------------ range map
def test_range_map_lands_on_the_true_point(left: CameraModel, scene: PlaneScene) -> None:
    D = range_map(left, scene)
    for pixel in ([400.3, 500.6], [120.25, 900.5], [800.0, 700.75]):
        truth = scene.surface_points(left, pixel)[0]
        d3 = designate_from_range_map(left, D, pixel, range_sigma_m=0.02, sigma_px=SIGMA_PX)
        assert d3.ok and d3.method == "depth"
        err = d3.point_rover - truth
        assert float(np.linalg.norm(err)) < 0.005  # bilinear on a range map, metres
        assert mahalanobis(err, d3.cov_rover) < 3.0


def test_range_map_slope_moves_the_pixel_error_along_the_ground(
    left: CameraModel, scene: PlaneScene
) -> None:
    """On the ground the point moves with the pixel along the plane (z stays 0)."""
    D = range_map(left, scene)
    d3 = designate_from_range_map(left, D, [120.0, 900.0], range_sigma_m=0.0, sigma_px=SIGMA_PX)
    z = np.array([0.0, 0.0, 1.0])
    w = np.linalg.eigvalsh(d3.cov_rover)
    assert float(z @ d3.cov_rover @ z) < 1e-3 * w[-1]  # the ground plane: no spread along z
    sphere = designate_at_range(left, [120.0, 900.0], d3.range_m, 0.0, sigma_px=SIGMA_PX)
    assert np.trace(d3.cov_rover) > 2 * np.trace(sphere.cov_rover)  # oblique: stretched


def test_range_map_failures(left: CameraModel, scene: PlaneScene) -> None:
    D = range_map(left, scene)
    D[500:503, 400:403] = np.nan
    got = designate_from_range_map(left, D, [401.0, 501.0], range_sigma_m=0.02)
    assert (got.status, got.reason) == ("failed", "range_map_nan")
    edge = designate_from_range_map(left, D, [399.4, 499.0], range_sigma_m=0.02)
    assert edge.ok  # a NaN neighbour: the nearest pixel's range
    with pytest.raises(ShapeError, match="range_map: expected shape"):
        designate_from_range_map(left, D[:10], [1.0, 1.0], range_sigma_m=0.02)


# ------------------------------------------------------------------------------ mesh and DEM
def test_mesh_ray_cast_lands_on_the_true_point(left: CameraModel, scene: PlaneScene) -> None:
    V, F = ground_mesh()
    Vw = V @ T_WORLD[:3, :3].T + T_WORLD[:3, 3]
    surface = TriangleSurface(Vw, F, sigma_m=0.05, source="ground.ply")
    pixel = np.array([120.0, 900.0])  # the ground, not the rock
    truth = scene.surface_points(left, pixel)[0]
    d3 = designate_on_surface(left, pixel, surface, T_world_from_rover=T_WORLD)
    assert d3.ok and d3.method == "mesh"
    np.testing.assert_allclose(d3.point_rover, truth, atol=1e-6)
    np.testing.assert_allclose(d3.point_world, T_WORLD[:3, :3] @ truth + T_WORLD[:3, 3], atol=1e-6)
    # Along the surface normal only the surface's sigma remains (the pixel moves the point
    # within the surface); along the ray it is sigma / cos(incidence).
    n = np.array([0.0, 0.0, 1.0])
    assert float(n @ d3.cov_rover @ n) == pytest.approx(0.05**2, rel=1e-6)
    _, d = left.unproject(pixel)
    assert d3.range_sigma_m >= 0.05 / abs(d[2]) * 0.999


def test_mesh_failures(left: CameraModel) -> None:
    V, F = ground_mesh(half_m=3.0)
    surface = TriangleSurface(V, F, sigma_m=0.05)
    got = designate_on_surface(left, [500.0, 10.0], surface)  # above the horizon
    assert (got.status, got.reason, got.method) == ("failed", "ray_misses_surface", "mesh")
    wall = TriangleSurface(
        np.array([[0, -1, 0], [20, -1, 0], [0, -1, -5.0]]), np.array([[0, 1, 2]]), 0.1
    )
    assert designate_on_surface(left, [500.0, 500.0], wall).reason in (
        "ray_misses_surface",
        "grazing_incidence",
    )
    with pytest.raises(ShapeError, match="indices"):
        TriangleSurface(V, F + len(V), sigma_m=0.05)
    with pytest.raises(ConfigError, match="sigma_m"):
        TriangleSurface(V, F, sigma_m=-1.0)


def test_dem_of_a_sloping_site_lands_on_the_true_point(left: CameraModel) -> None:
    """A DEM (east, north, up) of a plane rising 5 % to the north, the world origin at
    easting 500, northing 3000, height 100; the rover at the world origin, level."""
    xs = np.arange(440.0, 560.0, 1.5)
    ys = np.arange(3060.0, 2940.0, -1.5)
    _, N = np.meshgrid(xs, ys)
    H = 100.0 + 0.05 * (N - 3000.0)
    surface = dem_surface(H, xs, ys, sigma_m=0.1, origin_enu_m=(500.0, 3000.0, 100.0))
    pixel = np.array([300.0, 800.0])
    d3 = designate_on_surface(left, pixel, surface, T_world_from_rover=np.eye(4))
    assert d3.ok and d3.method == "dem"
    o, d = left.unproject(pixel)
    # world = (north, east, down): the plane is z = -0.05 x.
    t = -(o[2] + 0.05 * o[0]) / (d[2] + 0.05 * d[0])
    np.testing.assert_allclose(d3.point_world, o + t * d, atol=1e-6)
    with pytest.raises(ShapeError, match="no cell"):
        dem_surface(np.full((3, 3), np.nan), [0, 1, 2], [2, 1, 0], sigma_m=0.1)


# ------------------------------------------------------------------------------ readers
def test_read_mesh_round_trip_and_errors(tmp_path: Path) -> None:
    import open3d as o3d

    V, F = ground_mesh(half_m=4.0)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32))
    )
    for name in ("g.ply", "g.obj"):
        assert o3d.io.write_triangle_mesh(tmp_path / name, mesh)
        V2, F2 = read_mesh(tmp_path / name)
        assert F2.shape == F.shape
        np.testing.assert_allclose(np.sort(V2, axis=0), np.sort(V, axis=0), atol=1e-6)
    with pytest.raises(DatasetError, match=r"g\.stl: expected a \.ply or \.obj"):
        read_mesh(tmp_path / "g.stl")
    with pytest.raises(DatasetError, match="no such mesh"):
        read_mesh(tmp_path / "none.ply")
    (tmp_path / "bad.ply").write_text("not a mesh\n")
    with pytest.raises(DatasetError, match=r"bad\.ply: no triangles"):
        read_mesh(tmp_path / "bad.ply")


def _geotiff(path: Path, Z: np.ndarray, model_type: int = 1, raster_type: int = 1) -> None:
    import tifffile

    tags: list[tuple[int, str, int, Any, bool]] = [
        (33550, "d", 3, (2.0, 2.0, 0.0), False),
        (33922, "d", 6, (0, 0, 0, 100.0, 500.0, 0.0), False),
        (34735, "H", 12, (1, 1, 0, 2, 1024, 0, 1, model_type, 1025, 0, 1, raster_type), False),
        (42113, "s", 0, "-9999", False),
    ]
    tifffile.imwrite(path, Z.astype(np.float32), extratags=tags)


def test_read_dem_geotiff(tmp_path: Path) -> None:
    Z = np.arange(12, dtype=np.float32).reshape(3, 4)
    Z[0, 0] = -9999
    _geotiff(tmp_path / "dem.tif", Z)
    g = read_dem(tmp_path / "dem.tif")
    np.testing.assert_allclose(g.x_east_m, [101.0, 103.0, 105.0, 107.0])  # pixel centres
    np.testing.assert_allclose(g.y_north_m, [499.0, 497.0, 495.0])
    assert math.isnan(g.heights[0, 0]) and g.heights[2, 3] == 11.0
    _geotiff(tmp_path / "point.tif", Z, raster_type=2)
    np.testing.assert_allclose(read_dem(tmp_path / "point.tif").x_east_m[0], 100.0)
    _geotiff(tmp_path / "geo.tif", Z, model_type=2)
    with pytest.raises(DatasetError, match=r"geo\.tif: a geographic DEM"):
        read_dem(tmp_path / "geo.tif")
    import tifffile

    tifffile.imwrite(tmp_path / "plain.tif", Z)
    with pytest.raises(DatasetError, match=r"plain\.tif: not a GeoTIFF"):
        read_dem(tmp_path / "plain.tif")
    with pytest.raises(DatasetError, match="no such DEM"):
        read_dem(tmp_path / "none.tif")


def test_terrain_files_through_a_range_spec(tmp_path: Path, left: CameraModel) -> None:
    """A DEM GeoTIFF written to disk, read through the spec (relative to a traverse folder),
    gives the same point as the in-memory grid; a missing file names itself."""
    from rovertrack.datasets.schema import RangeSpec
    from rovertrack.pointing.one_camera import check_range_spec, terrain_surface

    xs = 440.0 + 2.0 * np.arange(60) + 1.0  # pixel centres of a PixelIsArea grid
    ys = 3060.0 - 2.0 * np.arange(60) - 1.0
    _, N = np.meshgrid(xs, ys)
    H = (100.0 + 0.05 * (N - 3000.0)).astype(np.float32)
    import tifffile

    tags: list[tuple[int, str, int, Any, bool]] = [
        (33550, "d", 3, (2.0, 2.0, 0.0), False),
        (33922, "d", 6, (0, 0, 0, 440.0, 3060.0, 0.0), False),
        (34735, "H", 12, (1, 1, 0, 2, 1024, 0, 1, 1, 1025, 0, 1, 1), False),
    ]
    (tmp_path / "terrain").mkdir()
    tifffile.imwrite(tmp_path / "terrain" / "dem.tif", H, extratags=tags)
    spec = RangeSpec("dem", 0.1, path="terrain/dem.tif", origin_enu_m=(500.0, 3000.0, 100.0))
    surface = terrain_surface(spec, tmp_path)
    assert surface.kind == "dem" and terrain_surface(spec, tmp_path) is surface  # read once
    expect = dem_surface(H, xs, ys, sigma_m=0.1, origin_enu_m=(500.0, 3000.0, 100.0))
    pixel = [300.0, 800.0]
    a = designate_on_surface(left, pixel, surface, T_world_from_rover=np.eye(4))
    b = designate_on_surface(left, pixel, expect, T_world_from_rover=np.eye(4))
    assert a.ok and a.method == "dem"
    np.testing.assert_allclose(a.point_world, b.point_world, atol=1e-4)
    with pytest.raises(DatasetError, match=r"none\.ply: no such mesh"):
        terrain_surface(RangeSpec("mesh", 0.1, path="none.ply"), tmp_path)
    with pytest.raises(ConfigError, match=r"range\.range_m"):
        check_range_spec(RangeSpec("stated", 0.1))
    with pytest.raises(ConfigError, match=r"range\.source"):
        check_range_spec(RangeSpec("lidar", 0.1))
