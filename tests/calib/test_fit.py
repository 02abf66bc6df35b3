"""Tests of rovertrack.calib.fit: an OpenCV pinhole model fitted to any camera model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rovertrack.calib.fit import fit_pinhole
from rovertrack.calib.move import camera_pose
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError
from rovertrack.geometry import R_from_rpy
from rovertrack.sim.rover import hazcam_model, navcam_model

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


def _distorted_pinhole() -> PinholeModel:
    T = np.eye(4)
    T[:3, :3] = R_from_rpy([0.3, -0.2, 1.1])
    T[:3, 3] = [0.5, -0.1, -1.4]
    return PinholeModel(
        420.0, 418.0, 330.5, 236.25,
        distortion=(-0.21, 0.04, 1e-3, -5e-4, -0.003),
        width=640, height=480, T_frame_from_cam=T, frame="rover",
    )  # fmt: skip


def test_fit_recovers_a_pinhole_models_parameters() -> None:
    truth = _distorted_pinhole()
    fit = fit_pinhole(truth, grid=24)
    m = fit.model
    assert fit.rms_px < 1e-6 and fit.max_px < 1e-5
    assert fit.n_left_out == 0 and fit.n_points == 24 * 24 and fit.grid_shape == (24, 24)
    np.testing.assert_allclose([m.fx, m.fy, m.cx, m.cy], [420.0, 418.0, 330.5, 236.25], atol=1e-6)
    np.testing.assert_allclose(m.distortion_coefficients, truth.distortion_coefficients, atol=1e-7)
    np.testing.assert_allclose(m.T_frame_from_cam, truth.T_frame_from_cam, atol=1e-9)
    assert m.frame == "rover" and m.image_size == (640, 480)


def test_fit_of_a_cahvor_navcam_is_sub_hundredth_of_a_pixel() -> None:
    nav = navcam_model(width=256, height=256)
    fit = fit_pinhole(nav)
    assert fit.rms_px < 0.01 and fit.max_px < 0.02
    # The residual is what the fitted model really does: reproject independently.
    px = nav.pixel_grid(step=7.0)
    o, d = nav.unproject(px)
    err = np.linalg.norm(fit.model.project(o + 3.0 * d) - px, axis=1)
    assert float(np.max(err)) < 0.05


def test_rational_model_fits_a_wide_cahvore_hazcam_better() -> None:
    haz = hazcam_model(width=256, height=256)
    plumb = fit_pinhole(haz, distortion="plumb_bob")
    rational = fit_pinhole(haz, distortion="rational_polynomial")
    assert rational.model.distortion_coefficients.size == 8
    assert rational.rms_px < 0.5 < plumb.rms_px  # 124 deg lens: 5 coefficients cannot hold it
    assert rational.n_left_out <= plumb.n_left_out


@pytest.mark.skipif(not REAL.exists(), reason="../shared/data/real is absent")
def test_fit_of_the_real_msl_navcam() -> None:
    from rovertrack.calib.io import read_camera_model

    cam = read_camera_model(REAL / "msl" / "NRB_701383954RAS_F0933408NCAM00200M1.IMG")
    fit = fit_pinhole(cam)
    assert fit.model.frame == "ROVER_NAV_FRAME"
    assert fit.rms_px < 0.02 and fit.max_px < 0.05
    np.testing.assert_allclose(fit.model.T_frame_from_cam[:3, 3], camera_pose(cam)[:3, 3], atol=0)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"distortion": "fisheye"}, r"distortion: expected one of"),
        ({"grid": 2}, r"grid: expected an integer >= 4"),
        ({"range_m": -1.0}, r"range_m: expected a positive distance"),
        ({"max_angle_deg": 95.0}, r"max_angle_deg: expected an angle in \(0, 90\)"),
        ({"max_angle_deg": 1e-3}, r"only \d+ of 4096 grid pixels have rays within"),
    ],
)
def test_fit_refuses_bad_input(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        fit_pinhole(navcam_model(width=128, height=128), **kwargs)  # type: ignore[arg-type]
