"""Base placement: the move puts the target in the dexterous region; failures are values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.placement import default_arm
from rovertrack.placement.base import (
    MoveLimits,
    PlacementParams,
    TraversabilityGrid,
    move_T,
    plan_base_placement,
)

ARM = default_arm()
T_RA = np.eye(4)
T_RA[:3, 3] = [0.40, 0.0, -0.45]  # the default rover's arm_base
UP = np.array([0.0, 0.0, -1.0])  # rover frame: z down
COV = np.diag([1e-4, 1e-4, 4e-4])


def _best_reachable_w(z: float) -> float:
    """The best manipulability over a fine scan of targets straight ahead of the arm."""
    best = 0.0
    for x in np.arange(0.65, 1.45, 0.01):
        p_b = np.array([x, 0.0, z]) - T_RA[:3, 3]
        r = ARM.solve_ik(p_b, -UP)
        if r.ok and ARM.joint_margin_rad(r.q) >= math.radians(5.0):
            best = max(best, ARM.manipulability(r.q))
    return best


def test_move_brings_a_far_target_into_the_dexterous_region() -> None:
    target = np.array([1.9, 0.25, 0.0])
    res = plan_base_placement(ARM, T_RA, target, UP, COV)
    assert res.ok, res.reason
    assert math.isnan(res.manipulability_here)  # 1.9 m: out of reach without moving
    # The commanded move puts the target where the arm is near its best (scan: ground level).
    assert res.manipulability > 0.97 * _best_reachable_w(0.0)
    # The moved target is the old one seen from the moved pose; the IK tool tip is on it.
    p_moved = np.linalg.solve(res.T_now_from_moved, np.append(target, 1.0))[:3]
    np.testing.assert_allclose(res.target_moved, p_moved, atol=1e-12)
    np.testing.assert_allclose(res.T_rover_from_tool[:3, 3], res.target_moved, atol=1e-4)
    np.testing.assert_allclose(res.T_rover_from_tool[:3, 2], -UP, atol=1e-4)
    lim = MoveLimits()
    assert -lim.max_backward_m <= res.move[0] <= lim.max_forward_m
    assert abs(res.move[1]) <= lim.max_lateral_m and abs(res.move[2]) <= lim.max_turn_rad
    assert res.joint_margin_rad >= math.radians(5.0)
    np.testing.assert_allclose(res.T_now_from_moved, move_T(*res.move))


def test_close_target_improves_on_deploying_here() -> None:
    res = plan_base_placement(ARM, T_RA, np.array([0.95, 0.0, 0.0]), UP, COV)
    assert res.ok and res.manipulability >= res.manipulability_here > 0
    assert res.to_dict()["status"] == "ok" and len(res.to_dict()["q"]) == 5


def test_predicted_error_grows_with_the_target_covariance() -> None:
    target = np.array([1.2, 0.1, -0.05])
    errs = [
        plan_base_placement(ARM, T_RA, target, UP, np.eye(3) * s**2).predicted_err_mm
        for s in (0.001, 0.005, 0.02)
    ]
    assert errs[0] < errs[1] < errs[2]
    # Model: tool error = rotated target error + move error + 2 mm arm noise (all 3-D RMS).
    assert errs[2] == pytest.approx(math.sqrt(3) * 20.0, rel=0.15)
    assert errs[0] >= 1e3 * math.sqrt(3 * 0.002**2)


def test_traversability_hook_is_respected() -> None:
    target = np.array([1.9, 0.0, 0.0])
    free = plan_base_placement(ARM, T_RA, target, UP, COV)
    assert free.ok and free.move[0] > 0.3
    # Nothing ahead of 0.2 m is traversable: the rover cannot get there.
    blocked = plan_base_placement(
        ARM, T_RA, target, UP, COV, traversable=lambda T: bool(T[0, 3] <= 0.2)
    )
    assert not blocked.ok and blocked.reason == "no_traversable_move"
    # A grid map: only lateral moves to the right allowed, forward as far as 0.6 m.
    cells = np.zeros((60, 40), dtype=bool)
    grid = TraversabilityGrid(cells, origin_m=(-1.0, -1.0), resolution_m=0.05)
    cells[:, :] = True
    res = plan_base_placement(ARM, T_RA, np.array([1.4, 0.0, 0.0]), UP, COV, traversable=grid)
    assert res.ok and grid(res.T_now_from_moved)
    cells[:] = False
    res = plan_base_placement(ARM, T_RA, np.array([1.4, 0.0, 0.0]), UP, COV, traversable=grid)
    assert res.reason == "no_traversable_move"
    with pytest.raises(ShapeError, match="bool"):
        TraversabilityGrid(np.zeros((3, 3)), origin_m=(0.0, 0.0), resolution_m=0.1)  # type: ignore[arg-type]


def test_failures_are_values_with_reasons() -> None:
    under = plan_base_placement(ARM, T_RA, np.array([0.3, 0.1, 0.0]), UP, COV)
    assert under.status == "failed" and under.reason == "target_under_rover"
    far = plan_base_placement(ARM, T_RA, np.array([4.0, 0.0, 0.0]), UP, COV)
    assert far.reason == "out_of_reach" and np.all(np.isnan(far.move))
    steep_normal = np.array([math.sin(math.radians(60)), 0.0, -math.cos(math.radians(60))])
    steep = plan_base_placement(ARM, T_RA, np.array([1.1, 0.0, 0.0]), steep_normal, COV)
    assert steep.reason == "surface_too_steep"
    assert steep.surface_tilt_rad == pytest.approx(math.radians(60))
    bad = plan_base_placement(ARM, T_RA, np.array([np.nan, 0, 0]), UP, COV)
    assert bad.reason == "bad_target"
    frozen = PlacementParams(limits=MoveLimits(0.0, 0.0, 0.0, 0.0))
    nomove = plan_base_placement(ARM, T_RA, np.array([1.9, 0.0, 0.0]), UP, COV, params=frozen)
    assert nomove.reason == "out_of_reach"
    with pytest.raises(ShapeError, match="cov_target"):
        plan_base_placement(ARM, T_RA, np.zeros(3), UP, np.eye(2))
