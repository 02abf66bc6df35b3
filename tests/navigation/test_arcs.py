"""Tests of the arc choice: the straight arc on flat ground, around a box, no safe arc."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.navigation import ArcParams, arc_poses, build_grid_map, choose_arc, fit_arc
from rovertrack.navigation.arcs import goal_distance
from tests.navigation.test_grid import plane_cloud


def box_cloud(x0: float, x1: float, half_width: float, height: float = 0.3) -> np.ndarray:
    P = plane_cloud()
    box = (P[:, 0] > x0) & (P[:, 0] < x1) & (np.abs(P[:, 1]) < half_width)
    P[box, 2] -= height
    return P


def test_flat_plane_straight_arc_wins_towards_a_goal_ahead() -> None:
    c = choose_arc(build_grid_map(plane_cloud()), [3.5, 0.0])
    assert c.ok and c.reason == ""
    assert c.curvature == 0.0
    assert c.length_m == 1.5
    assert not np.any(c.refused != "")
    assert c.index >= 0 and c.total_cost[c.index] == np.min(c.total_cost)


def test_goal_to_the_right_turns_right() -> None:
    c = choose_arc(build_grid_map(plane_cloud()), [1.0, 1.5])
    assert c.ok and c.curvature > 0.3


def test_box_in_front_is_refused_and_the_arc_goes_around() -> None:
    p = ArcParams()
    g = build_grid_map(box_cloud(1.6, 2.2, 0.3))
    c = choose_arc(g, [4.0, 0.0], params=p)
    assert c.ok
    straight_long = (c.curvatures == 0.0) & (c.lengths_m == 1.5)
    assert c.refused[straight_long][0] == "obstacle"
    assert c.curvature != 0.0 and c.length_m == 1.5
    # The chosen arc keeps the rover's footprint off the box.
    t = np.linspace(0.0, c.length_m, 100)
    xy = arc_poses(c.curvature, t)[:, :2]
    dx = np.maximum(np.maximum(1.6 - xy[:, 0], xy[:, 0] - 2.2), 0.0)
    dy = np.maximum(np.abs(xy[:, 1]) - 0.3, 0.0)
    assert np.min(np.hypot(dx, dy)) > g.params.footprint_radius_m
    # Every refused arc really sweeps the footprint over the box (or its grown cells).
    for k, L in zip(
        c.curvatures[c.refused == "obstacle"], c.lengths_m[c.refused == "obstacle"], strict=True
    ):
        q = arc_poses(k, np.linspace(0.0, L, 100))[:, :2]
        ex = np.maximum(np.maximum(1.6 - q[:, 0], q[:, 0] - 2.2), 0.0)
        ey = np.maximum(np.abs(q[:, 1]) - 0.3, 0.0)
        assert np.min(np.hypot(ex, ey)) < g.params.footprint_radius_m + 2 * g.params.cell_m


def test_wall_across_gives_no_safe_arc_with_a_reason() -> None:
    g = build_grid_map(box_cloud(0.7, 1.2, 3.0))
    c = choose_arc(g, [3.5, 0.0])
    assert c.status == "no_safe_arc" and not c.ok
    assert c.reason.startswith("no_safe_arc:obstacle=")
    assert math.isnan(c.curvature) and c.index == -1
    assert np.all(np.isinf(c.total_cost))
    d = c.to_dict()
    assert d["curvature"] is None and len(d["candidates"]) == len(c.curvatures)


def test_unknown_ahead_is_refused_or_costs_more() -> None:
    P = plane_cloud()
    P = P[~((P[:, 0] > 0.6) & (P[:, 1] > -0.5) & (P[:, 1] < 0.5))]  # nothing seen straight ahead
    c = choose_arc(build_grid_map(P), [3.5, 0.0])
    seen = choose_arc(build_grid_map(plane_cloud()), [3.5, 0.0])
    straight = (c.curvatures == 0.0) & (c.lengths_m == 1.5)
    assert c.refused[straight][0] == "unknown"  # mostly unseen
    assert c.ok and (c.curvature != 0.0 or c.length_m < 1.5)
    shorter = (c.curvatures == 0.0) & (c.lengths_m == 1.0)  # partly unseen: costs more
    assert c.refused[shorter][0] == ""
    assert c.local_cost[shorter][0] > seen.local_cost[shorter][0] + 0.1


def test_goal_reached() -> None:
    c = choose_arc(build_grid_map(plane_cloud()), [0.1, 0.1])
    assert c.status == "at_goal" and c.reason.startswith("goal_within_")


def test_goal_distance_goes_around_a_wall() -> None:
    g = build_grid_map(box_cloud(1.6, 2.2, 1.2))
    d, _ = goal_distance(g, [3.0, 0.0])
    ij, _ = g.cell_of(np.array([1.0, 0.0]))
    assert d[ij[0], ij[1]] > 2.5  # around the wall, not the 2 m straight line
    assert np.isinf(d[g.state == 2]).all()


def test_arc_poses_and_fit_arc_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        k, L = rng.uniform(-1.5, 1.5), rng.uniform(0.2, 1.5)
        x, y, _ = arc_poses(k, L)
        k2, L2 = fit_arc(float(x), float(y))
        assert k2 == pytest.approx(k, abs=1e-9) and pytest.approx(L, abs=1e-9) == L2
    assert fit_arc(1.0, 0.0) == (0.0, 1.0)


def test_bad_inputs() -> None:
    g = build_grid_map(plane_cloud(1000))
    with pytest.raises(ShapeError, match="goal_xy"):
        choose_arc(g, [1.0, np.nan])
    with pytest.raises(ValueError, match=r"ArcParams\.lengths_m"):
        ArcParams(lengths_m=(0.0,))
    with pytest.raises(ValueError, match=r"ArcParams\.curvatures"):
        ArcParams(curvatures=())
