"""Tests of the Morphin-style grid map on synthetic clouds with known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.geometry import invert, make_T
from rovertrack.navigation import (
    OBSTACLE,
    TRAVERSABLE,
    UNKNOWN,
    GridParams,
    build_grid_map,
    map_frame,
)


def plane_cloud(n: int = 120_000, seed: int = 0, noise_m: float = 0.003) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-1.0, -2.5], [4.0, 2.5], (n, 2))
    return np.c_[xy, rng.normal(0.0, noise_m, n)]


def interior(grid: object) -> tuple[slice, slice]:
    return slice(6, -6), slice(6, -6)  # away from the map's edges (footprints cut off there)


def test_flat_plane_is_traversable() -> None:
    g = build_grid_map(plane_cloud())
    sl = interior(g)
    assert np.all(g.state[sl] == TRAVERSABLE)
    assert np.nanmax(g.slope_rad[sl]) < math.radians(1.0)
    assert np.nanmax(g.roughness_m[sl]) < 0.005  # m: the 3 mm noise
    assert np.nanmax(np.abs(g.height_m[sl])) < 0.003
    assert np.nanmin(g.goodness[sl]) > 0.8


def test_tilted_plane_slope_and_limit() -> None:
    P = plane_cloud(noise_m=0.0)
    for deg, state in ((15.0, TRAVERSABLE), (35.0, OBSTACLE)):
        Q = P.copy()
        Q[:, 2] = -np.tan(np.radians(deg)) * Q[:, 1]  # rising to the right (z down)
        g = build_grid_map(Q)
        sl = interior(g)
        assert np.nanmedian(g.slope_rad[sl]) == pytest.approx(np.radians(deg), abs=1e-3)
        assert np.all(g.state[sl] == state)


def test_step_of_box_is_an_obstacle_grown_by_the_footprint() -> None:
    P = plane_cloud()
    box = (P[:, 0] > 1.5) & (P[:, 0] < 2.1) & (np.abs(P[:, 1]) < 0.3)
    P[box, 2] -= 0.3
    p = GridParams()
    g = build_grid_map(P, params=p)
    x, y = g.centres()
    X, Y = np.meshgrid(x, y, indexing="ij")
    # Distance from each cell centre to the box.
    dx = np.maximum(np.maximum(1.5 - X, X - 2.1), 0.0)
    dy = np.maximum(np.abs(Y) - 0.3, 0.0)
    d = np.hypot(dx, dy)
    assert np.all(g.state[d < p.footprint_radius_m - p.cell_m] == OBSTACLE)
    far = d > p.footprint_radius_m + 2 * p.cell_m
    sl = np.zeros_like(far)
    sl[interior(g)] = True
    assert np.all(g.state[far & sl] == TRAVERSABLE)
    assert np.nanmax(g.step_m) == pytest.approx(0.3, abs=0.01)


def test_a_small_step_is_traversable() -> None:
    P = plane_cloud()
    P[P[:, 0] > 1.5, 2] -= 0.1  # a 10 cm ledge: under Rocky 8's 0.2 m
    g = build_grid_map(P, params=GridParams(max_roughness_m=0.1))
    assert np.all(g.state[interior(g)] == TRAVERSABLE)
    assert np.nanmax(g.step_m) == pytest.approx(0.1, abs=0.01)


def test_sparse_points_are_unknown() -> None:
    P = plane_cloud()
    far = P[:, 0] > 2.0
    keep = ~far | (np.arange(len(P)) % 200 == 0)  # ~1 point per cell beyond 2 m
    g = build_grid_map(P[keep])
    x, _ = g.centres()
    assert np.all(g.state[x > 2.6][:, 6:-6] == UNKNOWN)
    assert np.all(np.isnan(g.goodness[x > 2.6]))
    assert np.all(g.state[(x > 0) & (x < 1.4)][:, 6:-6] == TRAVERSABLE)
    assert g.n_unknown > 0


def test_world_frame_cloud_through_the_map_frame() -> None:
    """A cloud in the world, at a rover pose that is pitched: the map is level all the same."""
    P = plane_cloud(noise_m=0.0)
    yaw, pitch = 0.7, 0.1
    c, s = math.cos(yaw), math.sin(yaw)
    R_yaw = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    cp, sp = math.cos(pitch), math.sin(pitch)
    R_pitch = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    T_wr = make_T(R_yaw @ R_pitch, [3.0, -2.0, 0.4])
    T_wm = map_frame(T_wr)
    assert np.allclose(T_wm[:3, 2], [0, 0, 1])
    world = P @ T_wm[:3, :3].T + T_wm[:3, 3]  # the level plane at the rover, in the world
    g = build_grid_map(world, T_map_from_points=invert(T_wm))
    sl = interior(g)
    assert np.all(g.state[sl] == TRAVERSABLE)
    assert np.nanmax(g.slope_rad[sl]) < 1e-6


def test_range_sigma_leaves_out_noisy_points() -> None:
    P = plane_cloud()
    sig = np.full(len(P), 0.01)
    bad = P[:, 0] > 2.0
    P[bad, 2] += np.random.default_rng(1).normal(0.0, 0.5, bad.sum())  # wild ranges ...
    sig[bad] = 1.0  # ... that the stereo said were poor
    g = build_grid_map(P, range_sigma_m=sig)
    x, _ = g.centres()
    assert np.all(g.state[x > 2.6] == UNKNOWN)
    assert g.n_points == int((~bad).sum())


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError, match=r"points: expected an \(N, 3\)"):
        build_grid_map(np.zeros((10, 2)))
    with pytest.raises(ShapeError, match="range_sigma_m: expected shape"):
        build_grid_map(np.zeros((10, 3)), range_sigma_m=np.zeros(3))
    with pytest.raises(ShapeError, match="T_map_from_points"):
        build_grid_map(np.zeros((10, 3)), T_map_from_points=np.eye(3))
    with pytest.raises(ValueError, match=r"GridParams\.max_step_m"):
        GridParams(max_step_m=0.0)
    with pytest.raises(ValueError, match=r"GridParams\.footprint_radius_m"):
        GridParams(footprint_radius_m=0.01)
    with pytest.raises(ShapeError, match="T_world_from_rover"):
        map_frame(np.eye(3))


def test_empty_cloud_is_all_unknown() -> None:
    g = build_grid_map(np.full((5, 3), np.nan))
    assert g.n_unknown == g.state.size
    assert g.n_points == 0


def test_cell_of_outside_and_nan() -> None:
    g = build_grid_map(plane_cloud(2000))
    ij, inside = g.cell_of(np.array([[0.05, 0.05], [10.0, 0.0], [np.nan, 0.0]]))
    assert inside.tolist() == [True, False, False]
    x, y = g.centres()
    assert x[ij[0, 0]] == pytest.approx(0.05) and y[ij[0, 1]] == pytest.approx(0.05)
