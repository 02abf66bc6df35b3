"""Tests of rovertrack.calib.move: models moved through a rig, by a transform, to their own
frame."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.cahvore import CAHVORE
from rovertrack.calib.move import (
    camera_pose,
    move_in_rig,
    move_to_own_frame,
    parse_joint_values,
    parse_transform,
)
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import CalibrationError
from rovertrack.geometry import R_from_rpy, invert
from rovertrack.sim.rover import default_rig

JOINTS = {"pan": 0.52, "tilt": -0.31}


@pytest.fixture(scope="module")
def rig():
    return default_rig(mast_size=(128, 96), haz_size=(128, 96))


def test_parse_transform_forms() -> None:
    T = parse_transform("0.1, 0.2, -1.2; 0.3 -0.2 1.5708")
    np.testing.assert_allclose(T[:3, :3], R_from_rpy([0.3, -0.2, 1.5708]))
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, -1.2])
    text = " ".join(repr(float(x)) for x in T.ravel())
    np.testing.assert_array_equal(parse_transform(f"[{text}]"), T)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("1 2 3", r"--transform: expected 16 numbers .* or 6 .*, got 3"),
        ("1 2 3 a b c", r"--transform: expected numbers, got '1 2 3 a b c'"),
        (
            " ".join(["2"] + ["0"] * 4 + ["1"] + ["0"] * 4 + ["1"] + ["0"] * 4 + ["1"]),
            r"--transform",
        ),
    ],
)
def test_parse_transform_refuses(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_transform(text, name="--transform")


def test_parse_joint_values() -> None:
    assert parse_joint_values(["pan=0.1,tilt=-0.3", "arm=2"]) == {
        "pan": 0.1, "tilt": -0.3, "arm": 2.0
    }  # fmt: skip
    refused = {
        "pan": "expected NAME=RADIANS",
        "pan=x": "got 'pan=x'",
        "pan=1,pan=2": "joint 'pan' given twice",
        "=1": "expected NAME=RADIANS",
        "pan=nan": "expected NAME=RADIANS",
    }
    for bad, pattern in refused.items():
        with pytest.raises(CalibrationError, match=pattern):
            parse_joint_values([bad])


def test_move_in_rig_matches_the_kinematics_and_returns(rig) -> None:
    own = rig.cameras["mast_left"]
    in_rover, T = move_in_rig(own, rig, "rover", from_frame="mast_left", joints=JOINTS)
    expected = rig.camera_in("mast_left", "rover", JOINTS)
    np.testing.assert_allclose(T, rig.T_from_camera("mast_left", "rover", JOINTS), atol=0)
    px = np.array([[0.0, 0.0], [63.5, 47.5], [127.0, 95.0]])
    (o1, d1), (o2, d2) = in_rover.unproject(px), expected.unproject(px)
    np.testing.assert_allclose(o1, o2, atol=1e-12)
    np.testing.assert_allclose(d1, d2, atol=1e-12)
    assert in_rover.frame == "rover"
    back, T_back = move_in_rig(in_rover, rig, "mast_left", joints=JOINTS)  # frame named: rover
    np.testing.assert_allclose(T_back @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(back.unproject(px)[1], own.unproject(px)[1], atol=1e-12)
    # Another camera's frame, across the mast and the body.
    haz, _ = move_in_rig(in_rover, rig, "hazcam_front_left", joints=JOINTS)
    p_rover = np.array([[3.0, 0.4, 0.5]])
    p_haz = (invert(rig.T_from_camera("hazcam_front_left", "rover")) @ [3.0, 0.4, 0.5, 1.0])[:3]
    np.testing.assert_allclose(haz.project(p_haz), in_rover.project(p_rover)[0], atol=1e-9)


def test_move_in_rig_refuses(rig) -> None:
    own = rig.cameras["mast_left"]
    with pytest.raises(CalibrationError, match=r"no value for joint 'tilt'"):
        move_in_rig(own, rig, "rover", from_frame="mast_left", joints={"pan": 0.1})
    with pytest.raises(CalibrationError, match=r"to_frame 'mast' is not a frame of the rig"):
        move_in_rig(own, rig, "mast", from_frame="mast_left", joints=JOINTS)
    with pytest.raises(CalibrationError, match=r"the model's frame 'cam' is not a frame.*--from"):
        move_in_rig(own.transformed(np.eye(4), frame="cam"), rig, "rover", joints=JOINTS)
    with pytest.raises(CalibrationError, match=r"the model names no frame"):
        move_in_rig(own.transformed(np.eye(4)), rig, "rover", joints=JOINTS)


@pytest.mark.parametrize("camera", ["mast_left", "hazcam_front_left"])
def test_move_to_own_frame_gives_back_the_rig_pose(rig, camera: str) -> None:
    in_rover = rig.camera_in(camera, "rover", JOINTS)
    own, T = move_to_own_frame(in_rover, camera)
    np.testing.assert_allclose(T, rig.T_from_camera(camera, "rover", JOINTS), atol=1e-12)
    assert isinstance(own, CAHVOR | CAHVORE)
    np.testing.assert_allclose(own.c, 0.0, atol=1e-12)
    np.testing.assert_allclose(own.a, np.array([0.0, 0.0, 1.0]), atol=1e-12)
    assert own.frame == camera
    if isinstance(own, CAHVORE):
        assert isinstance(in_rover, CAHVORE) and own.model_type == in_rover.model_type


def test_camera_pose_of_a_pinhole_and_refusal() -> None:
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    cam = PinholeModel(100.0, 100.0, 50.0, 40.0, width=101, height=81, T_frame_from_cam=T)
    np.testing.assert_array_equal(camera_pose(cam), T)
    own, _ = move_to_own_frame(cam, "cam")
    assert isinstance(own, PinholeModel)
    np.testing.assert_allclose(own.T_frame_from_cam, np.eye(4), atol=1e-15)

    class Odd:
        kind = "ODD"

    with pytest.raises(CalibrationError, match="ODD model: no linear part"):
        camera_pose(Odd())  # type: ignore[arg-type]
