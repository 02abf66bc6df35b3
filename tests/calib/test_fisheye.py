"""FisheyeModel against cv2.fisheye, its round trips, domain, Jacobian and files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rovertrack.calib import FisheyeModel, PinholeModel, read_camera_model, write_camera_model
from rovertrack.errors import CalibrationError, ShapeError
from rovertrack.geometry import make_T

D = (0.02, -0.004, 0.0006, -0.00003)


def _cam(**kw: object) -> FisheyeModel:
    args: dict[str, object] = {"skew": 0.4, "distortion": D, "width": 640, "height": 480}
    args.update(kw)
    return FisheyeModel(260.0, 262.0, 321.0, 238.5, **args)  # type: ignore[arg-type]


def _front_points(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    p = rng.normal(size=(n, 3))
    p[:, 2] = np.abs(p[:, 2]) + 0.2
    return p * rng.uniform(0.5, 20.0, size=(n, 1))


def test_project_matches_cv2_fisheye() -> None:
    rng = np.random.default_rng(0)
    cam = _cam()
    p = _front_points(rng)
    ref, _ = cv2.fisheye.projectPoints(
        p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, np.array(D).reshape(4, 1),
        alpha=cam.skew / cam.fx,
    )  # fmt: skip
    assert np.max(np.abs(cam.project(p) - ref.reshape(-1, 2))) < 1e-9  # px


def test_unproject_matches_cv2_undistort() -> None:
    rng = np.random.default_rng(1)
    cam = _cam(skew=0.0)
    uv = rng.uniform([0.0, 0.0], [639.0, 479.0], size=(100, 2))
    _, d = cam.unproject(uv)
    ref = cv2.fisheye.undistortPoints(
        uv.reshape(-1, 1, 2), cam.K, np.array(D).reshape(4, 1),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14),
    ).reshape(-1, 2)  # fmt: skip
    assert np.max(np.abs(d[:, :2] / d[:, 2:] - ref)) < 1e-8


def test_round_trip_and_pose() -> None:
    rng = np.random.default_rng(2)
    T = make_T(cv2.Rodrigues(np.array([0.1, -0.3, 0.2]))[0], [0.5, -0.2, 1.0])
    cam = _cam(T_frame_from_cam=T, frame="rover")
    p_cam = _front_points(rng)
    p = p_cam @ T[:3, :3].T + T[:3, 3]
    uv = cam.project(p)
    o, d = cam.unproject(uv)
    assert np.allclose(o, T[:3, 3])
    dist = np.linalg.norm(p - o, axis=1)
    assert np.max(np.abs(o + dist[:, None] * d - p)) < 1e-9  # m
    moved = cam.transformed(np.linalg.inv(T), frame="cam")
    assert moved.frame == "cam"
    assert np.max(np.abs(moved.project(p_cam) - uv)) < 1e-9


def test_sees_past_ninety_degrees() -> None:
    cam = FisheyeModel(200.0, 200.0, 511.5, 511.5, width=1024, height=1024)  # equidistant
    uv = cam.project([[1.0, 0.0, -0.2], [0.0, 0.0, -1.0]])
    theta = np.pi / 2 + np.arctan(0.2)
    assert uv[0].tolist() == pytest.approx([511.5 + 200.0 * theta, 511.5], abs=1e-9)
    assert np.all(np.isnan(uv[1]))  # straight behind: theta = pi is outside the domain
    _, d = cam.unproject(uv[:1])
    assert d[0, 2] < 0.0


def test_domain_ends_where_theta_d_folds() -> None:
    cam = _cam(distortion=(-0.2, 0.0, 0.0, 0.0))  # d theta_d / d theta = 1 - 0.6 theta^2
    assert cam.theta_limit == pytest.approx(np.sqrt(1 / 0.6), rel=1e-12)
    inside = np.tan(0.99 * cam.theta_limit)
    outside = np.tan(1.01 * cam.theta_limit)
    uv = cam.project([[inside, 0.0, 1.0], [outside, 0.0, 1.0]])
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1]))
    td_max = cam.theta_limit * (1 - 0.2 * cam.theta_limit**2)
    _, d = cam.unproject([[cam.cx + cam.fx * td_max * 1.001, cam.cy]])
    assert np.all(np.isnan(d))


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    cam = _cam(T_frame_from_cam=make_T(np.eye(3), [0.1, 0.0, 0.0]))
    p = np.vstack([_front_points(rng, 50), [[0.1, 0.0, 2.0]]])  # the last one on the axis
    _, jac = cam.project_jacobian(p)
    eps = 1e-6
    num = np.stack(
        [(cam.project(p + eps * e) - cam.project(p - eps * e)) / (2 * eps) for e in np.eye(3)],
        axis=-1,
    )
    scale = np.max(np.abs(num), axis=(1, 2), keepdims=True)
    assert np.max(np.abs(jac - num) / scale) < 1e-6


def test_linearized() -> None:
    cam = _cam()
    lin = cam.linearized()
    assert isinstance(lin, PinholeModel) and not lin.has_distortion
    assert (lin.cx, lin.cy) == (319.5, 239.5)
    # every pixel of the linear image sees inside the fisheye image (no empty border)
    _, d = lin.unproject(lin.pixel_grid(step=7.0))
    uv = cam.project(d)
    assert np.all((uv >= -1e-6) & (uv <= [639 + 1e-6, 479 + 1e-6]))
    holds = cam.linearized(fov="all")
    assert holds.fx < lin.fx
    wide = FisheyeModel(150.0, 150.0, 319.5, 239.5, width=640, height=480)  # 122 deg across
    with pytest.raises(CalibrationError, match="90 degrees or more"):
        wide.linearized(fov="all")


@pytest.mark.parametrize("fmt", ["opencv_yaml", "ros_yaml"])
def test_files_round_trip(tmp_path: Path, fmt: str) -> None:
    pose = make_T(np.eye(3), [0.0, 0.1, 0.0]) if fmt == "opencv_yaml" else np.eye(4)
    cam = _cam(T_frame_from_cam=pose, frame="rover" if fmt == "opencv_yaml" else None)
    path = write_camera_model(cam, tmp_path / "cam.yaml", format=fmt)
    back = read_camera_model(path)
    assert isinstance(back, FisheyeModel)
    assert back.parameters() == cam.parameters()
    assert back.frame == cam.frame
    text = path.read_text()
    assert ("equidistant" if fmt == "ros_yaml" else "distortion_model: fisheye") in text
    if fmt == "opencv_yaml":  # cv2 reads the file too
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        assert np.array_equal(fs.getNode("distortion_coefficients").mat().ravel(), D)


def test_files_refused(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"m\.cahv: .*not a FISHEYE model"):
        write_camera_model(_cam(), tmp_path / "m.cahv")
    bad = write_camera_model(_cam(), tmp_path / "cam.yaml", format="ros_yaml").read_text()
    (tmp_path / "bad.yaml").write_text(
        bad.replace(
            "cols: 4\n  data: [0.02, -0.004, 0.0006, -3.0e-05]", "cols: 3\n  data: [0.1, 0, 0]"
        )
    )
    with pytest.raises(CalibrationError, match="equidistant takes 4 coefficients, got 3"):
        read_camera_model(tmp_path / "bad.yaml")


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"distortion": (0.1, 0.2)}, "distortion: expected 4 fisheye coefficients"),
        ({"distortion": (0.1, np.nan, 0, 0)}, "distortion: expected finite numbers"),
        ({"width": 0}, "image size"),
        ({"T_frame_from_cam": np.zeros((4, 4))}, "T_frame_from_cam"),
    ],
)
def test_bad_parameters(kw: dict[str, object], message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        _cam(**kw)
    with pytest.raises(CalibrationError, match="fx: expected a positive focal length"):
        FisheyeModel(-1.0, 1.0, 0.0, 0.0, width=4, height=4)


def test_bad_shapes() -> None:
    with pytest.raises(ShapeError, match=r"points: expected shape \(\.\.\., 3\)"):
        _cam().project([[1.0, 2.0]])
