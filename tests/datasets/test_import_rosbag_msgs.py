"""ROS messages to rovertrack values: frames, covariances, images, CameraInfo (no bag needed)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest

from rovertrack.calib import FisheyeModel, PinholeModel
from rovertrack.datasets.importers.rosbag_msgs import (
    camera_model,
    cov_right_from_ros,
    cov_ros_from_right,
    grey_image,
    stamp_ns,
    world_pose,
)
from rovertrack.errors import DatasetError
from rovertrack.geometry import R_from_rotvec, make_T, rotvec_from_R


def _ros_T(rng: np.random.Generator) -> np.ndarray:
    return make_T(R_from_rotvec(rng.normal(size=3)), rng.normal(size=3) * 5)


def test_world_pose_of_a_rover_facing_north() -> None:
    # ROS: at 1 m east, 2 m north, 3 m up, yaw +90 deg (x_FLU points north)
    T_ros = make_T(R_from_rotvec([0.0, 0.0, np.pi / 2]), [1.0, 2.0, 3.0])
    T = world_pose(T_ros)
    assert np.allclose(T[:3, 3], [2.0, 1.0, -3.0])
    assert np.allclose(T[:3, :3], np.eye(3), atol=1e-15)  # forward = north, right = east


def test_covariance_is_the_right_perturbation() -> None:
    """Perturb a ROS pose as its covariance means (position in the world, orientation about
    world axes) and measure the format's right perturbation: the map is the Jacobian."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        T_ros = _ros_T(rng)
        T = world_pose(T_ros)
        eps = 1e-6
        J = np.zeros((6, 6))
        for k in range(6):
            d = np.zeros(6)
            d[k] = eps
            T_true_ros = make_T(R_from_rotvec(d[3:]) @ T_ros[:3, :3], T_ros[:3, 3] + d[:3])
            D = np.linalg.inv(T) @ world_pose(T_true_ros)
            J[:, k] = np.concatenate([D[:3, 3], rotvec_from_R(D[:3, :3])]) / eps
        A = rng.normal(size=(6, 6))
        C = A @ A.T
        got = cov_right_from_ros(C.ravel(), T_ros)
        assert np.allclose(got, J @ C @ J.T, rtol=1e-5, atol=1e-9)
        assert np.allclose(cov_ros_from_right(got, T), C, rtol=1e-12, atol=1e-12)


def test_covariance_bad_size() -> None:
    with pytest.raises(DatasetError, match="covariance: expected 36 finite numbers, got 35"):
        cov_right_from_ros(np.zeros(35), np.eye(4))


def _image(enc: str, data: np.ndarray, *, big: int = 0, step: int | None = None) -> Any:
    h, w = data.shape[:2]
    raw = data.astype(data.dtype.newbyteorder(">" if big else "<")).tobytes()
    row = len(raw) // h
    if step is not None and step > row:
        raw = b"".join(raw[i * row : (i + 1) * row] + b"\0" * (step - row) for i in range(h))
    return SimpleNamespace(
        encoding=enc, height=h, width=w, step=step or row, is_bigendian=big, data=raw
    )


def test_mono_encodings_with_padding_and_byte_order() -> None:
    rng = np.random.default_rng(1)
    img16 = rng.integers(0, 4096, size=(5, 7), dtype=np.uint16)
    for big in (0, 1):
        got = grey_image(_image("mono16", img16, big=big, step=16), compressed=False)
        assert got.dtype == np.uint16 and np.array_equal(got, img16)
    img8 = rng.integers(0, 256, size=(5, 7), dtype=np.uint8)
    assert np.array_equal(grey_image(_image("8UC1", img8), compressed=False), img8)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_to_grey(pattern: str) -> None:
    """A flat colour patch seen through each mosaic gives its BT.601 luma."""
    r, g, b = 200, 100, 50
    pos = {c: divmod(i, 2) for i, c in enumerate(pattern)}  # channel -> (row, col) in 2x2
    mosaic = np.zeros((8, 8), np.uint8)
    for c, v in zip("rb", (r, b), strict=True):
        y, x = pos[c]
        mosaic[y::2, x::2] = v
    for y, x in [divmod(i, 2) for i, c in enumerate(pattern) if c == "g"]:
        mosaic[y::2, x::2] = g
    got = grey_image(_image(f"bayer_{pattern}8", mosaic), compressed=False)
    luma = 0.299 * r + 0.587 * g + 0.114 * b
    assert abs(float(got[3:5, 3:5].mean()) - luma) <= 1.0


def test_colour_and_compressed() -> None:
    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[..., 0] = 200
    assert grey_image(_image("rgb8", rgb), compressed=False)[0, 0] == round(0.299 * 200)
    img = np.arange(48, dtype=np.uint16).reshape(6, 8) * 80
    ok, buf = cv2.imencode(".png", img)
    assert ok
    got = grey_image(
        SimpleNamespace(format="mono16; png compressed", data=buf.tobytes()), compressed=True
    )
    assert np.array_equal(got, img)
    with pytest.raises(DatasetError, match=r"format 'jpeg': the data \(3 bytes\) does not decode"):
        grey_image(SimpleNamespace(format="jpeg", data=b"abc"), compressed=True)
    with pytest.raises(DatasetError, match="compressedDepth images are depth"):
        grey_image(SimpleNamespace(format="16UC1; compressedDepth", data=b"abc"), compressed=True)


def test_bad_images() -> None:
    with pytest.raises(DatasetError, match=r"encoding 'yuv422': expected mono8, mono16"):
        grey_image(_image("yuv422", np.zeros((2, 2), np.uint8)), compressed=False)
    msg = _image("mono16", np.zeros((3, 4), np.uint16))
    msg.data = msg.data[:-1]
    with pytest.raises(DatasetError, match=r"mono16 4x3, step 8: expected 3 rows of at least 8"):
        grey_image(msg, compressed=False)


def _info(ros1: bool, model: str, coeffs: list[float], **kw: Any) -> Any:
    K = [300.0, 0.5, 160.0, 0.0, 310.0, 120.0, 0.0, 0.0, 1.0]
    names = ("K", "D") if ros1 else ("k", "d")
    fields = {
        "width": 320, "height": 240, "distortion_model": model, names[0]: K, names[1]: coeffs,
        "binning_x": 0, "binning_y": 0, "roi": SimpleNamespace(width=0, height=0),
    }  # fmt: skip
    fields.update(kw)
    return SimpleNamespace(**fields)


@pytest.mark.parametrize("ros1", [True, False])
def test_camera_info(ros1: bool) -> None:
    pin = camera_model(_info(ros1, "plumb_bob", [-0.1, 0.01, 0.0, 0.0, 0.0]), frame="cam")
    assert isinstance(pin, PinholeModel) and pin.frame == "cam"
    assert (pin.fx, pin.fy, pin.cx, pin.cy, pin.skew) == (300.0, 310.0, 160.0, 120.0, 0.5)
    rat = camera_model(_info(ros1, "rational_polynomial", [0.1] * 8), frame="cam")
    assert isinstance(rat, PinholeModel) and rat.n_distortion == 8
    fe = camera_model(_info(ros1, "equidistant", [0.01, 0.0, 0.0, 0.0]), frame="cam")
    assert isinstance(fe, FisheyeModel) and fe.image_size == (320, 240)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"distortion_model": "fov"}, r"distortion_model 'fov': expected plumb_bob, "),
        ({"d": [0.1, 0.2, 0.3]}, r"D: plumb_bob takes 0, 4, 5 coefficients, got 3"),
        ({"binning_x": 2}, r"binning 2x0: expected none"),
        (
            {"roi": SimpleNamespace(width=100, height=50)},
            r"roi 100x50: expected the full image \(320x240\)",
        ),
        ({"k": [300.0, 0, 160, 0, 310, 120, 0, 0, 2]}, r"K: expected \[fx, s, cx, 0, fy, cy"),
        ({"k": [-3.0, 0, 160, 0, 310, 120, 0, 0, 1]}, r"fx: expected a positive focal length"),
    ],
)
def test_bad_camera_info(kw: dict[str, Any], message: str) -> None:
    with pytest.raises(DatasetError, match=message):
        camera_model(_info(False, "plumb_bob", [], **kw), frame="cam")


def test_stamp_ns() -> None:
    assert (
        stamp_ns(SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=3, nanosec=25))))
        == 3_000_000_025
    )


def test_the_documented_example_map_reads() -> None:
    from pathlib import Path

    from rovertrack.datasets.importers.rosbag_map import read_bag_map

    m = read_bag_map(Path(__file__).parents[2] / "docs" / "examples" / "rosbag-map.yaml")
    assert m.rover_frame == "base_link" and m.world_frame == "odom"
    assert sorted(m.cameras) == [
        "hazcam_front_left", "hazcam_front_right", "mast_left", "mast_right",
    ]  # fmt: skip
    assert m.cameras["mast_left"].frame == "mast_left_optical_frame"
    assert m.cameras["mast_left"].bits == 12 and m.cameras["hazcam_front_left"].bits is None
    assert (m.pan.joint, m.tilt.frame, m.tilt.axis.tolist()) == (
        "mast_pan_joint", "mast_tilt_link", [0.0, 1.0, 0.0],
    )  # fmt: skip
    assert m.stages == {0: "panorama", 1: "approach", 9: "handoff", 11: "base_placement"}
    assert (m.pose_topic, m.truth_topic, m.tf_topic) == ("/odom", "/ground_truth", "/tf")
    assert m.designation == (0, "mast_left", 511.5, 380.25)


def test_group_images_by_stamp() -> None:
    from rovertrack.datasets.importers.rosbag import group_images
    from rovertrack.datasets.importers.rosbag_read import ImageRef

    ms = 1_000_000
    refs = [
        ImageRef("left", 0, ""), ImageRef("right", 10 * ms, ""),  # a pair, 10 ms apart
        ImageRef("left", 20 * ms, ""),  # the same camera again: a new frame
        ImageRef("right", 200 * ms, ""),  # too late for that frame
    ]  # fmt: skip
    frames = group_images(refs[::-1], 50 * ms)
    assert [[(r.camera, r.stamp_ns // ms) for r in f] for f in frames] == [
        [("left", 0), ("right", 10)], [("left", 20)], [("right", 200)],
    ]  # fmt: skip


def test_still_intervals() -> None:
    from rovertrack.datasets.importers.rosbag import still_intervals

    s = 1_000_000_000
    xs = [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 2.0005, 2.001]  # still, drive, still, creep
    poses = [(i * s, make_T(np.eye(3), [x, 0.0, 0.0]), None) for i, x in enumerate(xs)]
    got = still_intervals(poses, speed_mps=0.01, rate_radps=0.01, min_duration_s=2.0)
    assert got == [(0, 3 * s), (5 * s, 9 * s)]  # the creep at 0.5 mm/s is still
    turn = [(i * s, make_T(R_from_rotvec([0.0, 0.0, 0.1 * i]), np.zeros(3)), None)
            for i in range(5)]  # fmt: skip
    assert still_intervals(turn, speed_mps=0.01, rate_radps=0.01, min_duration_s=1.0) == []
