"""Tests of rovertrack.calib.stereo: rectification, remap tables, triangulation, disparity."""

from __future__ import annotations

import importlib
from functools import cache
from typing import Any

import cv2
import numpy as np
import pytest
import skimage.data

from rovertrack.calib.base import CameraModel
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.stereo import (
    RectifiedPair,
    depth_to_disparity,
    disparity_to_depth,
    disparity_to_points,
    disparity_to_range,
    rectify_pair,
    triangulate,
)
from rovertrack.errors import CalibrationError, ShapeError

SIZE = 1024
FRAME = "ROVER_NAV_FRAME"  # x forward, y right, z down


# --------------------------------------------------------------------------- camera pairs
def _optional(module: str, name: str) -> Any:
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        pytest.skip(f"{module}.{name} is not importable yet")


def _pose(centre: np.ndarray, yaw: float, pitch: float, roll: float) -> np.ndarray:
    """T_rover_from_cam: optical axis yawed right by ``yaw``, pitched down by ``pitch``."""
    z = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    xr = np.cos(roll) * x + np.sin(roll) * y
    yr = np.cross(z, xr)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = xr, yr, z, centre
    return T


def _linear_pair(
    seed: int, *, baseline: float, height: float, pitch_deg: float, fov_deg: float, toe_deg: float
) -> tuple[CAHV, CAHV, list[np.ndarray]]:
    """Two slightly different, slightly misaligned CAHV cameras (and their poses)."""
    rng = np.random.default_rng(seed)
    f0 = (SIZE / 2.0) / np.tan(np.radians(fov_deg) / 2.0)
    cams, poses = [], []
    for side in (-1.0, 1.0):
        jitter = np.radians(rng.normal(0.0, 0.3, 3))
        T = _pose(
            np.array([0.0, side * baseline / 2.0, -height]) + rng.normal(0.0, 0.002, 3),
            -side * np.radians(toe_deg) + jitter[0],
            np.radians(pitch_deg) + jitter[1],
            jitter[2],
        )
        f = f0 * (1.0 + rng.normal(0.0, 0.005))
        K = np.array(
            [
                [f, 0.0, (SIZE - 1) / 2.0 + rng.normal(0.0, 3.0)],
                [0.0, f * (1.0 + rng.normal(0.0, 0.001)), (SIZE - 1) / 2.0 + rng.normal(0.0, 3.0)],
                [0.0, 0.0, 1.0],
            ]
        )
        cams.append(CAHV.from_intrinsics(K, T, width=SIZE, height=SIZE, frame=FRAME))
        poses.append(T)
    return cams[0], cams[1], poses


def _mast_cahv() -> tuple[CameraModel, CameraModel]:
    left, right, _ = _linear_pair(
        1, baseline=0.2, height=1.5, pitch_deg=25.0, fov_deg=45.0, toe_deg=1.0
    )
    return left, right


def _mast_cahvor() -> tuple[CameraModel, CameraModel]:
    cahvor = _optional("rovertrack.calib.cahvor", "CAHVOR")
    rng = np.random.default_rng(2)
    out = []
    for cam in _mast_cahv():
        assert isinstance(cam, CAHV)
        o = cam.a + rng.normal(0.0, 0.003, 3)  # O a few mrad off A, as in flight models
        r = np.array([1e-5, 0.02, -0.006]) * (1.0 + rng.normal(0.0, 0.05, 3))
        out.append(cahvor(cam.c, cam.a, cam.h, cam.v, o, r, width=SIZE, height=SIZE, frame=FRAME))
    return out[0], out[1]


def _mast_pinhole() -> tuple[CameraModel, CameraModel]:
    pinhole = _optional("rovertrack.calib.pinhole", "PinholeModel")
    _, _, poses = _linear_pair(
        1, baseline=0.2, height=1.5, pitch_deg=25.0, fov_deg=45.0, toe_deg=1.0
    )
    f = (SIZE / 2.0) / np.tan(np.radians(22.5))
    dist = [(-0.08, 0.02, 2e-4, -1e-4, 0.0), (-0.075, 0.018, -1e-4, 2e-4, 0.0)]
    return tuple(
        pinhole(
            f,
            f * 1.001,
            511.5 + k,
            510.0 - k,
            distortion=dk,
            width=SIZE,
            height=SIZE,
            T_frame_from_cam=T,
            frame=FRAME,
        )
        for k, (T, dk) in enumerate(zip(poses, dist, strict=True))
    )


def _hazcam_cahv() -> tuple[CameraModel, CameraModel]:
    left, right, _ = _linear_pair(
        3, baseline=0.1, height=0.5, pitch_deg=45.0, fov_deg=120.0, toe_deg=0.5
    )
    return left, right


def _hazcam_cahvore() -> tuple[CameraModel, CameraModel]:
    cahvore = _optional("rovertrack.calib.cahvore", "CAHVORE")
    _, _, poses = _linear_pair(
        3, baseline=0.1, height=0.5, pitch_deg=45.0, fov_deg=120.0, toe_deg=0.5
    )
    rng = np.random.default_rng(4)
    f = (SIZE / 2.0) / np.radians(60.0)  # a fish-eye: 512 px at 60 deg off axis
    out = []
    for T in poses:
        x, y, a, c = T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3]
        cu, cv = (SIZE - 1) / 2.0 + rng.normal(0.0, 2.0, 2)
        o = a + rng.normal(0.0, 0.003, 3)
        r = np.array([0.0, 0.03, -0.01])
        e = np.array([0.002, 0.01, -0.004])  # entrance pupil moves ~1 cm over the field
        out.append(
            cahvore(
                c,
                a,
                f * x + cu * a,
                f * y + cv * a,
                o,
                r,
                e,
                model_type=3,
                linearity=0.1,
                width=SIZE,
                height=SIZE,
                frame=FRAME,
            )
        )
    return out[0], out[1]


PAIRS = {
    "mast_cahv": _mast_cahv,
    "mast_cahvor": _mast_cahvor,
    "mast_pinhole": _mast_pinhole,
    "hazcam_cahv": _hazcam_cahv,
    "hazcam_cahvore": _hazcam_cahvore,
}


@cache
def _models(kind: str) -> tuple[CameraModel, CameraModel]:
    return PAIRS[kind]()


@cache
def _pair(kind: str) -> RectifiedPair:
    left, right = _models(kind)
    # A non-central camera is rectified at a finite nominal range (the remap test uses it).
    rng = 3.0 if kind.endswith("cahvore") else np.inf
    return rectify_pair(left, right, nominal_range_m=rng)


@pytest.fixture(params=list(PAIRS))
def kind(request: pytest.FixtureRequest) -> str:
    _models(request.param)  # skips while the model's module is not importable
    return str(request.param)


def _centre_axis(model: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre and optical axis, read from the model's own parameters."""
    T = getattr(model, "T_frame_from_cam", None)
    if T is not None:
        return np.asarray(T)[:3, 3], np.asarray(T)[:3, 2]
    return np.asarray(model.c), np.asarray(model.a)  # type: ignore[attr-defined]


def _common_points(
    left: CameraModel, right: CameraModel, n: int, rmin: float, rmax: float, seed: int
) -> np.ndarray:
    """Random points seen by both cameras, at ranges rmin..rmax from the left camera."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(50.0, SIZE - 51.0, (4 * n, 2))
    o, d = left.unproject(q)
    pts = o + rng.uniform(rmin, rmax, (4 * n, 1)) * d
    uv = right.project(pts)
    inside = np.all((uv > 10.0) & (uv < SIZE - 11.0), axis=1)
    assert inside.sum() >= n
    return pts[inside][:n]


# --------------------------------------------------------------------------- rectification
def test_rectified_rows_align(kind: str) -> None:
    left, right = _models(kind)
    pair = _pair(kind)
    pts = _common_points(left, right, 500, 1.0, 30.0, seed=10)
    ul, ur = pair.left.project(pts), pair.right.project(pts)
    assert np.all(np.isfinite(ul)) and np.all(np.isfinite(ur))
    np.testing.assert_allclose(ul[:, 1], ur[:, 1], atol=1e-6)  # px
    # Disparity positive and equal to f B / depth along the rectified axis.
    depth = (pts - pair.left.c) @ pair.T_frame_from_rect[:3, 2]
    np.testing.assert_allclose(ul[:, 0] - ur[:, 0], pair.focal_px * pair.baseline_m / depth)


def test_rectified_geometry(kind: str) -> None:
    left, right = _models(kind)
    pair = _pair(kind)
    (c_l, a_l), (c_r, a_r) = _centre_axis(left), _centre_axis(right)
    np.testing.assert_allclose(pair.left.c, c_l, atol=1e-12)
    np.testing.assert_allclose(pair.right.c, c_r, atol=1e-12)
    assert pair.baseline_m == pytest.approx(np.linalg.norm(c_r - c_l), abs=1e-12)
    T = pair.T_frame_from_rect
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], c_l)
    np.testing.assert_allclose(T[:3, 0], (c_r - c_l) / np.linalg.norm(c_r - c_l), atol=1e-12)
    # z: the mean optical axis made perpendicular to the baseline; y down (z x x).
    a_mean = a_l / np.linalg.norm(a_l) + a_r / np.linalg.norm(a_r)
    assert np.dot(np.cross(T[:3, 2], a_mean), T[:3, 0]) == pytest.approx(0.0, abs=1e-12)
    assert np.dot(T[:3, 2], a_mean) > 0
    np.testing.assert_allclose(T[:3, 1], np.cross(T[:3, 2], T[:3, 0]), atol=1e-12)
    assert T[2, 1] > 0.5  # image down is roughly rover down (+z) for these pairs
    for cam in (pair.left, pair.right):
        K, T_cam = cam.intrinsics()
        np.testing.assert_allclose(
            K,
            np.array([[pair.focal_px, 0, 511.5], [0, pair.focal_px, 511.5], [0, 0, 1]]),
            atol=1e-9,
        )
        np.testing.assert_allclose(T_cam[:3, :3], T[:3, :3], atol=1e-12)
        assert cam.frame == FRAME
    assert pair.image_size == (SIZE, SIZE)
    assert "RectifiedPair 1024x1024" in repr(pair)


def test_remap_tables_agree_with_models(kind: str) -> None:
    pair = _pair(kind)
    rng = np.random.default_rng(20)
    for which, rect, orig in (
        ("left", pair.left, pair.original_left),
        ("right", pair.right, pair.original_right),
    ):
        map_x, map_y = pair.remap_tables(which)  # type: ignore[arg-type]
        assert map_x.dtype == np.float32 and map_x.shape == (SIZE, SIZE)
        assert map_y.dtype == np.float32 and map_y.shape == (SIZE, SIZE)
        iu, iv = rng.integers(0, SIZE, 3000), rng.integers(0, SIZE, 3000)
        o, d = rect.unproject(np.column_stack([iu, iv]).astype(np.float64))
        r = pair.nominal_range_m if np.isfinite(pair.nominal_range_m) else rng.uniform(1, 30)
        pts = o + r * d
        expect = orig.project(pts)
        got = np.column_stack([map_x[iv, iu], map_y[iv, iu]]).astype(np.float64)
        np.testing.assert_allclose(got, expect, atol=1e-4)  # px (float32 tables)
        # The original pixel's ray passes through the same 3D point.
        o2, d2 = orig.unproject(got)
        v = pts - o2
        off = np.linalg.norm(v - np.einsum("ij,ij->i", v, d2)[:, None] * d2, axis=1)
        assert np.max(off / np.linalg.norm(v, axis=1)) * pair.focal_px < 2e-4  # ~px


def test_inside_leaves_no_invalid_entries_and_is_tight(kind: str) -> None:
    pair = _pair(kind)
    margins = []
    for which in ("left", "right"):
        map_x, map_y = pair.remap_tables(which)
        assert np.all(np.isfinite(map_x)) and np.all(np.isfinite(map_y))
        assert map_x.min() >= 0.0 and map_x.max() <= SIZE - 1.0
        assert map_y.min() >= 0.0 and map_y.max() <= SIZE - 1.0
        margins.append(
            min(map_x.min(), map_y.min(), SIZE - 1.0 - map_x.max(), SIZE - 1.0 - map_y.max())
        )
    # As wide as possible: one of the tables touches an original border.
    assert min(margins) < 1e-3  # px


def test_fov_all_holds_every_original_pixel() -> None:
    for kind in ("mast_cahv", "hazcam_cahv"):
        left, right = _models(kind)
        pair = rectify_pair(left, right, fov="all")
        inside = rectify_pair(left, right)
        assert pair.focal_px < inside.focal_px
        for orig, rect in ((left, pair.left), (right, pair.right)):
            q = orig.pixel_grid(step=16.0)
            o, d = orig.unproject(q)
            uv = rect.project(o + 5.0 * d)
            assert np.all(uv >= -1e-6) and np.all(uv <= SIZE - 1.0 + 1e-6)


def test_rectify_other_size() -> None:
    left, right = _models("mast_cahv")
    pair = rectify_pair(left, right, width=640, height=480)
    assert pair.image_size == (640, 480)
    map_x, map_y = pair.remap_tables("right")
    assert map_x.shape == (480, 640)
    assert np.all((map_x >= 0) & (map_x <= SIZE - 1) & (map_y >= 0) & (map_y <= SIZE - 1))
    with pytest.raises(CalibrationError, match="image size"):
        rectify_pair(left, right, width=0, height=480)


def test_rectify_rejects_non_stereo_pairs() -> None:
    left, right = _models("mast_cahv")
    assert isinstance(left, CAHV) and isinstance(right, CAHV)
    K, T = left.intrinsics()
    with pytest.raises(CalibrationError, match="baseline"):
        rectify_pair(left, left)
    # Right camera turned 120 deg away.
    T_turned = _pose(np.asarray(right.c), np.radians(120.0), 0.0, 0.0)
    turned = CAHV.from_intrinsics(K, T_turned, width=SIZE, height=SIZE, frame=FRAME)
    with pytest.raises(CalibrationError, match="deg apart"):
        rectify_pair(left, turned)
    # Right camera in front of the left one (baseline along the viewing direction).
    T_ahead = T.copy()
    T_ahead[:3, 3] = T[:3, 3] + 0.3 * T[:3, 2]
    ahead = CAHV.from_intrinsics(K, T_ahead, width=SIZE, height=SIZE, frame=FRAME)
    with pytest.raises(CalibrationError, match="viewing direction"):
        rectify_pair(left, ahead)
    # Strongly toed-in narrow cameras: the mean axis is outside both images.
    T_r = _pose(np.asarray(right.c), np.radians(-40.0), np.radians(25.0), 0.0)
    T_l = _pose(np.asarray(left.c), np.radians(40.0), np.radians(25.0), 0.0)
    crossed = [CAHV.from_intrinsics(K, t, width=SIZE, height=SIZE, frame=FRAME) for t in (T_l, T_r)]
    with pytest.raises(CalibrationError, match="share no field of view"):
        rectify_pair(*crossed)
    other = CAHV.from_intrinsics(K, T, width=SIZE, height=SIZE, frame="SITE_FRAME")
    with pytest.raises(CalibrationError, match="different frames"):
        rectify_pair(other, right)
    with pytest.raises(ValueError, match="fov"):
        rectify_pair(left, right, fov="outside")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="nominal_range_m"):
        rectify_pair(left, right, nominal_range_m=0.0)


def test_remap_tables_bad_which_and_cache() -> None:
    pair = _pair("mast_cahv")
    with pytest.raises(ValueError, match="which"):
        pair.remap_tables("centre")  # type: ignore[arg-type]
    a = pair.remap_tables("left")
    assert pair.remap_tables("left")[0] is a[0]
    assert not a[0].flags.writeable


def test_rectify_images_shapes_and_border() -> None:
    left, right = _models("mast_cahv")
    pair = rectify_pair(left, right, fov="all")  # has rectified pixels without source
    img = np.full((SIZE, SIZE), 200, dtype=np.uint8)
    rl, rr = pair.rectify_images(img, img, border_value=7)
    assert rl.shape == (SIZE, SIZE) and rl.dtype == np.uint8 and rr.shape == (SIZE, SIZE)
    map_x, map_y = pair.remap_tables("left")
    outside = (map_x < -1) | (map_x > SIZE) | (map_y < -1) | (map_y > SIZE)
    inside = (map_x > 1) & (map_x < SIZE - 2) & (map_y > 1) & (map_y < SIZE - 2)
    assert outside.any() and np.all(rl[outside] == 7) and np.all(rl[inside] == 200)
    rgb = np.zeros((SIZE, SIZE, 3), dtype=np.float32)
    assert pair.rectify_images(rgb, rgb)[1].shape == (SIZE, SIZE, 3)
    with pytest.raises(ShapeError, match="img_right"):
        pair.rectify_images(img, img[:, :-1])
    with pytest.raises(ShapeError, match="img_left"):
        pair.rectify_images(np.zeros(SIZE), img)


# --------------------------------------------------------------------------- triangulation
def test_triangulate_noise_free(kind: str) -> None:
    left, right = _models(kind)
    pts = _common_points(left, right, 400, 1.0, 30.0, seed=30)
    tri = triangulate(left, right, left.project(pts), right.project(pts))
    assert tri.valid.all() and set(tri.reason.tolist()) == {"ok"}
    np.testing.assert_allclose(tri.points, pts, rtol=0, atol=1e-8)  # m
    o, _ = left.unproject(left.project(pts))
    np.testing.assert_allclose(tri.range_m, np.linalg.norm(pts - o, axis=1), atol=1e-8)
    assert np.all(tri.reprojection_error_px < 1e-6)
    assert np.all(tri.ray_gap_m < 1e-6)
    assert tri.covariance.shape == (400, 3, 3)
    np.testing.assert_allclose(tri.covariance, np.swapaxes(tri.covariance, 1, 2), rtol=1e-6)
    assert np.all(np.linalg.eigvalsh(tri.covariance) > 0)
    assert len(tri) == 400 and "400 valid" in repr(tri)


def test_triangulate_rectified_pair_and_leading_shape() -> None:
    pair = _pair("mast_cahvor" if _has("cahvor") else "mast_cahv")
    pts = _common_points(pair.left, pair.right, 24, 2.0, 20.0, seed=31).reshape(4, 6, 3)
    tri = triangulate(pair.left, pair.right, pair.left.project(pts), pair.right.project(pts))
    assert tri.points.shape == (4, 6, 3) and tri.valid.shape == (4, 6)
    assert tri.covariance.shape == (4, 6, 3, 3)
    np.testing.assert_allclose(tri.points, pts, atol=1e-8)


def _has(module: str) -> bool:
    try:
        importlib.import_module(f"rovertrack.calib.{module}")
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("kind", ["mast_cahv", "mast_cahvor", "hazcam_cahvore"])
def test_triangulate_range_sigma_matches_noise(kind: str) -> None:
    left, right = _models(kind)
    sigma = 0.3
    rng = np.random.default_rng(40)
    trials = 600
    pts = _common_points(left, right, 5, 2.0, 10.0, seed=41)
    ql, qr = left.project(pts), right.project(pts)
    ref = triangulate(left, right, ql, qr, sigma_px=sigma)
    noisy_l = ql[:, None, :] + rng.normal(0.0, sigma, (len(pts), trials, 2))
    noisy_r = qr[:, None, :] + rng.normal(0.0, sigma, (len(pts), trials, 2))
    tri = triangulate(left, right, noisy_l, noisy_r, sigma_px=sigma)
    assert tri.valid.all()
    ratio = np.std(tri.range_m, axis=1) / ref.range_sigma_m
    assert np.all(np.abs(ratio - 1.0) < 0.15), ratio
    # The reported sigma at the noisy estimate is the same to first order.
    np.testing.assert_allclose(np.median(tri.range_sigma_m, axis=1), ref.range_sigma_m, rtol=0.05)
    # The reprojection error of a well-fitted point is about sigma (1 dof over 4 measurements).
    assert 0.1 < float(np.median(tri.reprojection_error_px)) < 0.4
    # Gauss-Newton ends at a minimum of the reprojection error: the gradient J^T r vanishes.
    pts_hat = tri.points.reshape(-1, 3)
    ul, jl = left.project_jacobian(pts_hat)
    ur, jr = right.project_jacobian(pts_hat)
    res = np.concatenate([ul - noisy_l.reshape(-1, 2), ur - noisy_r.reshape(-1, 2)], axis=1)
    jac = np.concatenate([jl, jr], axis=1)
    grad = np.einsum("nki,nk->ni", jac, res)
    scale = np.linalg.norm(jac, axis=(1, 2)) * np.linalg.norm(res, axis=1)
    assert np.max(np.linalg.norm(grad, axis=1) / scale) < 1e-6


def test_triangulate_invalid_pairs_are_values() -> None:
    K = np.array([[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])
    T = np.eye(4)
    T[0, 3] = 0.2
    cl = CAHV.from_intrinsics(K, np.eye(4), width=640, height=480)
    cr = CAHV.from_intrinsics(K, T, width=640, height=480)
    ql = np.array([[345.0, 250.0], [300.0, 200.0], [300.0, 200.0], [np.nan, 1.0], [345.0, 250.0]])
    qr = np.array([[325.0, 250.0], [300.0, 200.0], [310.0, 200.0], [10.0, 1.0], [325.0, 250.0]])
    tri = triangulate(cl, cr, ql, qr)
    assert tri.valid.tolist() == [True, False, False, False, True]
    assert tri.reason.tolist() == ["ok", "parallel", "diverging", "no_ray", "ok"]
    for arr in (tri.range_m, tri.range_sigma_m, tri.reprojection_error_px, tri.ray_gap_m):
        assert np.all(np.isnan(arr[1:4])) and np.all(np.isfinite(arr[[0, 4]]))
    assert np.all(np.isnan(tri.points[1:4])) and np.all(np.isnan(tri.covariance[1:4]))
    # Rays that would meet behind the cameras (5 m behind), not only parallel ones.
    tri_back = triangulate(cl, cr, [[325.0, 250.0]], [[345.0, 250.0]])
    assert tri_back.reason.tolist() == ["diverging"]
    # Swapping the roles of the cameras gives the same point (in front of both).
    tri_swap = triangulate(cr, cl, [[325.0, 250.0]], [[345.0, 250.0]])
    np.testing.assert_allclose(tri_swap.points, [[0.25, 0.1, 5.0]], atol=1e-12)


def test_triangulate_bad_inputs() -> None:
    left, right = _models("mast_cahv")
    with pytest.raises(ShapeError, match="pixels_right"):
        triangulate(left, right, np.zeros((5, 2)), np.zeros((4, 2)))
    with pytest.raises(ShapeError, match="pixels_left"):
        triangulate(left, right, np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="sigma_px"):
        triangulate(left, right, np.zeros((1, 2)), np.zeros((1, 2)), sigma_px=0.0)
    assert isinstance(left, CAHV)
    moved = left.transformed(np.eye(4), frame="SITE_FRAME")
    with pytest.raises(CalibrationError, match="different frames"):
        triangulate(moved, right, np.zeros((1, 2)), np.zeros((1, 2)))


# --------------------------------------------------------------------------- disparity
def test_disparity_depth_round_trip() -> None:
    rng = np.random.default_rng(50)
    depth = rng.uniform(0.5, 100.0, (7, 9))
    d = depth_to_disparity(depth, 1236.0, 0.2)
    assert d.shape == (7, 9)
    np.testing.assert_allclose(d, 1236.0 * 0.2 / depth)
    np.testing.assert_allclose(disparity_to_depth(d, 1236.0, 0.2), depth, rtol=1e-14)
    bad = disparity_to_depth([0.0, -3.0, np.inf, np.nan, 2.0], 1000.0, 0.1)
    assert np.all(np.isnan(bad[:4])) and bad[4] == pytest.approx(50.0)
    assert np.isnan(depth_to_disparity(-1.0, 1000.0, 0.1))
    assert disparity_to_depth(10, 1000.0, 0.1).shape == ()
    with pytest.raises(ValueError, match="focal_px"):
        disparity_to_depth(d, 0.0, 0.2)
    with pytest.raises(ValueError, match="baseline_m"):
        depth_to_disparity(depth, 1000.0, -0.2)


def _plane_truth(
    pair: RectifiedPair, p0: np.ndarray, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """True points (H, W, 3) and depths (H, W) of a plane seen in the rectified left image."""
    o, d = pair.left.unproject(pair.left.pixel_grid())
    s = ((p0 - o) @ normal) / (d @ normal)
    pts = o + s[:, None] * d
    w, h = pair.image_size
    depth = (pts - pair.left.c) @ pair.T_frame_from_rect[:3, 2]
    return pts.reshape(h, w, 3), depth.reshape(h, w)


def test_disparity_to_points_and_range() -> None:
    pair = _pair("mast_cahv")
    z = pair.T_frame_from_rect[:3, 2]
    p0 = pair.left.c + 6.0 * z
    normal = np.array([0.0, 0.0, -1.0])  # the ground plane, 6 m ahead along the axis
    pts, depth = _plane_truth(pair, p0, normal)
    disp = depth_to_disparity(depth, pair.focal_px, pair.baseline_m)
    disp[:10] = 0.0  # sky: nothing measured
    disp[10:20] = -5.0
    got = disparity_to_points(pair, disp)
    assert got.shape == (SIZE, SIZE, 3)
    ok = np.isfinite(depth) & (depth > 0)
    ok[:20] = False
    np.testing.assert_allclose(got[ok], pts[ok], atol=1e-9)
    assert np.all(np.isnan(got[:20]))
    rng = disparity_to_range(pair, disp)
    np.testing.assert_allclose(rng[ok], np.linalg.norm(pts[ok] - pair.left.c, axis=1), rtol=1e-12)
    assert np.all(np.isnan(rng[:20]))
    with pytest.raises(ShapeError, match="disparity_map"):
        disparity_to_points(pair, disp[:, :-1])
    with pytest.raises(ShapeError, match="disparity_map"):
        disparity_to_range(pair, disp[None])


def _render_plane(
    model: CameraModel, p0: np.ndarray, normal: np.ndarray, texture: np.ndarray, texel_m: float
) -> np.ndarray:
    """Image of a textured plane: each pixel's ray meets the plane, which samples the texture."""
    o, d = model.unproject(model.pixel_grid())
    s = ((p0 - o) @ normal) / (d @ normal)
    pts = o + s[:, None] * d
    e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    tu = ((pts - p0) @ e1 / texel_m).astype(np.float32).reshape(model.height, model.width)
    tv = ((pts - p0) @ e2 / texel_m).astype(np.float32).reshape(model.height, model.width)
    return cv2.remap(texture, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101).astype(
        np.uint8
    )


@pytest.mark.parametrize("kind", ["mast_cahv", "mast_cahvor"])
def test_sgbm_on_rendered_plane(kind: str) -> None:
    left, right = _models(kind)
    pair = _pair(kind)
    texture = skimage.data.gravel().astype(np.float32)
    c_mid = 0.5 * (pair.left.c + pair.right.c)
    z = pair.T_frame_from_rect[:3, 2]
    p0 = c_mid + 5.0 * z
    # A plane 5 m ahead, facing the cameras, tilted 20 deg about the baseline.
    x = pair.T_frame_from_rect[:3, 0]
    tilt = np.radians(20.0)
    normal = -(np.cos(tilt) * z + np.sin(tilt) * np.cross(z, x))
    img_l = _render_plane(left, p0, normal, texture, 0.006)
    img_r = _render_plane(right, p0, normal, texture, 0.006)
    rect_l, rect_r = pair.rectify_images(img_l, img_r)
    _, depth_true = _plane_truth(pair, p0, normal)
    d_true = depth_to_disparity(depth_true, pair.focal_px, pair.baseline_m)
    num = int(np.ceil((np.nanmax(d_true) + 8) / 16.0) * 16)
    block = 5
    sgbm = cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=num,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
    )
    disp = sgbm.compute(rect_l, rect_r).astype(np.float64) / 16.0
    depth = disparity_to_depth(disp, pair.focal_px, pair.baseline_m)
    ok = np.isfinite(depth)
    assert ok.mean() > 0.5
    rel = np.abs(depth[ok] - depth_true[ok]) / depth_true[ok]
    assert np.median(rel) < 0.01
    # Around 5 m (the plane's centre row) the error is small as well.
    centre = ok & (np.abs(depth_true - 5.0) < 0.25)
    assert centre.sum() > 1000
    assert np.median(np.abs(depth[centre] - depth_true[centre])) < 0.05  # m


# --------------------------------------------------------------------------- the cache
def test_the_cache_equals_rectify_pair_for_a_pair_moved_rigidly(kind: str) -> None:
    """A pan-tilt head turning both cameras: one rectification, moved, equals a new one."""
    from rovertrack.calib.stereo import RectificationCache

    left, right = _models(kind)
    options: dict[str, Any] = {"nominal_range_m": 3.0} if kind.endswith("cahvore") else {}
    cache = RectificationCache()
    for yaw, pitch, shift in ((0.0, 0.0, 0.0), (0.4, -0.2, 0.3), (-0.7, 0.5, -1.2)):
        T = _pose(np.array([shift, 0.5 * shift, 0.1]), yaw, pitch, 0.05)
        ml, mr = left.transformed(T, frame=FRAME), right.transformed(T, frame=FRAME)
        got, want = cache(ml, mr, **options), rectify_pair(ml, mr, **options)
        assert got.focal_px == pytest.approx(want.focal_px, rel=1e-9)
        assert got.baseline_m == pytest.approx(want.baseline_m, rel=1e-12)
        np.testing.assert_allclose(got.T_frame_from_rect, want.T_frame_from_rect, atol=1e-9)
        assert got.original_left is ml and got.frame == want.frame == FRAME
        pts = ml.unproject(np.array([[100.0, 200.0], [900.0, 700.0]]))
        P = pts[0] + 2.5 * pts[1]
        for a, b in ((got.left, want.left), (got.right, want.right)):
            np.testing.assert_allclose(a.project(P), b.project(P), atol=1e-6)
    assert (cache.misses, cache.hits) == (1, 2)
    # The remap tables are pixel to pixel: the moved pair's are the first one's.
    got_x, _ = cache(*_models(kind), **options).remap_tables("left")
    want_x, _ = rectify_pair(*_models(kind), **options).remap_tables("left")
    np.testing.assert_allclose(got_x, want_x, atol=1e-3, equal_nan=True)


def test_the_cache_tells_pairs_apart() -> None:
    from rovertrack.calib.stereo import RectificationCache

    left, right = _models("mast_cahv")
    shift = np.eye(4)
    shift[1, 3] = 0.05  # the right camera 5 cm farther along y: another baseline
    wider = right.transformed(shift, frame=FRAME)
    cache = RectificationCache(size=1)
    a = cache(left, right)
    b = cache(left, wider)
    assert cache.misses == 2 and b.baseline_m != pytest.approx(a.baseline_m)
    assert cache(left, right).baseline_m == pytest.approx(a.baseline_m)
    assert cache.misses == 3  # size 1: the first geometry was dropped
    with pytest.raises(CalibrationError, match="different frames"):
        cache(left, right.transformed(np.eye(4), frame="other"))
