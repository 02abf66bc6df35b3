"""The target surface: a range-weighted plane fit, its normal and covariances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.placement.surface import fit_surface

CAM = np.array([0.55, 0.0, -0.55])  # a hazard camera, rover frame (z down)


def _patch(rng: np.random.Generator, normal: np.ndarray, centre: np.ndarray, sigma_m: float):
    """Points of a plane patch seen from CAM, each moved along its ray by N(0, sigma)."""
    t1 = np.cross(normal, [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    ab = rng.uniform(-0.05, 0.05, (400, 2))
    P = centre + ab[:, :1] * t1 + ab[:, 1:] * t2
    rays = (P - CAM) / np.linalg.norm(P - CAM, axis=1, keepdims=True)
    return P + rng.normal(0.0, sigma_m, (len(P), 1)) * rays


def test_plane_fit_recovers_position_and_normal_with_consistent_covariance() -> None:
    rng = np.random.default_rng(0)
    tilt = math.radians(20.0)
    n_true = np.array([math.sin(tilt), 0.0, -math.cos(tilt)])  # up, tilted towards +x
    centre = np.array([1.0, 0.05, -0.02])
    ray = (centre - CAM) / np.linalg.norm(centre - CAM)
    normals, positions, covs_n, covs_p = [], [], [], []
    for _ in range(60):
        P = _patch(rng, n_true, centre, 0.002)
        est = fit_surface(P, np.full(len(P), 0.002), CAM, ray, pixel_sigma_rad=0.0)
        assert est.ok and est.n_points == 400
        normals.append(est.normal)
        positions.append(est.position)
        covs_n.append(est.cov_normal)
        covs_p.append(est.cov_position)
    normals_a, positions_a = np.array(normals), np.array(positions)
    # Normal within 1 degree, pointing to the camera's side (up); position within 2 mm.
    ang = np.degrees(np.arccos(np.clip(normals_a @ n_true, -1, 1)))
    assert ang.max() < 1.0
    assert np.linalg.norm(positions_a - centre, axis=1).max() < 0.002
    # The predicted spread matches the Monte-Carlo one within a factor 1.5.
    mc_n = float(np.trace(np.cov(normals_a.T)))
    pred_n = float(np.mean([np.trace(c) for c in covs_n]))
    assert 1 / 1.5 < pred_n / mc_n < 1.5
    mc_p = float(np.trace(np.cov(positions_a.T)))
    pred_p = float(np.mean([np.trace(c) for c in covs_p]))
    assert 1 / 1.5 < pred_p / mc_p < 1.5


def test_covariance_grows_with_range_noise_and_pixel_sigma() -> None:
    rng = np.random.default_rng(1)
    n_true = np.array([0.0, 0.0, -1.0])
    centre = np.array([1.0, 0.0, 0.0])
    ray = (centre - CAM) / np.linalg.norm(centre - CAM)
    P = _patch(rng, n_true, centre, 0.001)
    small = fit_surface(P, np.full(len(P), 0.001), CAM, ray)
    large = fit_surface(P, np.full(len(P), 0.004), CAM, ray)
    assert np.trace(large.cov_position) > 4 * np.trace(small.cov_position)
    wide = fit_surface(P, np.full(len(P), 0.001), CAM, ray, pixel_sigma_rad=0.005)
    assert np.trace(wide.cov_position) > np.trace(small.cov_position) + 2 * (0.005 * 0.7) ** 2


def test_failures_and_bad_input() -> None:
    ray = np.array([0.0, 0.0, 1.0])
    few = fit_surface(np.zeros((5, 3)), np.ones(5), CAM, ray)
    assert few.status == "failed" and few.reason == "too_few_points"
    assert np.all(np.isnan(few.position))
    rng = np.random.default_rng(2)
    P = _patch(rng, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), 0.001)
    grazing = fit_surface(P, np.full(len(P), 0.001), CAM, np.array([1.0, 0.0, 0.0]))
    assert grazing.reason == "ray_parallel_to_surface"
    with pytest.raises(ShapeError, match="points, sigmas_m"):
        fit_surface(np.zeros((5, 2)), np.ones(5), CAM, ray)
    with pytest.raises(ShapeError, match="ray_origin"):
        fit_surface(np.zeros((5, 3)), np.ones(5), [0, 0], ray)
    assert fit_surface(P, np.full(len(P), 0.001), CAM, [0.6, 0, 0.8]).to_dict()["status"] == "ok"
