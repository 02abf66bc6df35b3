"""Tests of rovertrack.geometry.se3."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rovertrack.errors import ShapeError
from rovertrack.geometry.rotations import R_about_axis, R_from_q_wxyz, R_from_rotvec
from rovertrack.geometry.se3 import (
    T_from_q_wxyz_t,
    T_from_rotvec_t,
    T_from_Rt,
    T_to_q_wxyz_t,
    T_to_rotvec_t,
    apply,
    apply_rotation,
    check_T,
    compose,
    invert,
    make_T,
    relative_error,
    split_T,
)


def random_T(rng: np.random.Generator, *lead: int) -> np.ndarray:
    q = rng.normal(size=(*lead, 4))
    return make_T(R_from_q_wxyz(q), rng.uniform(-5, 5, size=(*lead, 3)))


finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def test_invert_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        T = random_T(rng)
        np.testing.assert_allclose(T @ invert(T), np.eye(4), atol=1e-13)
        np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-13)
        np.testing.assert_allclose(invert(T), np.linalg.inv(T), atol=1e-13)
        np.testing.assert_allclose(invert(invert(T)), T, atol=1e-13)


def test_invert_is_vectorised() -> None:
    rng = np.random.default_rng(1)
    T = random_T(rng, 4, 3)
    Ti = invert(T)
    assert Ti.shape == (4, 3, 4, 4)
    np.testing.assert_allclose(T @ Ti, np.broadcast_to(np.eye(4), T.shape), atol=1e-13)
    assert np.all(Ti[..., 3, :] == [0.0, 0.0, 0.0, 1.0])


def test_compose_order_and_associativity() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b, c = random_T(rng), random_T(rng), random_T(rng)
        np.testing.assert_allclose(compose(a, b), a @ b, atol=1e-13)
        np.testing.assert_allclose(compose(compose(a, b), c), compose(a, compose(b, c)), atol=1e-12)
        np.testing.assert_allclose(compose(a, b, c), a @ b @ c, atol=1e-12)
    # the inner names cancel: moving a point from c to a in two steps or one
    T_a_from_b, T_b_from_c = random_T(rng), random_T(rng)
    p_c = rng.normal(size=(10, 3))
    np.testing.assert_allclose(
        apply(compose(T_a_from_b, T_b_from_c), p_c),
        apply(T_a_from_b, apply(T_b_from_c, p_c)),
        atol=1e-12,
    )
    np.testing.assert_array_equal(compose(), np.eye(4))
    stack = random_T(rng, 5)
    assert compose(stack, a).shape == (5, 4, 4)
    np.testing.assert_allclose(compose(stack, a)[3], stack[3] @ a, atol=1e-13)


def test_compose_names_the_bad_argument() -> None:
    with pytest.raises(ShapeError, match=r"Ts\[1\]: expected shape \(\.\.\., 4, 4\), got \(3, 3\)"):
        compose(np.eye(4), np.eye(3))


def test_apply_matches_homogeneous_product() -> None:
    rng = np.random.default_rng(3)
    T = random_T(rng)
    p = rng.normal(size=(2, 50, 3))
    ph = np.concatenate([p, np.ones((2, 50, 1))], axis=-1)
    expected = (ph @ T.T)[..., :3]
    np.testing.assert_allclose(apply(T, p), expected, atol=1e-12)
    np.testing.assert_allclose(apply(T, p[0, 0]), expected[0, 0], atol=1e-12)
    # a stack of transforms, one point each
    Ts = random_T(rng, 50)
    out = apply(Ts, p[0])
    np.testing.assert_allclose(out[7], apply(Ts[7], p[0, 7]), atol=1e-12)
    # directions ignore the translation
    d = rng.normal(size=(50, 3))
    np.testing.assert_allclose(apply_rotation(T, d), d @ T[:3, :3].T, atol=1e-12)
    np.testing.assert_allclose(apply_rotation(Ts, d)[3], Ts[3, :3, :3] @ d[3], atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(apply_rotation(T, d), axis=1), np.linalg.norm(d, axis=1)
    )


def test_apply_bad_points() -> None:
    with pytest.raises(ShapeError, match=r"points: expected shape \(\.\.\., 3\), got \(4, 2\)"):
        apply(np.eye(4), np.zeros((4, 2)))
    with pytest.raises(ShapeError, match=r"directions: expected shape \(\.\.\., 3\), got \(4,\)"):
        apply_rotation(np.eye(4), np.zeros(4))


def test_make_and_split() -> None:
    rng = np.random.default_rng(4)
    R = R_from_q_wxyz(rng.normal(size=4))
    t = rng.normal(size=3)
    T = make_T(R, t)
    assert T.dtype == np.float64
    assert T.shape == (4, 4)
    R2, t2 = split_T(T)
    np.testing.assert_array_equal(R2, R)
    np.testing.assert_array_equal(t2, t)
    R2[0, 0] = 7.0  # a copy, not a view
    assert T[0, 0] == R[0, 0]
    assert T_from_Rt is make_T
    # one rotation, many translations
    Ts = make_T(R, rng.normal(size=(6, 3)))
    assert Ts.shape == (6, 4, 4)
    np.testing.assert_array_equal(Ts[:, :3, :3], np.broadcast_to(R, (6, 3, 3)))
    with pytest.raises(ShapeError, match=r"R: not orthonormal"):
        make_T(2 * np.eye(3), t)
    with pytest.raises(ShapeError, match=r"t: expected shape \(\.\.\., 3\), got \(2,\)"):
        make_T(R, [1.0, 2.0])


def test_quaternion_and_rotvec_round_trips() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        T = random_T(rng, 10)
        q, t = T_to_q_wxyz_t(T)
        assert np.all(q[:, 0] >= 0)
        np.testing.assert_allclose(T_from_q_wxyz_t(q, t), T, atol=1e-13)
        r, t = T_to_rotvec_t(T)
        assert np.all(np.linalg.norm(r, axis=1) <= np.pi + 1e-12)
        np.testing.assert_allclose(T_from_rotvec_t(r, t), T, atol=1e-13)
    T = T_from_rotvec_t([0.0, 0.0, np.pi / 2], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(apply(T, [1.0, 0.0, 0.0]), [1.0, 3.0, 3.0], atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6))
def test_hypothesis_invert_and_apply(v: list[float]) -> None:
    T = T_from_rotvec_t(v[:3], v[3:])
    p = np.array([[0.3, -1.2, 4.0], [10.0, 0.0, -2.0]])
    np.testing.assert_allclose(apply(invert(T), apply(T, p)), p, atol=1e-12)


def test_check_T_messages() -> None:
    with pytest.raises(
        ShapeError, match=r"^T_world_from_rover: expected shape \(4, 4\), got \(3, 4\)$"
    ):
        check_T(np.eye(4)[:3], "T_world_from_rover")
    with pytest.raises(ShapeError, match=r"expected shape \(4, 4\), got \(2, 4, 4\)"):
        check_T(np.tile(np.eye(4), (2, 1, 1)), "T_a_from_b")
    assert check_T(np.tile(np.eye(4), (2, 1, 1)), batch=True).shape == (2, 4, 4)
    bad = np.eye(4)
    bad[:3, :3] *= 1.5
    with pytest.raises(ShapeError, match="T_a_from_b: rotation part is not orthonormal"):
        check_T(bad, "T_a_from_b")
    bad = np.eye(4)
    bad[3] = [0.0, 0.0, 1.0, 1.0]
    with pytest.raises(ShapeError, match=r"T_a_from_b: bottom row is \[0\.0, 0\.0, 1\.0, 1\.0\]"):
        check_T(bad, "T_a_from_b")
    bad = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ShapeError, match="T_a_from_b: rotation part has determinant -1"):
        check_T(bad, "T_a_from_b")
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ShapeError, match="T_a_from_b: contains non-finite"):
        check_T(bad, "T_a_from_b")
    stack = np.tile(np.eye(4), (3, 1, 1))
    stack[2, 3, 0] = 0.5
    with pytest.raises(
        ShapeError, match=r"bottom row is \[0\.5, 0\.0, 0\.0, 1\.0\] at index \(2,\)"
    ):
        invert(stack)
    with pytest.raises(ShapeError, match="expected a numeric array"):
        check_T({"a": 1}, "T_a_from_b")  # type: ignore[arg-type]


def test_relative_error() -> None:
    rng = np.random.default_rng(6)
    T_true = random_T(rng, 20)
    axis = rng.normal(size=(20, 3))
    angle = rng.uniform(0, 0.5, 20)
    shift = rng.normal(size=(20, 3))
    # perturb in the body frame: rotation angle and distance are known exactly
    dT = make_T(R_about_axis(axis, angle), shift)
    T_est = compose(T_true, dT)
    a, d = relative_error(T_est, T_true)
    assert a.shape == (20,)
    np.testing.assert_allclose(a, angle, atol=1e-12)
    np.testing.assert_allclose(d, np.linalg.norm(shift, axis=1), atol=1e-12)
    a2, d2 = relative_error(T_true, T_est)  # symmetric
    np.testing.assert_allclose(a2, a, atol=1e-12)
    np.testing.assert_allclose(d2, d, atol=1e-12)
    a0, d0 = relative_error(T_true[0], T_true[0])
    assert a0.shape == ()
    assert float(a0) == pytest.approx(0.0, abs=1e-12)
    assert float(d0) == 0.0
    # tiny errors are resolved (no arccos of the trace)
    a1, _ = relative_error(compose(T_true[0], T_from_rotvec_t([1e-9, 0, 0], [0, 0, 0])), T_true[0])
    assert float(a1) == pytest.approx(1e-9, rel=1e-4)
    with pytest.raises(ShapeError, match="T_est"):
        relative_error(np.eye(3), np.eye(4))


def test_rotvec_t_near_pi() -> None:
    r = np.array([0.0, np.pi - 1e-10, 0.0])
    T = T_from_rotvec_t(r, [0.0, 0.0, 0.0])
    r2, _ = T_to_rotvec_t(T)
    np.testing.assert_allclose(r2, r, atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], R_from_rotvec(r), atol=0)
