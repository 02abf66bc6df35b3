"""Tests of rovertrack.calib.formats.ros_yaml (ROS camera_info YAML)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings

from rovertrack.calib.formats.ros_yaml import (
    format_ros_camera_info,
    looks_like_ros_camera_info,
    parse_ros_camera_info,
)
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError
from tests.support.mutations import mutated

# As camera_calibration_parsers (yaml-cpp) writes it: "1e-05" is a plain scalar that
# PyYAML (YAML 1.1) reads as a string, integers without a decimal point.
ROS_TEXT = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.3, 0.1, 1e-05, -0.00125, -0.02]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [380.2, 0, 319.5, 0, 0, 382.1, 239.5, 0, 0, 0, 1, 0]
"""

D14 = (-0.3, 0.1, 1e-3, -2e-3, -0.02, 0.01, 0.002, 0.001, 1e-3, 2e-4, -1e-3, 3e-4, 0.02, -0.03)


def test_reads_camera_calibration_parsers_output() -> None:
    assert looks_like_ros_camera_info(ROS_TEXT)
    cam = parse_ros_camera_info(ROS_TEXT, source="cam.yaml")
    assert np.array_equal(cam.K, [[414.3, 0.0, 310.3], [0.0, 414.5, 245.1], [0.0, 0.0, 1.0]])
    assert cam.distortion_coefficients.tolist() == [-0.3, 0.1, 1e-05, -0.00125, -0.02]
    assert cam.image_size == (640, 480)
    assert np.array_equal(cam.T_frame_from_cam, np.eye(4))
    assert cam.frame is None


def test_reads_rational_polynomial() -> None:
    text = ROS_TEXT.replace("plumb_bob", "rational_polynomial").replace(
        "cols: 5\n  data: [-0.3, 0.1, 1e-05, -0.00125, -0.02]",
        "cols: 8\n  data: [0.8, -0.05, 0.001, -0.001, 0.01, 1.1, 0.1, 0.005]",
    )
    cam = parse_ros_camera_info(text, source="cam.yaml")
    assert cam.n_distortion == 8
    assert cam.distortion[5] == 1.1


@pytest.mark.parametrize(("n", "written"), [(0, 5), (4, 5), (5, 5), (8, 8), (12, 12), (14, 14)])
def test_round_trip(n: int, written: int) -> None:
    cam = PinholeModel(
        500.123456789,
        505.0,
        319.5,
        239.25,
        skew=0.125,
        distortion=D14[:n],
        width=640,
        height=480,
    )
    text = format_ros_camera_info(cam, camera_name="mast_left")
    assert looks_like_ros_camera_info(text)
    doc = yaml.safe_load(text)
    assert doc["camera_name"] == "mast_left"
    assert doc["distortion_model"] == ("plumb_bob" if n <= 5 else "rational_polynomial")
    back = parse_ros_camera_info(text, source="cam.yaml")
    assert np.array_equal(back.K, cam.K)
    assert back.n_distortion == written
    assert np.array_equal(back.distortion, cam.distortion)
    assert back.image_size == (640, 480)


def test_zero_extra_terms_are_trimmed_to_eight() -> None:
    cam = PinholeModel(
        500.0, 500.0, 319.5, 239.5, distortion=(*D14[:8], 0, 0, 0, 0), width=640, height=480
    )
    assert parse_ros_camera_info(format_ros_camera_info(cam), source="c").n_distortion == 8


def test_projection_matrix_is_the_linearized_camera() -> None:
    cam = PinholeModel(500.0, 505.0, 321.3, 238.2, distortion=D14[:5], width=640, height=480)
    doc = yaml.safe_load(format_ros_camera_info(cam))
    P = np.array(doc["projection_matrix"]["data"], dtype=np.float64).reshape(3, 4)
    assert np.array_equal(P[:, :3], cam.linearized().K)
    assert np.array_equal(P[:, 3], np.zeros(3))
    assert doc["rectification_matrix"]["data"] == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    plain = PinholeModel(500.0, 505.0, 321.3, 238.2, width=640, height=480)
    P = np.array(yaml.safe_load(format_ros_camera_info(plain))["projection_matrix"]["data"])
    assert np.array_equal(P.reshape(3, 4)[:, :3], plain.K)


def test_pose_and_frame_are_not_written() -> None:
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    cam = PinholeModel(
        500.0, 500.0, 319.5, 239.5, width=640, height=480, T_frame_from_cam=T, frame="mast"
    )
    back = parse_ros_camera_info(format_ros_camera_info(cam), source="cam.yaml")
    assert np.array_equal(back.T_frame_from_cam, np.eye(4)) and back.frame is None


def test_odd_camera_name_is_quoted() -> None:
    cam = PinholeModel(500.0, 500.0, 319.5, 239.5, width=640, height=480)
    text = format_ros_camera_info(cam, camera_name="left: cam #1")
    assert yaml.safe_load(text)["camera_name"] == "left: cam #1"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "plumb_bob",
            "equidistant",
            "cam.yaml: distortion_coefficients.data: equidistant takes 4 coefficients, got 5",
        ),
        ("plumb_bob", "fisheye", "cam.yaml: distortion_model: 'fisheye' is unsupported"),
        ("plumb_bob", "foo", "cam.yaml: distortion_model: unknown model 'foo'"),
        ("plumb_bob", "[1, 2]", "cam.yaml: distortion_model: expected a model name"),
        ("distortion_model: plumb_bob\n", "", "cam.yaml: distortion_model: missing key"),
        ("plumb_bob", "rational_polynomial", "cam.yaml: distortion_coefficients.data: rational"),
        (
            "[414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0, 1]",
            "[414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0]",
            "cam.yaml: camera_matrix.data: expected 9 numbers, got 8",
        ),
        (
            "[414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0, 1]",
            "[-414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0, 1]",
            "cam.yaml: camera_matrix: fx: expected a positive focal length",
        ),
        (
            "[414.3, 0, 310.3, 0, 414.5, 245.1, 0, 0, 1]",
            "[414.3, 0, x, 0, 414.5, 245.1, 0, 0, 1]",
            "cam.yaml: camera_matrix.data[2]: expected a number, got 'x'",
        ),
        (
            "  rows: 3\n  cols: 3\n  data: [414",
            "  rows: 3\n  cols: 4\n  data: [414",
            "cam.yaml: camera_matrix.data: expected 12",
        ),
        ("image_width: 640\n", "", "cam.yaml: image_width: missing key"),
        ("image_height: 480", "image_height: 480.5", "cam.yaml: image_height: expected an integer"),
        (
            "camera_name: narrow_stereo",
            "camera_name: {a: 1}",
            "cam.yaml: camera_name: expected a name",
        ),
        ("cols: 4", "cols: 3", "cam.yaml: projection_matrix.data: expected 9 numbers, got 12"),
        (
            "  rows: 3\n  cols: 3\n  data: [1, 0",
            "  rows: 3\n  data: [1, 0",
            "cam.yaml: rectification_matrix.cols: missing key",
        ),
        (
            "camera_matrix:\n",
            "camera_matrix: !!opencv-matrix\n",
            "cam.yaml: camera_matrix: unexpected",
        ),
        (
            "image_width: 640",
            "image_width: 640\nimage_width: 640",
            "cam.yaml: line 2: invalid YAML: found duplicate key",
        ),
        (
            "data: [1, 0, 0, 0, 1, 0, 0, 0, 1]",
            "data: [1, 0, 0, 0, 1, 0, 0, 0, 1",
            "cam.yaml: line 17: invalid YAML",
        ),
    ],
)
def test_malformed_input(old: str, new: str, message: str) -> None:
    assert old in ROS_TEXT
    with pytest.raises(CalibrationError) as info:
        parse_ros_camera_info(ROS_TEXT.replace(old, new, 1), source="cam.yaml")
    assert str(info.value).startswith(message), str(info.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "cam.yaml: empty file"),
        ("[1, 2]", "cam.yaml: expected a mapping at the top level, got list"),
        (
            ROS_TEXT[: ROS_TEXT.index("distortion_coefficients")],
            "cam.yaml: distortion_coefficients: missing",
        ),
    ],
)
def test_empty_truncated_not_a_mapping(text: str, message: str) -> None:
    with pytest.raises(CalibrationError) as info:
        parse_ros_camera_info(text, source="cam.yaml")
    assert str(info.value).startswith(message), str(info.value)


def test_looks_like() -> None:
    assert looks_like_ros_camera_info(ROS_TEXT)
    assert not looks_like_ros_camera_info("%YAML:1.0\n" + ROS_TEXT)
    assert not looks_like_ros_camera_info(ROS_TEXT.replace("distortion_model", "model"))
    assert not looks_like_ros_camera_info("Model = CAHV = perspective, linear\n")


# ------------------------------------------------------------- fuzzing
VALID_TEXTS = [
    ROS_TEXT,
    format_ros_camera_info(
        PinholeModel(500.0, 505.0, 319.5, 239.5, distortion=D14, width=640, height=480)
    ),
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=mutated(VALID_TEXTS))
def test_mutated_files_give_a_model_or_a_calibration_error(text: str) -> None:
    try:
        cam = parse_ros_camera_info(text, source="cam.yaml")
    except CalibrationError as err:
        assert str(err).startswith("cam.yaml: ")
    else:
        assert isinstance(cam, PinholeModel)
        assert cam.fx > 0.0 and cam.fy > 0.0
