"""The packaged arm: forward kinematics, Jacobians, IK, manipulability, bad URDFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rovertrack.errors import CalibrationError, ShapeError
from rovertrack.placement import default_arm, load_arm
from rovertrack.placement.arm import check_urdf

ARM = default_arm()


def _Ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _Rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _Rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_fk_matches_hand_computed_pose() -> None:
    q = np.array([0.3, -0.4, 0.9, -0.6, 0.5])
    # Chain of the URDF: az about z; 0.05 x; el about y; 0.40 x; elbow y; 0.40 x; wrist y;
    # 0.08 x; turret about x; tool 0.10 along z.
    R1 = _Rz(q[0])
    R2 = R1 @ _Ry(q[1])
    R3 = R2 @ _Ry(q[2])
    R4 = R3 @ _Ry(q[3])
    R5 = R4 @ _Rx(q[4])
    ex, ez = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    p = R1 @ (0.05 * ex) + R2 @ (0.40 * ex) + R3 @ (0.40 * ex) + R4 @ (0.08 * ex)
    p = p + R5 @ (0.10 * ez)
    T = ARM.fk(q)
    np.testing.assert_allclose(T[:3, 3], p, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], R5, atol=1e-12)
    np.testing.assert_allclose(ARM.fk(np.zeros(5))[:3, 3], [0.93, 0.0, 0.10], atol=1e-12)


def test_jacobian_against_finite_differences() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(0.7 * ARM.lower, 0.7 * ARM.upper)
        J = ARM.jacobian(q)
        Jt = ARM.task_jacobian(q)
        T0 = ARM.fk(q)
        h = 1e-6
        for k in range(5):
            dq = np.zeros(5)
            dq[k] = h
            Tp, Tm = ARM.fk(q + dq), ARM.fk(q - dq)
            np.testing.assert_allclose(J[:3, k], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-7)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # [omega]x
            omega = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose(J[3:, k], omega, atol=1e-6)
            da = (Tp[:3, 2] - Tm[:3, 2]) / (2 * h)
            np.testing.assert_allclose(Jt[3:, k], [T0[:3, 0] @ da, T0[:3, 1] @ da], atol=1e-6)


def test_ik_reaches_random_reachable_poses_within_limits() -> None:
    rng = np.random.default_rng(0)
    lo = ARM.lower + 0.15 * (ARM.upper - ARM.lower)
    hi = ARM.upper - 0.15 * (ARM.upper - ARM.lower)
    for _ in range(40):
        q_true = rng.uniform(lo, hi)
        T = ARM.fk(q_true)
        res = ARM.solve_ik(T[:3, 3], T[:3, 2])
        assert res.ok, (res, q_true)
        T_got = ARM.fk(res.q)
        assert np.linalg.norm(T_got[:3, 3] - T[:3, 3]) < 1e-4  # 0.1 mm
        assert np.degrees(np.arccos(np.clip(T_got[:3, 2] @ T[:3, 2], -1, 1))) < 0.01
        assert np.all(res.q >= ARM.lower) and np.all(res.q <= ARM.upper)


def test_unreachable_target_is_a_failure_value() -> None:
    res = ARM.solve_ik([3.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert not res.ok and res.reason == "out_of_reach"
    assert res.position_err_m > 1.0
    assert np.all(res.q >= ARM.lower) and np.all(res.q <= ARM.upper)
    with pytest.raises(ShapeError, match="approach"):
        ARM.solve_ik([0.5, 0, 0.3], [0, 0, 0])
    with pytest.raises(ShapeError, match="q: expected 5"):
        ARM.fk(np.zeros(4))


def test_manipulability_vanishes_for_a_straight_arm() -> None:
    assert ARM.manipulability(np.zeros(5)) < 1e-9
    assert ARM.manipulability([0.1, -0.3, 1e-4, 0.2, 0.1]) < 1e-3
    bent = ARM.manipulability([0.1, -0.8, 1.2, 0.3, 0.1])
    assert bent > 0.05
    # Yoshikawa's measure = product of the singular values of the task Jacobian.
    s = np.linalg.svd(ARM.task_jacobian([0.1, -0.8, 1.2, 0.3, 0.1]), compute_uv=False)
    assert bent == pytest.approx(float(np.prod(s)), rel=1e-9)


URDF = (Path(__file__).parents[2] / "rovertrack/placement/data/rocky8_arm.urdf").read_text()


def test_urdf_missing_joint_link_or_tool_frame_names_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text(URDF.replace('<child link="forearm"/>', '<child link="forarm"/>'))
    with pytest.raises(CalibrationError, match=r"bad\.urdf: joint 'elbow': child link 'forarm'"):
        load_arm(bad)
    cut = URDF.split('<joint name="elbow"')[0] + URDF.split("</joint>", 3)[3]
    bad.write_text(cut)
    with pytest.raises(CalibrationError, match=r"bad\.urdf: expected one root link.*forearm"):
        load_arm(bad)
    bad.write_text(URDF)
    with pytest.raises(CalibrationError, match=r"bad\.urdf: tool_frame 'probe' is not a link"):
        load_arm(bad, tool_frame="probe")
    with pytest.raises(CalibrationError, match=r"missing\.urdf"):
        load_arm(tmp_path / "missing.urdf")
    with pytest.raises(CalibrationError, match="not valid XML"):
        check_urdf("<robot", "x.urdf", tool_frame="tool")
    no_limit = URDF.replace('<limit lower="-1.5708" upper="1.0472"', "<limit")
    with pytest.raises(CalibrationError, match="joint 'elevation': a revolute joint needs"):
        check_urdf(no_limit, "x.urdf", tool_frame="tool")
    arm = load_arm(bad, tool_frame="turret")
    assert arm.n == 5 and "turret" in repr(arm)
