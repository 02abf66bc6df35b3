"""The Open3D side: pyramids, the coarse-to-fine schedule and its step check, evaluation."""

from __future__ import annotations

import numpy as np

from rovertrack.geometry.se3 import T_from_rotvec_t
from rovertrack.registration import _open3d as o3r


def _level(n: int, rng: np.random.Generator) -> o3r.Level:
    points = rng.uniform(-0.5, 0.5, (n, 3)) * [1.0, 1.0, 0.01]
    return o3r.pyramid(points, None, (0.01,), np.array([0.0, 0.0, 1.0]))[0]


def test_small_levels_run_on_a_finer_one_and_worse_steps_are_refused() -> None:
    rng = np.random.default_rng(0)
    levels = [_level(n, rng) for n in (1000, 100, 20)]
    distances = (0.02, 0.04, 0.08)
    calls: list[tuple[int, float]] = []

    def step(k: int, d: float, T: np.ndarray) -> np.ndarray:
        calls.append((k, d))
        shift = 1.0 if d == distances[-1] else 0.003  # the first (largest) step loses every pair
        return T_from_rotvec_t([0.0, 0.0, 0.0], [shift, 0.0, 0.0]) @ T

    T = o3r._coarse_to_fine(levels, levels, np.eye(4), distances, step,
                            min_level_points=500, keep_fraction=0.95)  # fmt: skip
    assert calls == [(0, 0.08), (0, 0.04), (0, 0.02)]  # levels 2 and 1 are too small
    np.testing.assert_allclose(T[:3, 3], [0.006, 0.0, 0.0], atol=1e-12)  # 1 m step refused

    calls.clear()
    o3r._coarse_to_fine(levels, levels, np.eye(4), distances, step,
                        min_level_points=50, keep_fraction=0.95)  # fmt: skip
    assert calls == [(1, 0.08), (1, 0.04), (0, 0.02)]


def test_motion_and_evaluate() -> None:
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.0, 1.0, (200, 3))
    T = T_from_rotvec_t([0.0, 0.0, 0.1], [0.0, 0.0, 0.0])
    expected = np.max(np.linalg.norm(p @ T[:3, :3].T - p, axis=1))
    assert abs(o3r.motion(p, np.eye(4), T) - expected) < 1e-12

    a = o3r.pyramid(p, None, (0.001,), np.array([0.0, 0.0, 1.0]))[0]
    ev = o3r.evaluate(a, a, np.eye(4), 0.01)
    assert ev["fitness_source"] == ev["fitness_target"] == 1.0 and ev["rmse_source"] < 1e-12
    far = T_from_rotvec_t([0.0, 0.0, 0.0], [10.0, 0.0, 0.0])
    ev = o3r.evaluate(a, a, far, 0.01)
    assert ev["pairs_source"] == 0 and np.isnan(ev["rmse_source"])


def test_pyramid_normals_face_up() -> None:
    rng = np.random.default_rng(2)
    p = np.column_stack([rng.uniform(-1, 1, (5000, 2)), 0.001 * rng.standard_normal(5000)])
    up = np.array([0.0, 0.0, -1.0])
    levels = o3r.pyramid(p, None, (0.02, 0.04), up, normals_at=(1,))
    assert not levels[0].cloud.has_normals()
    n = np.asarray(levels[1].cloud.normals)
    assert len(levels[1]) < len(levels[0]) and np.all(n @ up > 0.9)
