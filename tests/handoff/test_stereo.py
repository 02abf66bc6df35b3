"""Dense stereo against the simulator's range maps (rovertrack/handoff/stereo.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rovertrack.datasets import Traverse
from rovertrack.errors import ShapeError
from rovertrack.handoff.stereo import (
    StereoParams,
    dense_stereo,
    disparity_support,
    plane_disparity,
    sgbm_disparity,
)


def _mast(tr: Traverse, stop: int) -> tuple:
    left = next(c for c in tr.captures if c.stop == stop and c.camera == "mast_left")
    right = tr.capture(left.frame, "mast_right")
    return left, right


def _texture(seed: int, shape: tuple[int, int]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1.2)


def test_sgbm_recovers_a_known_subpixel_disparity() -> None:
    right = _texture(0, (96, 160))
    d_true = 12.25
    M = np.array([[1.0, 0.0, d_true], [0.0, 1.0, 0.0]])
    left = cv2.warpAffine(right, M, (160, 96), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    d = sgbm_disparity(left, right, min_disparity=0, num_disparities=32, block_size=5)
    inner = d[8:-8, 40:-8]
    assert np.isfinite(inner).mean() > 0.9
    assert abs(float(np.nanmedian(inner)) - d_true) < 0.15  # px


def test_dense_stereo_matches_the_simulated_range_map(small: Traverse, handoff_stop: int) -> None:
    left, right = _mast(small, handoff_stop)
    ml, mr = small.camera_model(left, "rover"), small.camera_model(right, "rover")
    truth = small.depth(left)
    assert truth is not None
    sp = StereoParams(min_depth_m=0.8, max_depth_m=4.0, roi_half_px=None)
    cloud = dense_stereo(small.image(left), small.image(right), ml, mr, params=sp)
    assert cloud.ok and cloud.n_valid > 0.5 * truth.size
    W, H = ml.image_size
    o, _ = ml.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
    pts, px = cloud.points[cloud.valid], cloud.pixels_left[cloud.valid]
    rng_m = np.linalg.norm(pts - np.asarray(o), axis=1)
    gt = truth[np.rint(px[:, 1]).astype(int), np.rint(px[:, 0]).astype(int)]
    ok = np.isfinite(gt)
    rel = np.abs(rng_m[ok] - gt[ok]) / gt[ok]
    assert np.median(rel) < 0.01 and np.mean(rel < 0.05) > 0.95, (
        np.median(rel),
        np.mean(rel < 0.05),
    )


def test_point_at_is_the_surface_under_the_pixel(small: Traverse, handoff_stop: int) -> None:
    left, right = _mast(small, handoff_stop)
    ml, mr = small.camera_model(left, "rover"), small.camera_model(right, "rover")
    px = np.asarray(left.target_pixel_true)
    sp = StereoParams(min_depth_m=0.8, max_depth_m=4.0, roi_half_px=48)
    cloud = dense_stereo(small.image(left), small.image(right), ml, mr, centre=px, params=sp)
    X = cloud.point_at(px, radius_px=4.0)
    o, d = ml.unproject(px)
    truth = small.depth(left)
    assert truth is not None
    r_true = float(truth[round(float(px[1])), round(float(px[0]))])
    assert abs(float(np.linalg.norm(X - np.asarray(o))) - r_true) < 0.01 * r_true  # m
    assert float(np.linalg.norm(np.cross(X - np.asarray(o), np.asarray(d)))) < 0.005  # on the ray


def test_flat_images_give_all_invalid_disparity(small: Traverse, handoff_stop: int) -> None:
    left, right = _mast(small, handoff_stop)
    ml, mr = small.camera_model(left, "rover"), small.camera_model(right, "rover")
    flat = np.full((ml.height, ml.width), 0.4, np.float32)
    cloud = dense_stereo(flat, flat, ml, mr, centre=np.array([128.0, 128.0]))
    assert (cloud.status, cloud.reason, cloud.n_valid) == ("failed", "all_invalid_disparity", 0)
    assert np.isnan(cloud.point_at([128.0, 128.0])).all()
    assert cloud.target_point([128.0, 128.0])[1] == "no_target_disparity"


def test_bad_inputs_are_named(small: Traverse, handoff_stop: int) -> None:
    left, right = _mast(small, handoff_stop)
    ml, mr = small.camera_model(left, "rover"), small.camera_model(right, "rover")
    with pytest.raises(ShapeError, match=r"image_right: expected shape \(256, 256\)"):
        dense_stereo(small.image(left), np.zeros((10, 10)), ml, mr)
    with pytest.raises(ValueError, match="min_depth_m < max_depth_m"):
        StereoParams(min_depth_m=2.0, max_depth_m=1.0)
    with pytest.raises(ValueError, match="block_size: expected an odd integer"):
        StereoParams(block_size=4)
    with pytest.raises(ValueError, match="multiple of 16"):
        sgbm_disparity(np.zeros((8, 8)), np.zeros((8, 8)), min_disparity=0, num_disparities=20)
    with pytest.raises(ShapeError, match="of one shape"):
        sgbm_disparity(np.zeros((8, 8)), np.zeros((8, 9)), min_disparity=0, num_disparities=16)


def test_plane_disparity_without_data_is_nan() -> None:
    d = np.full((20, 20), np.nan)
    assert np.isnan(plane_disparity(d, (10.0, 10.0)))
    d[9:12, 9:12] = 5.0  # too few samples
    assert np.isnan(plane_disparity(d, (10.0, 10.0)))


def test_sgbm_pads_its_left_border() -> None:
    """Without padding OpenCV leaves the first min + num columns without a disparity; padded,
    the columns whose match is in the right image get it (12.25 px), and those whose match is
    off the right image (the first 12) are refused by the left-right check, not guessed."""
    right = _texture(1, (96, 200))
    d_true = 12.25
    M = np.array([[1.0, 0.0, d_true], [0.0, 1.0, 0.0]])
    left = cv2.warpAffine(right, M, (200, 96), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)
    plain = sgbm_disparity(left, right, min_disparity=0, num_disparities=32, pad_left=0)
    assert np.isnan(plain[:, :32]).all()
    d = sgbm_disparity(left, right, min_disparity=0, num_disparities=32)
    border = d[8:-8, 16:32]  # matches 4 to 20 px into the right image
    assert np.isfinite(border).mean() > 0.9
    assert np.nanmax(np.abs(border - d_true)) < 0.5  # px
    off = d[8:-8, :11]  # their matches are off the right image (u - 12.25 < 0)
    assert np.isfinite(off).mean() < 0.05
    with pytest.raises(ValueError, match="pad_left"):
        sgbm_disparity(left, right, min_disparity=0, num_disparities=32, pad_left=-1)


def test_disparity_support_flags_a_fattened_target() -> None:
    """A target on a slanted plane (disparity 20 + 0.1 u) has its whole neighbourhood; one
    where a nearer surface's disparity (30) was spread over its upper half has half of it."""
    _, u = np.mgrid[0:40, 0:40].astype(float)
    d = 20.0 + 0.1 * u
    assert disparity_support(d, (20.0, 20.0)) == 1.0
    d[:21, :] = 30.0
    assert 0.4 < disparity_support(d, (20.0, 20.0)) < 0.8
    d[10:30, 10:30] = np.nan  # no disparity at the target: nothing to judge
    assert np.isnan(disparity_support(d, (20.0, 20.0)))


def test_target_point_refuses_a_disparity_its_neighbourhood_does_not_share(
    small: Traverse, handoff_stop: int
) -> None:
    """The cloud's own target is fine; the same cloud with a nearer surface's disparities
    (+10 px) spread over the rows above and through the target says so, point and all."""
    import dataclasses

    left, right = _mast(small, handoff_stop)
    ml, mr = small.camera_model(left, "rover"), small.camera_model(right, "rover")
    px = np.asarray(left.target_pixel_true)
    sp = StereoParams(min_depth_m=0.8, max_depth_m=4.0, roi_half_px=48)
    cloud = dense_stereo(small.image(left), small.image(right), ml, mr, centre=px, params=sp)
    X, why = cloud.target_point(px)
    assert why == "" and np.all(np.isfinite(X))
    assert np.allclose(X, cloud.point_at(px))
    pair = cloud.pair
    assert pair is not None
    o, d = pair.original_left.unproject(px)
    r = np.asarray(pair.left.project(np.asarray(o) + 1e7 * np.asarray(d)))
    v0 = cloud.box[1]
    fat = cloud.disparity.copy()
    row = round(float(r[1]) - v0)
    fat[: row + 1] += 10.0  # the target's row and every row above it
    X2, why2 = dataclasses.replace(cloud, disparity=fat).target_point(px)
    assert why2 == "target_disparity_inconsistent" and np.all(np.isfinite(X2))
