"""The predicted change of the target's image between two views (tracking/warp_prediction.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.calib import CAHV
from rovertrack.tracking.warp_prediction import plane_jacobian, predict_warp

K = np.array([[800.0, 0.0, 511.5], [0.0, 800.0, 511.5], [0.0, 0.0, 1.0]])


def camera(T_world_from_cam: np.ndarray) -> CAHV:
    return CAHV.from_intrinsics(K, T_world_from_cam, width=1024, height=1024)


def look_at(centre: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """Camera pose (x right, y down, z forward) at ``centre`` looking at ``target``."""
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = centre
    return T


def measured_warp(before: CAHV, now: CAHV, X: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Least-squares linear map between the two images of a 2 mm patch on the plane."""
    rng = np.random.default_rng(0)
    n = normal / np.linalg.norm(normal)
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    ab = rng.uniform(-1e-3, 1e-3, (50, 2))
    P = X + ab @ np.stack([e1, e2])
    pb, pn = before.project(P), now.project(P)
    db, dn = pb - before.project(X), pn - now.project(X)
    A, *_ = np.linalg.lstsq(db, dn, rcond=None)
    return np.asarray(A.T)


@pytest.mark.parametrize(
    ("after", "roll"),
    [
        (np.array([-2.0, 0.3, 1.4]), 0.0),  # closer, from the side, looking down
        (np.array([-4.0, -1.0, 1.5]), 0.3),  # a rolled camera
        (np.array([-1.2, 0.8, 1.2]), -0.2),
    ],
)
def test_prediction_matches_the_projected_patch(after: np.ndarray, roll: float) -> None:
    X = np.array([0.0, 0.0, 0.2])
    normal = np.array([-1.0, 0.2, 0.5])  # the surface's, known here
    before = camera(look_at(np.array([-9.0, 1.0, 1.5]), X))
    now = camera(look_at(after, X, roll))
    A = predict_warp(before, now, X, normal=normal)
    assert A is not None
    truth = measured_warp(before, now, X, normal)
    # relative error of the linear map (first order in a 2 mm patch)
    assert np.abs(A - truth).max() < 2e-3 * np.abs(truth).max()


def test_without_the_normal_rotations_and_approach_along_the_ray_are_exact() -> None:
    # Any camera rotation about its centre, and any move along the line of sight, map a small
    # patch the same way whatever its normal: the default (facing the first camera) is exact.
    X = np.array([0.0, 0.0, 0.2])
    normal = np.array([-1.0, 0.2, 0.5])  # the surface's, unknown to the prediction
    c0 = np.array([-9.0, 1.0, 1.5])
    before = camera(look_at(c0, X))
    along = c0 + 0.6 * (X - c0)
    turned = look_at(along, X, roll=0.3) @ np.diag([1.0, 1.0, 1.0, 1.0])
    R = turned[:3, :3]
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.05), -math.sin(0.05)],
                     [0.0, math.sin(0.05), math.cos(0.05)]])  # fmt: skip
    turned[:3, :3] = R @ tilt
    now = camera(turned)
    A = predict_warp(before, now, X)
    assert A is not None
    truth = measured_warp(before, now, X, normal)
    assert np.abs(A - truth).max() < 2e-3 * np.abs(truth).max()
    # a sideways move is where the unknown normal matters
    side = camera(look_at(np.array([-6.0, 4.0, 1.5]), X))
    A_side = predict_warp(before, side, X)
    assert A_side is not None
    assert np.abs(A_side - measured_warp(before, side, X, normal)).max() > 0.01


def test_a_pure_roll_is_a_rotation_of_the_image() -> None:
    X = np.array([0.0, 0.0, 0.0])
    centre = np.array([-5.0, 0.0, 1.0])
    before = camera(look_at(centre, X))
    now = camera(look_at(centre, X, roll=math.radians(12.0)))
    A = predict_warp(before, now, X)
    assert A is not None
    assert np.allclose(np.linalg.svd(A, compute_uv=False), 1.0, atol=1e-9)
    assert math.degrees(math.atan2(A[1, 0], A[0, 0])) == pytest.approx(-12.0, abs=1e-6)


def test_degenerate_inputs_give_none() -> None:
    X = np.array([0.0, 0.0, 0.0])
    before = camera(look_at(np.array([-5.0, 0.0, 1.0]), X))
    behind = camera(look_at(np.array([5.0, 0.0, 1.0]), np.array([10.0, 0.0, 1.0])))
    assert predict_warp(before, behind, X) is None  # not in front of the second camera
    assert predict_warp(before, before, X, normal=[0.0, 0.0, 0.0]) is None
    J = plane_jacobian(before, X, [1.0, 0.0, 0.0])
    assert J.shape == (2, 2) and np.all(np.isfinite(J))
