"""A traverse view with an injected body-extrinsic error (rovertrack/handoff/calib_error.py)."""

from __future__ import annotations

import numpy as np

from rovertrack.calib.base import CameraModel
from rovertrack.datasets import Traverse
from rovertrack.handoff.calib_error import with_body_extrinsic_error


def _centre(model: CameraModel) -> np.ndarray:
    W, H = model.image_size
    o, _ = model.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
    return np.asarray(o)


def test_logged_body_cameras_move_rigidly_true_ones_stay(small: Traverse) -> None:
    bad = with_body_extrinsic_error(small, angle_deg=1.0, translation_m=0.02, seed=4)
    cap = next(c for c in small.captures if c.camera == "hazcam_front_left")
    cap_r = small.capture(cap.frame, "hazcam_front_right")
    logged, true = bad.camera_model(cap, "rover"), bad.camera_model(cap, "rover", "true")
    orig = small.camera_model(cap, "rover")
    X = np.array([1.0, 0.0, 0.0])
    assert np.allclose(true.project(X), orig.project(X), atol=1e-9)
    shift = float(np.hypot(*(logged.project(X) - orig.project(X))))
    assert 1.0 < shift < 30.0  # px at 256 px (~120 deg): 1 deg and 2 cm at ~1 m
    # The pair moved as one body: its baseline is the same.
    b_logged = _centre(bad.camera_model(cap_r, "rover")) - _centre(logged)
    b_true = _centre(small.camera_model(cap_r, "rover")) - _centre(orig)
    assert np.isclose(np.linalg.norm(b_logged), np.linalg.norm(b_true), atol=1e-9)
    # The mast is untouched, and so is the traverse the view was made from.
    mast = next(c for c in small.captures if c.camera == "mast_left")
    assert np.allclose(
        bad.camera_model(mast).project(X * 3), small.camera_model(mast).project(X * 3)
    )
    d = bad.T_rover_err
    angle = np.degrees(np.arccos((np.trace(d[:3, :3]) - 1) / 2))
    assert np.isclose(angle, 1.0, atol=1e-9)
