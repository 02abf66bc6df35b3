"""Tests of rovertrack.calib.cahv."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.errors import CalibrationError, ShapeError


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def make_cam(rng: np.random.Generator, *, skew: float = 0.0) -> CAHV:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(size=3)
    f = rng.uniform(400, 1500)
    K = np.array(
        [
            [f * rng.uniform(0.98, 1.02), skew, rng.uniform(480, 540)],
            [0.0, f, rng.uniform(480, 540)],
            [0.0, 0.0, 1.0],
        ]
    )
    return CAHV.from_intrinsics(K, T, width=1024, height=1024, frame="rover")


def test_project_matches_projection_matrix() -> None:
    rng = np.random.default_rng(0)
    cam = make_cam(rng, skew=0.7)
    K, T = cam.intrinsics()
    pts_cam = np.column_stack(
        [rng.uniform(-2, 2, 100), rng.uniform(-2, 2, 100), rng.uniform(1, 30, 100)]
    )
    pts = pts_cam @ T[:3, :3].T + T[:3, 3]
    uvw = pts_cam @ K.T
    expected = uvw[:, :2] / uvw[:, 2:]
    np.testing.assert_allclose(cam.project(pts), expected, atol=1e-9)


def test_intrinsics_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        cam = make_cam(rng, skew=rng.uniform(-2, 2))
        K, T = cam.intrinsics()
        again = CAHV.from_intrinsics(K, T, width=cam.width, height=cam.height)
        for name in "cahv":
            np.testing.assert_allclose(getattr(again, name), getattr(cam, name), atol=1e-9)


def test_round_trip_over_image() -> None:
    rng = np.random.default_rng(2)
    cam = make_cam(rng)
    px = np.vstack([cam.pixel_grid(step=16.0), [[-0.5, -0.5], [1023.5, 1023.5]]])
    origins, dirs = cam.unproject(px)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    for s in (0.5, 5.0, 50.0):
        back = cam.project(origins + s * dirs)
        assert np.max(np.abs(back - px)) < 1e-6  # px


def test_behind_camera_is_nan() -> None:
    cam = make_cam(np.random.default_rng(3))
    _K, T = cam.intrinsics()
    behind = T[:3, 3] - 2.0 * T[:3, 2]
    on_plane = T[:3, 3] + T[:3, 0]
    uv = cam.project([behind, on_plane])
    assert np.isnan(uv).all()
    uv, jac = cam.project_jacobian([behind])
    assert np.isnan(uv).all() and np.isnan(jac).all()


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(4)
    cam = make_cam(rng, skew=0.3)
    _K, T = cam.intrinsics()
    pts_cam = np.column_stack(
        [rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50), rng.uniform(1, 20, 50)]
    )
    pts = pts_cam @ T[:3, :3].T + T[:3, 3]
    _, jac = cam.project_jacobian(pts)
    h = 1e-6
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        num = (cam.project(pts + dp) - cam.project(pts - dp)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, k], num, rtol=1e-6, atol=1e-4)


def test_transformed_is_consistent() -> None:
    rng = np.random.default_rng(5)
    cam = make_cam(rng)
    T_new_from_old = np.eye(4)
    T_new_from_old[:3, :3] = random_rotation(rng)
    T_new_from_old[:3, 3] = rng.normal(size=3)
    moved = cam.transformed(T_new_from_old, frame="world")
    assert moved.frame == "world"
    _K, T = cam.intrinsics()
    pts = (
        T[:3, 3]
        + np.column_stack([rng.uniform(-1, 1, 30), rng.uniform(-1, 1, 30), np.full(30, 0.0)])
        + 5.0 * T[:3, 2]
    )
    pts_new = pts @ T_new_from_old[:3, :3].T + T_new_from_old[:3, 3]
    np.testing.assert_allclose(moved.project(pts_new), cam.project(pts), atol=1e-8)


def test_leading_dimensions_are_kept() -> None:
    cam = make_cam(np.random.default_rng(6))
    _K, T = cam.intrinsics()
    pts = np.broadcast_to(T[:3, 3] + 3 * T[:3, 2], (4, 5, 3))
    assert cam.project(pts).shape == (4, 5, 2)
    _uv, jac = cam.project_jacobian(pts)
    assert jac.shape == (4, 5, 2, 3)
    o, d = cam.unproject(np.zeros((7, 2)))
    assert o.shape == d.shape == (7, 3)


def test_field_of_view() -> None:
    f = 1024 / 2 / np.tan(np.radians(22.5))
    K = np.array([[f, 0, 511.5], [0, f, 511.5], [0, 0, 1]])
    cam = CAHV.from_intrinsics(K, np.eye(4), width=1024, height=1024)
    h, v = cam.field_of_view()
    assert h == pytest.approx(np.radians(45.0), abs=1e-9)
    assert v == pytest.approx(np.radians(45.0), abs=1e-9)


def test_linearized_new_size_keeps_focal_and_recentres() -> None:
    cam = make_cam(np.random.default_rng(7))
    assert cam.linearized() is cam
    big = cam.linearized(width=1224, height=1124)
    assert big.image_size == (1224, 1124)
    assert big.hs == pytest.approx(cam.hs)
    assert big.hc == pytest.approx(cam.hc + 100.0)
    assert big.vc == pytest.approx(cam.vc + 50.0)


@pytest.mark.parametrize(
    ("a", "h", "v", "key"),
    [
        ([0, 0, 1], [0, 0, 500], [0, 500, 500], "H"),
        ([0, 0, 1], [500, 0, 500], [0, 0, 3], "V"),
        ([0, 0, 0], [500, 0, 500], [0, 500, 500], "A"),
        ([0, 0, 1], [500, 0, 500], [700, 0, 500], "V"),
    ],
)
def test_degenerate_models_are_rejected(
    a: list[float], h: list[float], v: list[float], key: str
) -> None:
    with pytest.raises(CalibrationError, match=f"^{key}:"):
        CAHV([0, 0, 0], a, h, v, width=10, height=10)


def test_bad_values_are_rejected() -> None:
    with pytest.raises(CalibrationError, match="C: expected 3 numbers, got 2"):
        CAHV([0, 0], [0, 0, 1], [500, 0, 0], [0, 500, 0], width=10, height=10)
    with pytest.raises(CalibrationError, match="A: expected finite"):
        CAHV([0, 0, 0], [0, np.nan, 1], [500, 0, 0], [0, 500, 0], width=10, height=10)
    with pytest.raises(CalibrationError, match="image size"):
        CAHV([0, 0, 0], [0, 0, 1], [500, 0, 0], [0, 500, 0], width=0, height=10)
    with pytest.raises(CalibrationError, match="left-handed"):
        CAHV([0, 0, 0], [0, 0, 1], [-500, 0, 0], [0, 500, 0], width=10, height=10).intrinsics()


def test_bad_shapes_name_the_shape() -> None:
    cam = make_cam(np.random.default_rng(8))
    with pytest.raises(ShapeError, match=r"points: expected shape \(\.\.\., 3\), got \(5, 2\)"):
        cam.project(np.zeros((5, 2)))
    with pytest.raises(ShapeError, match=r"pixels: expected shape \(\.\.\., 2\), got \(3,\)"):
        cam.unproject(np.zeros(3))
    with pytest.raises(ShapeError, match=r"T_new_from_old: expected shape \(4, 4\)"):
        cam.transformed(np.eye(3))


def test_vectors_are_read_only() -> None:
    cam = make_cam(np.random.default_rng(9))
    with pytest.raises(ValueError, match="read-only"):
        cam.c[0] = 1.0
