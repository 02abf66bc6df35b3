"""register(): recovery of injected offsets between simulated handoff clouds, failures as values."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.errors import ConfigError, ShapeError
from rovertrack.geometry.se3 import T_from_rotvec_t, apply, invert, relative_error
from rovertrack.registration import RegistrationResult, register
from tests.registration.conftest import HandoffClouds

MAX_ANGLE_DEG = 0.1
MAX_SHIFT_M = 0.005


def offset(deg: float, metres: float, rng: np.random.Generator) -> np.ndarray:
    """A rigid offset of the given size about a random axis, along a random direction."""
    axis = rng.standard_normal(3)
    shift = rng.standard_normal(3)
    return T_from_rotvec_t(
        np.radians(deg) * axis / np.linalg.norm(axis), metres * shift / np.linalg.norm(shift)
    )


def errors(r: RegistrationResult, T_true: np.ndarray) -> tuple[float, float]:
    a, d = relative_error(r.T_target_from_source, T_true)
    return float(np.degrees(a)), float(d)


def moved_haz(h: HandoffClouds, T_target_from_source: np.ndarray) -> np.ndarray:
    """The hazcam cloud in a 'source' frame such that the true answer is the given transform."""
    return apply(invert(T_target_from_source), h.haz_points)


@pytest.mark.parametrize("method", ["point_to_plane", "colored", "auto"])
def test_recovers_2deg_5cm(handoff: HandoffClouds, method: str) -> None:
    rng = np.random.default_rng(1)
    for _ in range(2):
        T_true = offset(2.0, 0.05, rng)
        r = register(
            moved_haz(handoff, T_true), handoff.mast_points, method=method,  # type: ignore[arg-type]
            source_colors=handoff.haz_colors, target_colors=handoff.mast_colors,
        )  # fmt: skip
        angle, shift = errors(r, T_true)
        assert angle < MAX_ANGLE_DEG, r.summary()
        assert shift < MAX_SHIFT_M, r.summary()
        assert r.status == "ok" and r.reason == ""
        assert r.fitness > 0.9
        assert r.inlier_rmse_m < 0.01  # m
        if method == "auto":  # a good prior: no global search
            assert r.method == "point_to_plane" and "global" not in r.timings_ms


def test_uses_the_prior(handoff: HandoffClouds) -> None:
    """Source in a frame 90 deg and 1 m away, with a prior 2 deg / 5 cm off the truth."""
    rng = np.random.default_rng(2)
    T_true = T_from_rotvec_t([0.0, 0.0, np.pi / 2], [1.0, -0.5, 0.2])
    T_init = offset(2.0, 0.05, rng) @ T_true
    r = register(
        moved_haz(handoff, T_true), handoff.mast_points,
        T_target_from_source_init=T_init, method="point_to_plane",
    )  # fmt: skip
    angle, shift = errors(r, T_true)
    assert angle < MAX_ANGLE_DEG and shift < MAX_SHIFT_M, r.summary()
    assert r.prior_fitness < r.fitness


@pytest.mark.parametrize("method", ["fpfh_ransac", "auto"])
def test_poor_prior_15deg_30cm(handoff: HandoffClouds, method: str) -> None:
    rng = np.random.default_rng(3)
    for _ in range(2 if method == "fpfh_ransac" else 1):
        T_true = offset(15.0, 0.3, rng)
        r = register(moved_haz(handoff, T_true), handoff.mast_points, method=method, seed=0)  # type: ignore[arg-type]
        angle, shift = errors(r, T_true)
        assert angle < MAX_ANGLE_DEG and shift < MAX_SHIFT_M, r.summary()
        assert r.status == "ok"
        assert r.prior_fitness < 0.5 < r.fitness
        assert "global" in r.timings_ms


def test_seeded_global_search_repeats(handoff: HandoffClouds) -> None:
    T_true = offset(15.0, 0.3, np.random.default_rng(4))
    src = moved_haz(handoff, T_true)
    a = register(src, handoff.mast_points, method="fpfh_ransac", seed=7)
    b = register(src, handoff.mast_points, method="fpfh_ransac", seed=7)
    angle, shift = relative_error(a.T_target_from_source, b.T_target_from_source)
    assert np.degrees(angle) < 0.01 and shift < 1e-4  # deg, m


def test_nan_rows_are_dropped(handoff: HandoffClouds) -> None:
    rng = np.random.default_rng(5)
    T_true = offset(2.0, 0.05, rng)
    src = moved_haz(handoff, T_true)
    src[rng.random(len(src)) < 0.2] = np.nan
    colors = handoff.haz_colors.copy()
    colors[:100] = np.nan
    r = register(src, handoff.mast_points, source_colors=colors, target_colors=handoff.mast_colors,
                 method="colored")  # fmt: skip
    angle, shift = errors(r, T_true)
    assert angle < MAX_ANGLE_DEG and shift < MAX_SHIFT_M, r.summary()


def test_disjoint_clouds_no_overlap(handoff: HandoffClouds) -> None:
    far = handoff.mast_points + np.array([5.0, 0.0, 0.0])
    r = register(far, handoff.mast_points)
    assert (r.status, r.reason) == ("failed", "no_overlap")
    assert r.fitness == 0.0 and r.correspondences == 0
    np.testing.assert_array_equal(r.T_target_from_source, np.eye(4))


def test_neighbouring_clouds_low_fitness(handoff: HandoffClouds) -> None:
    """Hazcam ground reaching just into the mast footprint: a thin strip in common."""
    x_max = handoff.mast_points[:, 0].max()
    x = handoff.haz_points[:, 0]
    beyond = handoff.haz_points[(x > x_max - 0.1) & (x < x_max + 0.4)]
    r = register(beyond, handoff.mast_points, method="point_to_plane")
    assert r.status == "poor"
    assert "low_fitness" in r.reason
    assert r.fitness < 0.5


def test_too_few_points(handoff: HandoffClouds) -> None:
    r = register(handoff.mast_points[:10], handoff.mast_points)
    assert (r.status, r.reason) == ("failed", "too_few_points")
    r = register(np.full((1000, 3), np.nan), handoff.mast_points)
    assert (r.status, r.reason, r.n_source) == ("failed", "too_few_points", 0)


def test_bad_shapes_name_the_argument() -> None:
    pts = np.random.default_rng(6).random((100, 3))
    with pytest.raises(ShapeError, match=r"source_points: expected shape \(N, 3\), got \(100, 2\)"):
        register(pts[:, :2], pts)
    with pytest.raises(ShapeError, match="target_points"):
        register(pts, pts[None])
    with pytest.raises(ShapeError, match="target_colors"):
        register(pts, pts, source_colors=pts[:, 0], target_colors=pts[:50, 0])
    with pytest.raises(ShapeError, match="source_colors: expected values in"):
        register(pts, pts, source_colors=2.0 * pts[:, 0], target_colors=pts[:, 0])
    with pytest.raises(ShapeError, match="T_target_from_source_init"):
        register(pts, pts, T_target_from_source_init=np.eye(4)[:3])


def test_bad_options() -> None:
    pts = np.random.default_rng(7).random((100, 3))
    with pytest.raises(ConfigError, match="method: expected one of"):
        register(pts, pts, method="icp")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="needs source_colors and target_colors"):
        register(pts, pts, method="colored", source_colors=pts[:, 0])
    with pytest.raises(ConfigError, match="voxel_m: expected a positive number"):
        register(pts, pts, voxel_m=0.0)
    with pytest.raises(ConfigError, match="min_fitness"):
        register(pts, pts, min_fitness=1.5)
    with pytest.raises(ConfigError, match="max_correspondence_m"):
        register(pts, pts, max_correspondence_m=float("nan"))


def test_high_rmse_is_poor(handoff: HandoffClouds) -> None:
    """Clouds that agree to ~5 mm, held to a 1 mm RMSE: an answer, marked poor."""
    r = register(handoff.haz_points, handoff.mast_points, max_rmse_m=0.001)
    assert (r.status, r.reason) == ("poor", "high_rmse")
    assert r.inlier_rmse_m > 0.001 and r.fitness > 0.9
