"""Tests of rovertrack.calib.formats.opencv_yaml, with files cv2.FileStorage writes and reads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from rovertrack.calib.formats.opencv_yaml import (
    format_opencv_yaml,
    looks_like_opencv_yaml,
    parse_opencv_yaml,
)
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError
from tests.support.mutations import mutated

K = np.array([[500.0, 0.0, 319.5], [0.0, 505.0, 239.5], [0.0, 0.0, 1.0]])
D5 = np.array([-0.3, 0.1, 1e-5, -1.25e-3, -0.02])
D14 = np.array(
    [-0.3, 0.1, 1e-3, -2e-3, -0.02, 0.01, 0.002, 0.001, 1e-3, 2e-4, -1e-3, 3e-4, 0.02, -0.03]
)


def T_example() -> np.ndarray:
    R, _ = cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.5, -0.2, 1.5]
    return T


def cv2_file(tmp_path: Path, entries: dict[str, Any], name: str = "cam.yaml") -> str:
    """The text cv2.FileStorage writes for ``entries``."""
    path = tmp_path / name
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()
    return path.read_text()


def cv2_read(tmp_path: Path, text: str) -> cv2.FileStorage:
    path = tmp_path / "ours.yaml"
    path.write_text(text)
    return cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)


# ------------------------------------------------------------- reading cv2 files
def test_reads_calibrate_camera_output(tmp_path: Path) -> None:
    text = cv2_file(
        tmp_path,
        {
            "calibration_time": "Fri Dec 13 09:12:00 2024",
            "nframes": 20,
            "image_width": 640,
            "image_height": 480,
            "flags": 0,
            "camera_matrix": K,
            "distortion_coefficients": D5.reshape(-1, 1),
            "avg_reprojection_error": 0.21,
        },
    )
    assert looks_like_opencv_yaml(text)
    cam = parse_opencv_yaml(text, source="cam.yaml")
    assert np.array_equal(cam.K, K)
    assert np.array_equal(cam.distortion_coefficients, D5)
    assert cam.image_size == (640, 480)
    assert np.array_equal(cam.T_frame_from_cam, np.eye(4))
    assert cam.frame is None


@pytest.mark.parametrize(
    ("k_key", "d_key", "size"),
    [
        ("K", "D", {"image_size": (640, 480)}),
        ("cameraMatrix", "distCoeffs", {"imageSize": (640, 480)}),
    ],
)
def test_reads_aliases_and_size_matrix(
    tmp_path: Path, k_key: str, d_key: str, size: dict[str, Any]
) -> None:
    # cv2 writes a cv::Size as a 2x1 matrix; float32 matrices have dt "f".
    text = cv2_file(tmp_path, {k_key: K.astype(np.float32), d_key: D14.reshape(1, -1), **size})
    cam = parse_opencv_yaml(text, source="cam.yaml")
    assert np.array_equal(cam.K, K.astype(np.float32).astype(np.float64))
    assert np.array_equal(cam.distortion_coefficients, D14)
    assert cam.image_size == (640, 480)


def test_reads_old_header_and_size_list() -> None:
    text = (
        "%YAML:1.0\n"
        "image_size: [ 640, 480 ]\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 0\n   cols: 0\n   dt: d\n   data: []\n"
    )
    cam = parse_opencv_yaml(text, source="cam.yaml")
    assert cam.image_size == (640, 480)
    assert cam.n_distortion == 0


def test_reads_extrinsics_r_t(tmp_path: Path) -> None:
    T_frame_from_cam = T_example()
    T_cam_from_frame = np.linalg.inv(T_frame_from_cam)
    text = cv2_file(
        tmp_path,
        {
            "image_width": 640,
            "image_height": 480,
            "camera_matrix": K,
            "distortion_coefficients": D5,
            "R": T_cam_from_frame[:3, :3],
            "T": T_cam_from_frame[:3, 3:],
        },
    )
    cam = parse_opencv_yaml(text, source="cam.yaml")
    assert np.allclose(cam.T_frame_from_cam, T_frame_from_cam, atol=1e-12)
    # The pose means what OpenCV means: P_cam = R P_frame + T, so projectPoints agrees.
    rng = np.random.default_rng(0)
    p_cam = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(2.0, 5.0, 50)])
    p = p_cam @ T_frame_from_cam[:3, :3].T + T_frame_from_cam[:3, 3]
    rvec, _ = cv2.Rodrigues(T_cam_from_frame[:3, :3])
    ref, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, T_cam_from_frame[:3, 3], K, D5)
    assert np.max(np.abs(cam.project(p) - ref.reshape(-1, 2))) < 1e-9  # px


# ------------------------------------------------------------- writing
@pytest.mark.parametrize("n", [0, 4, 5, 8, 12, 14])
def test_round_trip_is_exact(n: int) -> None:
    cam = PinholeModel(
        500.123456789,
        505.0,
        319.5,
        239.25,
        skew=0.125,
        distortion=D14[:n],
        width=640,
        height=480,
        T_frame_from_cam=T_example(),
        frame="ROVER_NAV_FRAME",
    )
    back = parse_opencv_yaml(format_opencv_yaml(cam), source="cam.yaml")
    assert np.array_equal(back.K, cam.K)
    assert back.n_distortion == n
    assert np.array_equal(back.distortion, cam.distortion)
    assert np.array_equal(back.T_frame_from_cam, cam.T_frame_from_cam)
    assert back.frame == "ROVER_NAV_FRAME"
    assert back.image_size == (640, 480)


def test_cv2_reads_what_we_write(tmp_path: Path) -> None:
    d = np.array([1e-5, -2.5e-17, 3.0e20, 0.1, -0.02])
    cam = PinholeModel(
        500.0,
        505.0,
        319.5,
        239.5,
        distortion=d,
        width=1024,
        height=768,
        T_frame_from_cam=T_example(),
        frame="mast",
    )
    text = format_opencv_yaml(cam)
    assert text.startswith("%YAML:1.0\n")
    assert looks_like_opencv_yaml(text)
    fs = cv2_read(tmp_path, text)
    assert fs.isOpened()
    assert np.array_equal(fs.getNode("camera_matrix").mat(), cam.K)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat(), d.reshape(1, -1))
    assert fs.getNode("image_width").real() == 1024
    assert fs.getNode("image_height").real() == 768
    assert fs.getNode("frame").string() == "mast"
    assert np.array_equal(fs.getNode("T_frame_from_cam").mat(), cam.T_frame_from_cam)
    fs.release()


def test_identity_pose_and_no_frame_are_not_written() -> None:
    text = format_opencv_yaml(PinholeModel(500.0, 500.0, 319.5, 239.5, width=640, height=480))
    assert "T_frame_from_cam" not in text and "frame" not in text
    assert "rows: 0" in text
    assert parse_opencv_yaml(text, source="cam.yaml").n_distortion == 0


# ------------------------------------------------------------- malformed input
def valid_text() -> str:
    return format_opencv_yaml(
        PinholeModel(500.0, 505.0, 319.5, 239.5, distortion=D5, width=640, height=480)
    )


MATRIX = "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {data}\n"
REST = (
    "image_width: 640\nimage_height: 480\n"
    "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n"
    "   data: [ 0., 0., 0., 0. ]\n"
)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "cam.yaml: empty file"),
        ("%YAML:1.0\n---\n# nothing\n", "cam.yaml: empty file"),
        ("- 1\n- 2\n", "cam.yaml: expected a mapping at the top level, got list"),
        ("just text", "cam.yaml: expected a mapping at the top level, got str"),
        (REST, "cam.yaml: camera_matrix: missing key (or K / cameraMatrix)"),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0. ]") + REST,
            "cam.yaml: camera_matrix.data: expected 9 numbers, got 8",
        ),
        (
            MATRIX.format(data="[ 500., 0., abc, 0., 500., 239.5, 0., 0., 1. ]") + REST,
            "cam.yaml: camera_matrix.data[2]: expected a number, got 'abc'",
        ),
        (
            MATRIX.format(data="[ 500., 0., .Nan, 0., 500., 239.5, 0., 0., 1. ]") + REST,
            "cam.yaml: camera_matrix.data[2]: expected a number, got '.Nan'",
        ),
        (
            MATRIX.format(data="[ -500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]") + REST,
            "cam.yaml: camera_matrix: fx: expected a positive focal length",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 2. ]") + REST,
            "cam.yaml: camera_matrix: expected [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]",
        ),
        (
            MATRIX.replace("rows: 3", "rows: 1")
            .replace("cols: 3", "cols: 9")
            .format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST,
            "cam.yaml: camera_matrix: expected a 3x3 matrix, got 1x9",
        ),
        (
            MATRIX.replace("   dt: d\n", "").format(data="[ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]")
            + REST,
            "cam.yaml: camera_matrix.dt: missing key",
        ),
        (
            MATRIX.replace("rows: 3", "rows: yes").format(data="[ 1. ]") + REST,
            "cam.yaml: camera_matrix.rows: expected a number, got True",
        ),
        (
            MATRIX.replace("rows: 3", "rows: 3\n   rows: 3").format(data="[ 1. ]") + REST,
            "cam.yaml: line 3: invalid YAML: found duplicate key 'rows'",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5") + REST,
            "cam.yaml: line 6: invalid YAML: ",
        ),
        (
            "camera_matrix: !!opencv-sparse-matrix\n   sizes: [ 3, 3 ]\n" + REST,
            "cam.yaml: line 1: invalid YAML: could not determine a constructor",
        ),
        (
            "camera_matrix: !!opencv-nd-matrix\n   sizes: [ 3, 3, 1 ]\n   dt: d\n   data: []\n"
            + REST,
            "cam.yaml: camera_matrix.sizes: expected 1 or 2 sizes, got [3, 3, 1]",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST.replace("cols: 4", "cols: 3").replace("0., 0., 0., 0.", "0., 0., 0."),
            "cam.yaml: distortion_coefficients: distortion: expected 0, 4, 5, 8, 12 or 14",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST.replace("image_width: 640\n", ""),
            "cam.yaml: image_width: missing key",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST.replace("image_width: 640", "image_width: -640"),
            "cam.yaml: image_width: expected an integer >= 1, got -640",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST
            + "K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1. ]\n",
            "cam.yaml: camera_matrix: given twice, as camera_matrix and K",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST
            + "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            + "   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n",
            "cam.yaml: T: missing key",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST
            + "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            + "   data: [ 2., 0., 0., 0., 1., 0., 0., 0., 1. ]\n"
            + "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 0., 0. ]\n",
            "cam.yaml: R: not a rotation matrix",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST
            + "T_frame_from_cam: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n"
            + "   data: [ 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 3. ]\n",
            "cam.yaml: T_frame_from_cam: bottom row",
        ),
        (
            MATRIX.format(data="[ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]")
            + REST
            + "frame: [ a ]\n",
            "cam.yaml: frame: expected a frame name",
        ),
        ("a: 1\nb: [\x07]\n", "cam.yaml: line 2: invalid YAML: unacceptable character #x0007"),
        ("a: 2019-13-45\n", "cam.yaml: invalid YAML: "),
    ],
)
def test_malformed_input(text: str, message: str) -> None:
    with pytest.raises(CalibrationError) as info:
        parse_opencv_yaml(text, source="cam.yaml")
    assert str(info.value).startswith(message), str(info.value)


def test_truncated_file_is_an_error() -> None:
    text = valid_text()
    cut = text.index("distortion_coefficients")
    with pytest.raises(CalibrationError, match=r"cam\.yaml: distortion_coefficients: missing key"):
        parse_opencv_yaml(text[:cut], source="cam.yaml")


def test_looks_like() -> None:
    assert looks_like_opencv_yaml(valid_text())
    assert not looks_like_opencv_yaml("image_width: 640\ncamera_matrix:\n  rows: 3\n")
    assert not looks_like_opencv_yaml("Model = CAHV = perspective, linear\nC = 0 0 0\n")


# ------------------------------------------------------------- fuzzing
VALID_TEXTS = [
    valid_text(),
    format_opencv_yaml(
        PinholeModel(
            500.0,
            505.0,
            319.5,
            239.5,
            distortion=D14,
            width=640,
            height=480,
            T_frame_from_cam=T_example(),
            frame="mast",
        )
    ),
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=mutated(VALID_TEXTS))
def test_mutated_files_give_a_model_or_a_calibration_error(text: str) -> None:
    try:
        cam = parse_opencv_yaml(text, source="cam.yaml")
    except CalibrationError as err:
        assert str(err).startswith("cam.yaml: ")
    else:
        assert isinstance(cam, PinholeModel)
        assert cam.fx > 0.0 and cam.fy > 0.0
