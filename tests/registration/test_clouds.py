"""Clouds as arrays: checks, NaN rows dropped, range maps unprojected, box crops."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.registration import as_cloud, box_mask, points_from_range
from rovertrack.sim.rover import hazcam_model


def test_as_cloud_drops_nonfinite_rows() -> None:
    rng = np.random.default_rng(0)
    p = rng.random((50, 3))
    c = rng.random((50, 3))
    p[3, 1] = np.nan
    p[7, 2] = np.inf
    c[9, 0] = np.nan
    q, d = as_cloud(p, c)
    keep = np.ones(50, dtype=bool)
    keep[[3, 7, 9]] = False
    np.testing.assert_array_equal(q, p[keep])
    assert d is not None
    np.testing.assert_array_equal(d, c[keep])
    q, d = as_cloud(p)
    assert d is None and len(q) == 48


@pytest.mark.parametrize(
    ("points", "colors", "match"),
    [
        (np.zeros((5, 2)), None, r"source_points: expected shape \(N, 3\), got \(5, 2\)"),
        (np.zeros(3), None, r"source_points: expected shape \(N, 3\), got \(3,\)"),
        ("abc", None, "source_points: expected a numeric array, got str"),
        (np.zeros((5, 3)), np.zeros(4), r"source_colors: expected shape \(5,\) or \(5, 3\)"),
        (np.zeros((5, 3)), np.zeros((5, 2)), r"source_colors: expected shape \(5,\) or \(5, 3\)"),
        (np.zeros((5, 3)), np.full(5, 255.0), r"source_colors: expected values in \[0, 1\]"),
    ],
)
def test_as_cloud_bad_input(points: object, colors: object, match: str) -> None:
    with pytest.raises(ShapeError, match=match):
        as_cloud(points, colors, name="source_points", colors_name="source_colors")  # type: ignore[arg-type]


def test_points_from_range_round_trip() -> None:
    """Points of a fish-eye range map project back to their pixels, at their ranges."""
    rng = np.random.default_rng(1)
    model = hazcam_model(width=64, height=48)
    range_m = rng.uniform(0.5, 5.0, (48, 64))
    range_m[5, 7] = np.nan
    range_m[6, 8] = -1.0
    image = rng.random((48, 64))
    points, colors = points_from_range(model, range_m, image)
    assert points.shape == (48 * 64 - 2, 3)
    ok = np.isfinite(range_m) & (range_m > 0)
    vv, uu = np.nonzero(ok)
    np.testing.assert_allclose(model.project(points), np.stack([uu, vv], 1), atol=1e-6)  # px
    origins, _ = model.unproject(np.stack([uu, vv], 1).astype(float))
    np.testing.assert_allclose(np.linalg.norm(points - origins, axis=1), range_m[ok], atol=1e-9)
    assert colors is not None
    np.testing.assert_array_equal(colors, image[ok])


def test_points_from_range_step_and_rgb() -> None:
    model = hazcam_model(width=64, height=48)
    range_m = np.full((48, 64), 2.0)
    rgb = np.random.default_rng(2).random((48, 64, 3))
    points, colors = points_from_range(model, range_m, rgb, step=4)
    assert points.shape == (12 * 16, 3)
    assert colors is not None
    np.testing.assert_array_equal(colors, rgb[::4, ::4].reshape(-1, 3))
    np.testing.assert_allclose(model.project(points)[1], [4.0, 0.0], atol=1e-6)


@pytest.mark.parametrize(
    ("range_shape", "image_shape", "step", "match"),
    [
        ((48, 63), None, 1, r"range_m: expected the model's image size \(48, 64\)"),
        ((48, 64), (48, 64, 2), 1, "image: expected shape"),
        ((48, 64), (47, 64), 1, "image: expected shape"),
        ((48, 64), None, 0, "step: expected a positive integer"),
        ((48, 64), None, 1.5, "step: expected a positive integer"),
    ],
)
def test_points_from_range_bad_input(
    range_shape: tuple[int, int], image_shape: tuple[int, ...] | None, step: object, match: str
) -> None:
    model = hazcam_model(width=64, height=48)
    image = None if image_shape is None else np.zeros(image_shape)
    with pytest.raises(ShapeError, match=match):
        points_from_range(model, np.ones(range_shape), image, step=step)  # type: ignore[arg-type]


def test_box_mask() -> None:
    rng = np.random.default_rng(3)
    p = rng.uniform(-2.0, 2.0, (1000, 3))
    inside = box_mask(p, [-1, -1, -1], [1, 0.5, 1], margin_m=0.25)
    expected = (np.abs(p[:, [0, 2]]) <= 1.25).all(1) & (p[:, 1] >= -1.25) & (p[:, 1] <= 0.75)
    np.testing.assert_array_equal(inside, expected)
