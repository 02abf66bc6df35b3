"""The geometric handoff and its covariance (rovertrack/handoff/geometric.py)."""

from __future__ import annotations

import numpy as np

from rovertrack.handoff.geometric import calibration_covariance, geometric_handoff, search_half_size
from rovertrack.pointing import predict_pixel
from rovertrack.sim.rover import default_rig


def _rot(v: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_rotvec(v).as_matrix())


def test_calibration_covariance_matches_monte_carlo() -> None:
    rig = default_rig()
    cam = rig.camera_in("hazcam_front_left")
    X = np.array([1.0, 0.1, 0.0])  # on the ground 1 m ahead (rover frame, z down)
    s_r, s_t = np.radians(1.0), 0.02
    cov = calibration_covariance(cam, X, sigma_rad=s_r, sigma_m=s_t)
    W, H = cam.image_size
    c, _ = cam.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
    rng = np.random.default_rng(0)
    px = []
    for _ in range(3000):
        R, t = _rot(rng.normal(0.0, s_r, 3)), rng.normal(0.0, s_t, 3)
        # the camera moved by (R about its centre, t): the point as the moved camera sees it
        Xm = R.T @ (X - c - t) + c
        px.append(cam.project(Xm))
    mc = np.cov(np.asarray(px).T)
    assert np.allclose(np.sqrt(np.diag(cov)), np.sqrt(np.diag(mc)), rtol=0.08)  # px


def test_geometric_handoff_is_the_projection_with_a_wider_covariance() -> None:
    rig = default_rig()
    T = np.eye(4)
    T[:3, 3] = [2.0, -1.0, 0.0]
    X_world = np.array([3.0, -0.9, 0.0])
    cov_t = np.eye(3) * 1e-6
    bare = predict_pixel(rig, "hazcam_front_left", X_world, T, None, target_cov=cov_t)
    g = geometric_handoff(rig, "hazcam_front_left", X_world, T, target_cov=cov_t)
    cam = rig.camera_in("hazcam_front_left")
    assert g.ok and np.allclose(g.pixel, cam.project(X_world - T[:3, 3]), atol=1e-9)
    assert np.allclose(g.pixel, bare.pixel)
    assert np.all(np.diag(g.cov_px) > 10.0 * np.diag(bare.cov_px))
    off = geometric_handoff(rig, "hazcam_front_left", X_world, T, target_cov=cov_t,
                            extrinsic_sigma_rad=0.0, extrinsic_sigma_m=0.0)  # fmt: skip
    assert np.allclose(off.cov_px, bare.cov_px)
    hu, hv = search_half_size(g, n_sigma=3.0, min_px=8.0, max_px=200.0)
    assert np.isclose(hu, 3.0 * np.sqrt(g.cov_px[0, 0])) and 8.0 <= hv <= 200.0


def test_a_target_off_the_image_is_a_failed_prior() -> None:
    from rovertrack.pointing import Prediction

    rig = default_rig()
    g = geometric_handoff(rig, "hazcam_front_left", [-3.0, 0.0, 0.0], np.eye(4))
    assert not g.ok and g.status in ("outside_image", "behind_camera", "not_projectable")
    nan = Prediction("behind_camera", "behind", np.full(2, np.nan), np.full((2, 2), np.nan), "c")
    assert search_half_size(nan, max_px=150.0) == (150.0, 150.0)
