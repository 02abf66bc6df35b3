"""plan_stop and arc_end_pose: one stop's decision from arrays, in the world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.geometry import apply, make_T
from rovertrack.navigation.plan import arc_end_pose, goal_short_of, plan_stop
from tests.navigation.test_grid import plane_cloud


def _pose(yaw: float, xyz: list[float]) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return make_T(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), xyz)


def test_plan_stop_drives_towards_the_target_in_the_world() -> None:
    T = _pose(0.6, [2.0, -1.0, 0.3])
    target = apply(T, np.array([6.0, 2.0, 0.0]))  # ahead and to the right
    plan = plan_stop(plane_cloud(), T, target)
    assert plan.choice.ok and plan.choice.curvature > 0
    assert np.linalg.norm(plan.goal_xy - goal_short_of([6.0, 2.0], 1.0)) < 1e-9
    x, y, yaw = arc_end_pose(plan.T_world_from_map, plan.choice.curvature, plan.choice.length_m)
    end = np.array([x, y])
    start = T[:2, 3]
    # The arc's end is nearer the target than the start, by most of its length.
    gain = np.linalg.norm(target[:2] - start) - np.linalg.norm(target[:2] - end)
    assert gain > 0.8 * plan.choice.length_m
    assert abs(math.remainder(yaw - 0.6, 2 * math.pi)) == pytest.approx(
        abs(plan.choice.curvature * plan.choice.length_m), abs=1e-9
    )
    assert plan.map_ms > 0 and plan.arcs_ms > 0


def test_target_within_the_standoff_is_at_goal() -> None:
    plan = plan_stop(plane_cloud(), np.eye(4), [0.9, 0.1, 0.0], standoff_m=1.0)
    assert plan.choice.status == "at_goal"
    assert plan.goal_xy.tolist() == [0.0, 0.0]


def test_bad_inputs() -> None:
    P = plane_cloud(500)
    with pytest.raises(ShapeError, match="target_world"):
        plan_stop(P, np.eye(4), [1.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="standoff_m"):
        plan_stop(P, np.eye(4), [1.0, 0.0, 0.0], standoff_m=-1.0)
    with pytest.raises(ShapeError, match="T_world_from_rover"):
        plan_stop(P, np.eye(3), [1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="T_world_from_map"):
        arc_end_pose(np.eye(3), 0.0, 1.0)
