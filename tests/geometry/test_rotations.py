"""Tests of rovertrack.geometry.rotations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rovertrack.errors import ShapeError
from rovertrack.geometry.rotations import (
    R_about_axis,
    R_from_q_wxyz,
    R_from_rotvec,
    R_from_rpy,
    check_rotation,
    is_rotation_matrix,
    nearest_rotation,
    q_wxyz_canonical,
    q_wxyz_conjugate,
    q_wxyz_from_q_xyzw,
    q_wxyz_from_R,
    q_wxyz_multiply,
    q_xyzw_from_q_wxyz,
    rotation_angle,
    rotvec_from_R,
    rpy_from_R,
    skew,
)


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_axis(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def same_rotation_q(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """|<q1, q2>| per row: 1 when both describe the same rotation."""
    return np.abs(np.sum(q1 * q2, axis=-1))


unit_quaternions = st.lists(
    st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False), min_size=4, max_size=4
).filter(lambda v: float(np.linalg.norm(v)) > 1e-3)


# --------------------------------------------------------------------------- quaternions
def test_q_from_R_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    q = random_q(rng, 200)
    R = R_from_q_wxyz(q)
    ref = Rotation.from_quat(q_xyzw_from_q_wxyz(q)).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-14)


def test_quaternion_round_trip_and_sign() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = random_q(rng, 50)
        R = R_from_q_wxyz(q)
        q2 = q_wxyz_from_R(R)
        assert np.all(q2[:, 0] >= 0)
        np.testing.assert_allclose(np.linalg.norm(q2, axis=1), 1.0, atol=1e-15)
        np.testing.assert_allclose(q2, q_wxyz_canonical(q), atol=1e-14)
        np.testing.assert_allclose(R_from_q_wxyz(q2), R, atol=1e-14)


def test_q_from_R_near_and_at_pi() -> None:
    # Every branch of Shepperd's method: half turns about random and coordinate axes.
    rng = np.random.default_rng(2)
    axes = np.vstack([np.eye(3), random_axis(rng, 30)])
    for angle in (np.pi, np.pi - 1e-12, np.pi - 1e-6, 1e-12, 0.0):
        R = R_about_axis(axes, np.full(len(axes), angle))
        q = q_wxyz_from_R(R)
        np.testing.assert_allclose(R_from_q_wxyz(q), R, atol=1e-14)
        np.testing.assert_allclose(q[:, 0], np.cos(angle / 2), atol=1e-14)
        assert np.all(q[:, 0] >= 0)


def test_canonical_sign_tie_at_w_zero() -> None:
    q = q_wxyz_canonical([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -2.0, 1.0], [-1.0, 0, 0, 0]])
    assert q.tolist() == [
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 2.0 / np.sqrt(5), -1.0 / np.sqrt(5)],
        [1.0, 0.0, 0.0, 0.0],
    ]


def test_q_from_R_of_slightly_noisy_matrix_is_unit() -> None:
    rng = np.random.default_rng(3)
    R = R_from_q_wxyz(random_q(rng, 10)) + rng.uniform(-2e-7, 2e-7, size=(10, 3, 3))
    q = q_wxyz_from_R(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(R_from_q_wxyz(q), R, atol=1e-6)


def test_known_quaternion() -> None:
    s = np.sqrt(0.5)
    R = R_from_q_wxyz([s, 0.0, 0.0, s])  # +90 deg about z: x -> y
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # not normalised: scaled the same rotation
    np.testing.assert_allclose(R_from_q_wxyz([2 * s, 0.0, 0.0, 2 * s]), R, atol=1e-15)


def test_xyzw_order_conversion() -> None:
    q_wxyz = np.array([0.1, 0.2, 0.3, 0.4])
    assert q_xyzw_from_q_wxyz(q_wxyz).tolist() == [0.2, 0.3, 0.4, 0.1]
    assert q_wxyz_from_q_xyzw([0.2, 0.3, 0.4, 0.1]).tolist() == q_wxyz.tolist()
    rng = np.random.default_rng(4)
    q = random_q(rng, 7).reshape(7, 1, 4)
    np.testing.assert_array_equal(q_wxyz_from_q_xyzw(q_xyzw_from_q_wxyz(q)), q)


def test_multiply_and_conjugate() -> None:
    rng = np.random.default_rng(5)
    q1, q2 = random_q(rng, 40), random_q(rng, 40)
    np.testing.assert_allclose(
        R_from_q_wxyz(q_wxyz_multiply(q1, q2)),
        R_from_q_wxyz(q1) @ R_from_q_wxyz(q2),
        atol=1e-14,
    )
    ident = q_wxyz_multiply(q1, q_wxyz_conjugate(q1))
    np.testing.assert_allclose(ident, np.tile([1.0, 0, 0, 0], (40, 1)), atol=1e-15)


def test_vectorised_over_leading_dims() -> None:
    rng = np.random.default_rng(6)
    q = random_q(rng, 12).reshape(2, 3, 2, 4)
    R = R_from_q_wxyz(q)
    assert R.shape == (2, 3, 2, 3, 3)
    np.testing.assert_allclose(R[1, 2, 0], R_from_q_wxyz(q[1, 2, 0]), atol=0)
    assert q_wxyz_from_R(R).shape == (2, 3, 2, 4)
    assert rotvec_from_R(R).shape == (2, 3, 2, 3)
    assert rotation_angle(R).shape == (2, 3, 2)
    assert rpy_from_R(R).shape == (2, 3, 2, 3)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions)
def test_hypothesis_quaternion_round_trip(v: list[float]) -> None:
    q = np.asarray(v) / np.linalg.norm(v)
    R = R_from_q_wxyz(q)
    assert is_rotation_matrix(R, atol=1e-12)
    q2 = q_wxyz_from_R(R)
    assert same_rotation_q(q, q2) == pytest.approx(1.0, abs=1e-12)
    assert q2[0] >= 0
    np.testing.assert_allclose(R_from_rotvec(rotvec_from_R(R)), R, atol=1e-12)


def test_quaternion_bad_input() -> None:
    with pytest.raises(ShapeError, match=r"q_wxyz: expected shape \(\.\.\., 4\), got \(3,\)"):
        R_from_q_wxyz([1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="q_wxyz: zero quaternion at index \\(1,\\)"):
        R_from_q_wxyz([[1.0, 0, 0, 0], [0.0, 0, 0, 0]])
    with pytest.raises(ShapeError, match="q_wxyz: contains non-finite"):
        R_from_q_wxyz([np.nan, 0, 0, 0])
    with pytest.raises(ShapeError, match="q_wxyz: expected a numeric array"):
        R_from_q_wxyz("abcd")
    with pytest.raises(ShapeError, match="q_xyzw"):
        q_wxyz_from_q_xyzw([1.0, 2.0])


# --------------------------------------------------------------------------- axis-angle
def test_rotvec_matches_scipy_and_round_trips() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        angle = rng.uniform(0, np.pi, 50)
        r = random_axis(rng, 50) * angle[:, None]
        R = R_from_rotvec(r)
        np.testing.assert_allclose(R, Rotation.from_rotvec(r).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(rotvec_from_R(R), r, atol=1e-12)


def test_rotvec_near_zero() -> None:
    rng = np.random.default_rng(8)
    axes = random_axis(rng, 20)
    for angle in (0.0, 1e-15, 1e-10, 1e-7, 1e-6, 2e-6, 1e-4):
        r = axes * angle
        R = R_from_rotvec(r)
        K = skew(r)
        expected = np.eye(3) + K + K @ K / 2 - K @ K @ K / 6  # series, exact to angle^4
        np.testing.assert_allclose(R, expected, atol=1e-16 + angle**4)
        back = rotvec_from_R(R)
        # relative accuracy of the recovered vector, not just absolute
        np.testing.assert_allclose(back, r, atol=1e-15 * max(angle, 1e-15) + 1e-20, rtol=1e-9)


def test_rotvec_near_and_at_pi() -> None:
    rng = np.random.default_rng(9)
    axes = np.vstack([np.eye(3), random_axis(rng, 30)])
    for eps in (1e-4, 1e-7, 1e-9, 1e-12):
        r = axes * (np.pi - eps)
        back = rotvec_from_R(R_from_rotvec(r))
        np.testing.assert_allclose(back, r, atol=1e-9)
    # exactly pi: +r and -r are the same rotation; the matrices must agree
    r = axes * np.pi
    R = R_from_rotvec(r)
    back = rotvec_from_R(R)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.pi, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(back * r, axis=1)), np.pi**2, atol=1e-9)
    np.testing.assert_allclose(R_from_rotvec(back), R, atol=1e-14)


def test_rotvec_beyond_pi_wraps() -> None:
    rng = np.random.default_rng(10)
    axes = random_axis(rng, 10)
    r = axes * 5.0  # rad, more than pi
    back = rotvec_from_R(R_from_rotvec(r))
    np.testing.assert_allclose(back, -axes * (2 * np.pi - 5.0), atol=1e-12)


def test_rotation_angle_accurate_at_small_angles() -> None:
    rng = np.random.default_rng(11)
    axes = random_axis(rng, 10)
    for angle in (1e-10, 1e-5, 0.3, 3.0, np.pi):
        R = R_from_rotvec(axes * angle)
        np.testing.assert_allclose(rotation_angle(R), angle, rtol=1e-9, atol=1e-15)


def test_R_about_axis() -> None:
    R = R_about_axis([0.0, 0.0, 2.0], np.pi / 2)  # axis need not be unit
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # one axis, many angles; and the axis itself stays put
    angles = np.linspace(-3, 3, 7)
    a = np.array([1.0, -2.0, 0.5])
    Rs = R_about_axis(a, angles)
    assert Rs.shape == (7, 3, 3)
    np.testing.assert_allclose(Rs @ a, np.tile(a, (7, 1)), atol=1e-14)
    np.testing.assert_allclose(rotation_angle(Rs), np.abs(angles), atol=1e-14)
    with pytest.raises(ShapeError, match="axis: zero vector"):
        R_about_axis([0.0, 0.0, 0.0], 1.0)
    with pytest.raises(ShapeError, match=r"axis: expected shape \(\.\.\., 3\), got \(2,\)"):
        R_about_axis([0.0, 1.0], 1.0)


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(12)
    v, w = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    np.testing.assert_allclose((skew(v) @ w[..., None])[..., 0], np.cross(v, w), atol=1e-14)


# --------------------------------------------------------------------------- rpy
def test_rpy_known_and_round_trip() -> None:
    np.testing.assert_allclose(R_from_rpy([0.0, 0.0, 0.3]), R_about_axis([0, 0, 1], 0.3))
    np.testing.assert_allclose(R_from_rpy([0.3, 0.0, 0.0]), R_about_axis([1, 0, 0], 0.3))
    rng = np.random.default_rng(13)
    rpy = np.column_stack(
        [rng.uniform(-3, 3, 100), rng.uniform(-1.5, 1.5, 100), rng.uniform(-3, 3, 100)]
    )
    R = R_from_rpy(rpy)
    ref = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    np.testing.assert_allclose(R, ref, atol=1e-14)
    np.testing.assert_allclose(rpy_from_R(R), rpy, atol=1e-12)


def test_rpy_gimbal_lock() -> None:
    for pitch in (np.pi / 2, -np.pi / 2):
        R = R_from_rpy([0.4, pitch, -0.7])
        rpy = rpy_from_R(R)
        assert rpy[0] == 0.0
        np.testing.assert_allclose(R_from_rpy(rpy), R, atol=1e-12)


# --------------------------------------------------------------------------- checks
def test_is_rotation_matrix() -> None:
    rng = np.random.default_rng(14)
    R = R_from_q_wxyz(random_q(rng, 5))
    assert is_rotation_matrix(R)
    assert is_rotation_matrix(R[0])
    assert not is_rotation_matrix(np.diag([1.0, 1.0, -1.0]))
    assert not is_rotation_matrix(1.01 * R[0])
    assert not is_rotation_matrix(np.eye(4))
    assert not is_rotation_matrix(np.full((3, 3), np.nan))
    assert not is_rotation_matrix("eye")


def test_check_rotation_messages() -> None:
    with pytest.raises(ShapeError, match=r"R_a_from_b: expected shape \(3, 3\), got \(3, 4\)"):
        check_rotation(np.zeros((3, 4)), "R_a_from_b")
    with pytest.raises(ShapeError, match=r"R: expected shape \(\.\.\., 3, 3\), got \(3,\)"):
        check_rotation(np.zeros(3), batch=True)
    with pytest.raises(ShapeError, match="R_a_from_b: determinant -1, a reflection"):
        check_rotation(np.diag([1.0, -1.0, 1.0]), "R_a_from_b")
    with pytest.raises(ShapeError, match=r"R: not orthonormal: max \|R R\^T - I\| = 0\.21"):
        check_rotation(1.1 * np.eye(3))
    with pytest.raises(ShapeError, match="R: contains non-finite"):
        check_rotation(np.full((3, 3), np.inf))
    stack = np.tile(np.eye(3), (2, 3, 1, 1))
    stack[1, 2, 0, 0] = 2.0
    with pytest.raises(ShapeError, match=r"not orthonormal at index \(1, 2\)"):
        check_rotation(stack, batch=True)
    with pytest.raises(ShapeError, match=r"expected shape \(3, 3\), got \(2, 3, 3, 3\)"):
        check_rotation(stack)
    # accepts a matrix printed with 7 digits, returns float64
    R = np.round(R_about_axis([1.0, 2.0, 3.0], 0.7), 7)
    assert check_rotation(R).dtype == np.float64
    with pytest.raises(ShapeError, match="not orthonormal"):
        check_rotation(R, atol=1e-12)


def test_nearest_rotation() -> None:
    rng = np.random.default_rng(15)
    R = R_from_q_wxyz(random_q(rng, 10))
    noisy = R + rng.normal(scale=1e-4, size=R.shape)
    fixed = nearest_rotation(noisy)
    assert is_rotation_matrix(fixed, atol=1e-12)
    np.testing.assert_allclose(fixed, R, atol=1e-3)
    np.testing.assert_allclose(nearest_rotation(R), R, atol=1e-14)
    assert is_rotation_matrix(nearest_rotation(np.diag([1.0, 1.0, -1.0])), atol=1e-12)
