"""Rectification, triangulation and dense stereo of tiles and downsampled subframes.

A tile (a crop of a larger sensor) or a half-scale subframe keeps its full frame's optical
axis, which may lie outside the delivered image (Mars 2020 Navcam tiles: the left product in
``shared/data/real/m2020`` has its principal point at (2595, 1943) in a 1288 x 968 image).
The delivered models here are made from a known full-sensor pair by the inverse of
:func:`~rovertrack.calib.formats.m2020_json.full_frame_model` (checked against it), so the
ground truth (3D points, a textured plane) is exact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.base import CameraModel
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.formats import build_jpl_model, jpl_kind, jpl_vectors
from rovertrack.calib.formats.m2020_json import (
    M2020Metadata,
    full_frame_model,
    parse_m2020_metadata,
)
from rovertrack.calib.stereo import (
    RectificationCache,
    disparity_to_points,
    rectify_pair,
    triangulate,
)
from rovertrack.errors import CalibrationError
from rovertrack.geometry import make_T

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real" / "m2020"
need_real = pytest.mark.skipif(not REAL.exists(), reason=f"real products not present at {REAL}")
FULL = (640, 480)  # full sensor (width, height)
F_PX = 400.0
BASELINE_M = 0.3


# --------------------------------------------------------------------------- models
def full_model(kind: str, centre_x: float) -> CameraModel:
    """A full-sensor camera at (centre_x, 0, 0) looking along +z (frame "cam")."""
    c = np.array([centre_x, 0.0, 0.0])
    a = np.array([0.0, 0.0, 1.0])
    cx, cy = (FULL[0] - 1) / 2.0, (FULL[1] - 1) / 2.0
    h = F_PX * np.array([1.0, 0.0, 0.0]) + cx * a
    v = F_PX * np.array([0.0, 1.0, 0.0]) + cy * a
    if kind == "CAHV":
        return CAHV(c, a, h, v, width=FULL[0], height=FULL[1], frame="cam")
    o = np.array([0.01, -0.005, 1.0])
    o /= np.linalg.norm(o)
    r = np.array([0.0, -0.08, 0.02])  # barrel distortion, as a Navcam's
    return CAHVOR(c, a, h, v, o, r, width=FULL[0], height=FULL[1], frame="cam")


def delivered(model: CameraModel, rect: tuple[int, int, int, int], scale: int) -> CameraModel:
    """The model of a subframe ``(x0, y0, w, h)`` (0-based, full pixels) downsampled by ``scale``.

    The inverse of ``full_frame_model``: a delivered pixel ``u`` is centred on full pixel
    ``s u + x0 + (s - 1) / 2``, so ``H = (H_full - du A) / s``.
    """
    x0, y0, w, h = rect
    s = float(scale)
    du, dv = x0 + (s - 1.0) / 2.0, y0 + (s - 1.0) / 2.0
    kind = jpl_kind(model)
    assert kind is not None
    vec = dict(jpl_vectors(model))
    vec["H"] = (vec["H"] - du * vec["A"]) / s
    vec["V"] = (vec["V"] - dv * vec["A"]) / s
    return build_jpl_model(
        kind, {k: list(x) for k, x in vec.items()}, width=w // scale, height=h // scale,
        frame=model.frame, source="test",
    )  # fmt: skip


# (x0, y0, w, h) on the full sensor and the scale: a corner tile whose principal point lies
# outside it, and a half-scale subframe whose principal point lies just left of it.
CASES = {
    "corner_tile": ((0, 0, 224, 160), 1),
    "half_scale_subframe": ((320, 0, 320, 320), 2),
}


def pair_of(kind: str, case: str) -> tuple[CameraModel, CameraModel, CameraModel, CameraModel]:
    rect, scale = CASES[case]
    fl, fr = full_model(kind, 0.0), full_model(kind, BASELINE_M)
    return delivered(fl, rect, scale), delivered(fr, rect, scale), fl, fr


def seen_points(left: CameraModel, right: CameraModel, n: int, seed: int) -> np.ndarray:
    """Points 2..15 m along random rays of ``left`` that ``right`` sees too, (n, 3)."""
    rng = np.random.default_rng(seed)
    o, d = left.unproject(rng.uniform(0, 1, (4 * n, 2)) * [left.width - 1, left.height - 1])
    X = o + d * rng.uniform(2.0, 15.0, (4 * n, 1))
    uv = right.project(X)
    ok = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= right.width - 1)
    ok &= (uv[:, 1] >= 0) & (uv[:, 1] <= right.height - 1)
    assert ok.sum() >= n
    return np.asarray(X[ok][:n])


# --------------------------------------------------------------------------- tests
def test_delivered_models_are_crops_of_the_full_frame() -> None:
    for kind in ("CAHV", "CAHVOR"):
        for case, (rect, scale) in CASES.items():
            full = full_model(kind, 0.0)
            tile = delivered(full, rect, scale)
            meta = M2020Metadata(
                model=tile, image_size=tile.image_size,
                subframe_rect=(rect[0] + 1.0, rect[1] + 1.0, float(rect[2]), float(rect[3])),
                scale_factor=scale, mast_az_rad=None, mast_el_rad=None, camera_vector=None,
                camera_position=None, instrument=None, image_id=None, sol=None,
            )  # fmt: skip
            back = full_frame_model(meta, sensor_size=FULL)
            P = seen_points(full, full, 50, seed=1)
            np.testing.assert_allclose(back.project(P), full.project(P), atol=1e-9)
            # the principal point (A.H, A.V) is outside the delivered image (or on its edge)
            cx = float(np.dot(tile.a, tile.h))  # type: ignore[attr-defined]
            assert not (0 <= cx <= tile.width - 1), case


@pytest.mark.parametrize("kind", ["CAHV", "CAHVOR"])
@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("fov", ["inside", "all"])
def test_subframe_pairs_rectify_and_triangulate(kind: str, case: str, fov: Any) -> None:
    left, right, _, _ = pair_of(kind, case)
    pair = rectify_pair(left, right, fov=fov)
    assert pair.baseline_m == pytest.approx(BASELINE_M, abs=1e-12)
    w, h = pair.image_size
    cx, cy = pair.principal_point
    assert not (0 <= cx <= w - 1)  # the rectified axis is off the rectified image too
    np.testing.assert_allclose(pair.left.intrinsics()[0][:2, 2], [cx, cy], atol=1e-9)
    for which, orig in (("left", left), ("right", right)):
        mx, my = pair.remap_tables(which)  # type: ignore[arg-type]
        if fov == "inside":  # every rectified pixel sees its original image
            assert np.all(np.isfinite(mx)) and np.all(np.isfinite(my))
            assert mx.min() >= 0 and mx.max() <= orig.width - 1
            assert my.min() >= 0 and my.max() <= orig.height - 1
        else:  # every original border pixel lands in the rectified image
            o, d = orig.unproject(np.array([[0.0, 0.0], [orig.width - 1.0, orig.height - 1.0]]))
            q = (pair.left if which == "left" else pair.right).project(o + 1e6 * d)
            assert np.all((q >= -0.5 - 1e-6) & (q <= np.array([w, h]) - 0.5 + 1e-6))
    # a 3D point has one row in both rectified images, and its disparity gives it back
    X = seen_points(left, right, 40, seed=2)
    ql, qr = pair.left.project(X), pair.right.project(X)
    np.testing.assert_allclose(ql[:, 1], qr[:, 1], atol=1e-9)
    inside = np.all((ql >= 0) & (ql <= [w - 1, h - 1]), axis=1)
    assert inside.sum() >= 10
    iu, iv = np.rint(ql[inside]).astype(int).T
    o, d = pair.left.unproject(np.column_stack([iu, iv]).astype(float))
    Y = o + d * np.linalg.norm(X[inside] - o, axis=1, keepdims=True)  # on the pixel's ray
    disp = np.full((h, w), np.nan)
    disp[iv, iu] = pair.left.project(Y)[:, 0] - pair.right.project(Y)[:, 0]
    np.testing.assert_allclose(disparity_to_points(pair, disp)[iv, iu], Y, atol=1e-9)
    # triangulation from the original (delivered) pixels, and from the rectified ones
    tri = triangulate(left, right, left.project(X), right.project(X))
    assert tri.valid.all()
    np.testing.assert_allclose(tri.points, X, atol=1e-7)
    tri_r = triangulate(pair.left, pair.right, ql, qr)
    np.testing.assert_allclose(tri_r.points, X, atol=1e-7)


def test_ordinary_pairs_keep_the_principal_point_at_the_centre() -> None:
    fl, fr = full_model("CAHVOR", 0.0), full_model("CAHVOR", BASELINE_M)
    pair = rectify_pair(fl, fr)
    assert pair.principal_point_px is None
    assert pair.principal_point == ((FULL[0] - 1) / 2.0, (FULL[1] - 1) / 2.0)
    np.testing.assert_allclose(pair.left.intrinsics()[0][:2, 2], pair.principal_point)


def test_cache_moves_an_off_centre_rectification() -> None:
    left, right, _, _ = pair_of("CAHVOR", "corner_tile")
    T = make_T(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [1.0, 2.0, -3.0])
    lm, rm = left.transformed(T, frame="cam"), right.transformed(T, frame="cam")
    cache = RectificationCache()
    got = cache(lm, rm)
    want = rectify_pair(lm, rm)
    np.testing.assert_allclose(got.principal_point, want.principal_point, atol=1e-6)
    assert got.focal_px == pytest.approx(want.focal_px, rel=1e-9)
    X = seen_points(lm, rm, 20, seed=3)
    np.testing.assert_allclose(got.left.project(X), want.left.project(X), atol=1e-6)
    np.testing.assert_allclose(got.remap_tables("right")[0], want.remap_tables("right")[0],
                               atol=1e-3)  # fmt: skip


def test_tiles_that_see_different_parts_of_the_scene_are_refused() -> None:
    fl, fr = full_model("CAHV", 0.0), full_model("CAHV", BASELINE_M)
    left = delivered(fl, (0, 0, 160, 120), 1)  # top-left corner
    right = delivered(fr, (480, 360, 160, 120), 1)  # bottom-right corner: no common view
    with pytest.raises(CalibrationError, match=r"rectify_pair: .*share no field of view"):
        rectify_pair(left, right)


# --------------------------------------------------------------------------- dense stereo
def _texture(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """A band-limited random texture of plane coordinates (metres), values in [0, 1]."""
    rng = np.random.default_rng(5)
    out = np.zeros_like(X)
    for _ in range(40):
        k = rng.uniform(20.0, 90.0) * np.array([np.cos(t := rng.uniform(0, np.pi)), np.sin(t)])
        out += np.cos(k[0] * X + k[1] * Y + rng.uniform(0, 2 * np.pi))
    return np.asarray(0.5 + out / (2.0 * np.abs(out).max()), dtype=np.float64)


def render_plane(model: CameraModel, plane: tuple[float, float, float]) -> np.ndarray:
    """Image of the textured plane ``z = z0 + sx x + sy y`` (frame "cam"), float32."""
    z0, sx, sy = plane
    o, d = model.unproject(model.pixel_grid())
    t = (z0 + sx * o[:, 0] + sy * o[:, 1] - o[:, 2]) / (d[:, 2] - sx * d[:, 0] - sy * d[:, 1])
    P = o + t[:, None] * d
    img = _texture(P[:, 0], P[:, 1]).reshape(model.height, model.width)
    return img.astype(np.float32)


@pytest.mark.parametrize("case", sorted(CASES))
def test_dense_stereo_of_a_subframe_pair_finds_the_plane(case: str) -> None:
    from rovertrack.handoff.stereo import StereoParams, dense_stereo

    left, right, _, _ = pair_of("CAHVOR", case)
    plane = (4.0, 0.2, 0.3)
    cloud = dense_stereo(
        render_plane(left, plane), render_plane(right, plane), left, right,
        params=StereoParams(min_depth_m=2.0),
    )  # fmt: skip
    assert cloud.status == "ok", cloud.reason
    ok = cloud.valid
    assert ok.sum() > 0.3 * left.width * left.height
    pts = cloud.points[ok]
    # each point lies on its original left pixel's ray (the rectified geometry, exactly)
    np.testing.assert_allclose(left.project(pts), cloud.pixels_left[ok], atol=1e-3)
    # and near the plane: SGBM's disparities are good to ~0.2 px; at 4 m, with
    # f B = 120 px m (the subframe: 60), 0.2 px is 2.7 cm (5.3 cm) of depth
    off = pts[:, 2] - (plane[0] + plane[1] * pts[:, 0] + plane[2] * pts[:, 1])
    scale = 1.0 if case == "corner_tile" else 2.0
    assert float(np.median(np.abs(off))) < 0.03 * scale
    assert float(np.percentile(np.abs(off), 90)) < 0.06 * scale
    # the handoff's point under a pixel (a local disparity plane): on the ray, on the plane
    q = np.array([(left.width - 1) / 2.0, (left.height - 1) / 2.0])
    X = cloud.point_at(q)
    np.testing.assert_allclose(left.project(X), q, atol=1e-3)
    assert abs(X[2] - (plane[0] + plane[1] * X[0] + plane[2] * X[1])) < 0.03 * scale


# --------------------------------------------------------------------------- real models
def _real_left_and_partner(name: str) -> tuple[CameraModel, CameraModel]:
    path = next(REAL.glob(f"{name}_*-metadata.json"))
    model: Any = parse_m2020_metadata(path.read_text(), source=path.name).model
    h_axis = model.h - float(model.a @ model.h) * model.a  # the camera's x (right) axis
    h_axis /= np.linalg.norm(h_axis)
    partner = model.transformed(make_T(np.eye(3), 0.424 * h_axis), frame=model.frame)
    return model, partner  # a Navcam pair's baseline: 42.4 cm along the rows


@need_real
@pytest.mark.real_data
@pytest.mark.parametrize("name", ["NLF", "NRF"])
def test_real_m2020_tiles_rectify_with_a_partner(name: str) -> None:
    left, right = _real_left_and_partner(name)
    assert not (0 <= float(left.a @ left.h) <= left.width - 1) or not (  # type: ignore[attr-defined]
        0 <= float(left.a @ left.v) <= left.height - 1  # type: ignore[attr-defined]
    )
    pair = rectify_pair(left, right)
    assert pair.image_size == (1288, 968) and pair.frame == "ROVER_NAV_FRAME"
    assert pair.principal_point_px is not None
    for which, orig in (("left", left), ("right", right)):
        mx, my = pair.remap_tables(which)  # type: ignore[arg-type]
        assert np.all(np.isfinite(mx)) and mx.min() >= 0 and mx.max() <= orig.width - 1
        assert np.all(np.isfinite(my)) and my.min() >= 0 and my.max() <= orig.height - 1
    # the rectified field of view is most of the original one (focal 2582 against 2958 px
    # for NLF): the rectified plane stays parallel to the sensor
    f_orig = float(np.linalg.norm(np.cross(left.a, left.h)))  # type: ignore[attr-defined]
    assert 0.8 * f_orig < pair.focal_px < 1.1 * f_orig
    X = seen_points(left, right, 30, seed=4)
    ql, qr = pair.left.project(X), pair.right.project(X)
    np.testing.assert_allclose(ql[:, 1], qr[:, 1], atol=1e-6)
    tri = triangulate(left, right, left.project(X), right.project(X))
    assert tri.valid.all()
    np.testing.assert_allclose(tri.points, X, atol=1e-6)
    assert pair.focal_px == pytest.approx(RectificationCache()(left, right).focal_px, rel=1e-9)
