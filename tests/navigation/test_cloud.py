"""The stop's cloud from a simulated traverse's body stereo against the simulator's terrain."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.datasets import Traverse
from rovertrack.errors import DatasetError
from rovertrack.geometry import apply, invert
from rovertrack.navigation import build_grid_map, map_frame
from rovertrack.navigation.cloud import stereo_cloud, stop_pairs, true_cloud
from rovertrack.sim.config import SimConfig
from rovertrack.sim.scene import Scene


def _haz_stop(tr: Traverse) -> int:
    return next(c.stop for c in tr.captures if c.camera.startswith("hazcam_front"))


def test_stop_pairs(nav_traverse: Traverse) -> None:
    tr = nav_traverse
    assert [n for n, _, _ in stop_pairs(tr, 0)] == ["mast"]
    names = [n for n, _, _ in stop_pairs(tr, _haz_stop(tr))]
    assert names[0] == "hazcam_front"  # body pairs first
    with pytest.raises(DatasetError, match="no stereo pair 'nope'"):
        stop_pairs(tr, 0, ("nope",))


def test_no_pair_is_a_value(nav_traverse: Traverse) -> None:
    c = stereo_cloud(nav_traverse, 0, pairs=("hazcam_front",))
    assert not c.ok and c.reason == "no_stereo_pair" and len(c.points_rover) == 0
    with pytest.raises(DatasetError, match="no capture at stop 99"):
        stereo_cloud(nav_traverse, 99)


def test_body_stereo_map_matches_the_simulated_terrain(
    nav_traverse: Traverse, nav_config: SimConfig
) -> None:
    """Cell heights of the hazcam stereo map against the simulator's surface (ground and rocks,
    cast straight down at each cell centre), with the true pose: a few cm at most near the rover."""
    tr = nav_traverse
    stop = _haz_stop(tr)
    cloud = stereo_cloud(tr, stop, pairs=("hazcam_front",))
    assert cloud.ok and cloud.pairs == ("hazcam_front",)
    assert np.all(cloud.range_sigma_m > 0)
    T_true = cloud.T_world_from_rover_true
    assert T_true is not None
    T_wm = map_frame(T_true)
    g = build_grid_map(
        cloud.points_rover,
        T_map_from_points=invert(T_wm) @ T_true,
        range_sigma_m=cloud.range_sigma_m,
    )
    x, y = g.centres()
    X, Y = np.meshgrid(x, y, indexing="ij")
    near = np.isfinite(g.height_m) & (np.hypot(X, Y) < 2.0) & (g.count >= 10)
    assert near.sum() > 100
    cells_map = np.stack([X[near], Y[near], np.zeros(near.sum())], -1)
    top = apply(T_wm, cells_map)
    top[:, 2] -= 5.0  # 5 m above, cast down
    scene = Scene(nav_config)
    down, _, _ = scene.renderer.cast(top, np.tile([0.0, 0.0, 1.0], (len(top), 1)))
    z_true = top[:, 2] + down
    h_true = -(z_true - T_wm[2, 3])  # height above the map origin, metres up
    err = g.height_m[near] - h_true
    assert np.median(np.abs(err)) < 0.02  # m
    assert np.percentile(np.abs(err), 90) < 0.05  # m


def test_true_cloud_from_range_maps(nav_traverse: Traverse) -> None:
    tr = nav_traverse
    stop = _haz_stop(tr)
    tc = true_cloud(tr, stop, pairs=("hazcam_front",))
    sc = stereo_cloud(tr, stop, pairs=("hazcam_front",))
    assert tc.ok and tc.pairs == ("hazcam_front",)
    T = tc.T_world_from_rover_true
    assert T is not None
    T_m = invert(map_frame(T)) @ T
    gt = build_grid_map(tc.points_rover, T_map_from_points=T_m)
    gs = build_grid_map(sc.points_rover, T_map_from_points=T_m, range_sigma_m=sc.range_sigma_m)
    both = np.isfinite(gt.height_m) & np.isfinite(gs.height_m)
    assert np.median(np.abs(gt.height_m[both] - gs.height_m[both])) < 0.02
    with pytest.raises(ValueError, match="step_px"):
        true_cloud(tr, stop, step_px=0)
