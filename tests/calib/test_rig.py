"""Tests of the camera rig (rovertrack.calib.rig)."""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.base import CameraModel
from rovertrack.calib.rig import Rig
from rovertrack.errors import CalibrationError, FrameGraphError
from rovertrack.geometry import FrameGraph, make_T
from rovertrack.sim.rover import HAZ_CAMERAS, MAST_CAMERAS, REAR_HAZ_CAMERAS, default_rig

JOINTS = {"pan": 0.4, "tilt": -0.3}


def paths(rig: Rig) -> dict[str, str]:
    return {n: f"cameras/{n}.{m.kind.lower()}" for n, m in rig.cameras.items()}


class FakeLoader:
    """A ``load_model`` that hands back the original rig's models and records its calls."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.calls: list[tuple[str, str]] = []

    def __call__(self, name: str, path: str) -> CameraModel:
        self.calls.append((name, path))
        return self.rig.cameras[name]


@pytest.fixture
def rig() -> Rig:
    return default_rig(rear_hazcams=True)


@pytest.fixture
def manifest(rig: Rig) -> dict[str, Any]:
    return rig.to_dict(paths(rig))


# ---------------------------------------------------------------------- round trip
def test_round_trip_through_plain_values(rig: Rig, manifest: dict[str, Any]) -> None:
    text = json.dumps(manifest)  # plain values only
    load = FakeLoader(rig)
    back = Rig.from_dict(json.loads(text), load_model=load)
    assert load.calls == list(paths(rig).items())
    assert back.base_frame == "rover" and back.arm_base == "arm_base"
    assert (back.pan_joint, back.tilt_joint) == ("pan", "tilt")
    assert back.stereo_pairs == rig.stereo_pairs
    assert list(back.cameras) == list(rig.cameras)
    assert all(back.cameras[n] is rig.cameras[n] for n in rig.cameras)
    for name in rig.cameras:
        np.testing.assert_allclose(
            back.T_from_camera(name, joints=JOINTS),
            rig.T_from_camera(name, joints=JOINTS),
            atol=1e-15,
        )
    assert back.to_dict(paths(rig)) == manifest
    assert back.graph.joint("tilt").limits == rig.graph.joint("tilt").limits


def test_from_dict_defaults() -> None:
    g = FrameGraph()
    g.add_frame("rover")
    g.add_revolute("rover", "pan", "pan", [0.0, 0.0, 1.0])
    g.add_revolute("pan", "tilt", "tilt", [0.0, 1.0, 0.0])
    g.add_fixed("tilt", "cam", make_T(np.eye(3), [0.1, 0.0, 0.0]))
    model = default_rig().cameras["mast_left"]
    d = {"frames": g.to_dict()["frames"], "cameras": {"cam": {"model": "cam.cahvor"}}}
    rig = Rig.from_dict(d, load_model=lambda name, path: model)
    assert (rig.base_frame, rig.pan_joint, rig.tilt_joint) == ("rover", "pan", "tilt")
    assert rig.stereo_pairs == {} and rig.arm_base is None
    assert rig.mast_cameras == ("cam",) and rig.body_cameras == ()


def test_to_dict_needs_every_model_path(rig: Rig) -> None:
    p = paths(rig)
    del p["mast_right"]
    with pytest.raises(CalibrationError, match=r"mast_right"):
        rig.to_dict(p)


# ---------------------------------------------------------------------- errors naming keys
def _mutated(manifest: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    d = copy.deepcopy(manifest)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "error", "match"),
    [
        (("colour",), "red", CalibrationError, r"traverse.yaml: rover: unknown keys \['colour'\]"),
        (("frames",), KeyError, CalibrationError, r"rover\.frames: missing"),
        (("cameras",), KeyError, CalibrationError, r"rover\.cameras: missing"),
        (("cameras",), {}, CalibrationError, r"rover\.cameras: expected a mapping"),
        (("cameras", "mast_left"), "x.cahvor", CalibrationError, r"rover\.cameras\.mast_left"),
        (("mast",), {"pan": "pan"}, CalibrationError, r"rover\.mast: expected a mapping"),
        (("mast", "pan_joint"), "yaw", FrameGraphError, r"rover: mast\.pan_joint 'yaw'"),
        (("stereo_pairs", "mast"), ["mast_left"], CalibrationError, r"stereo_pairs\.mast"),
        (("stereo_pairs",), ["mast"], CalibrationError, r"rover\.stereo_pairs: expected"),
        (("stereo_pairs", "mast"), ["mast_left", "nope"], CalibrationError, r"stereo_pairs\.mast"),
        (("arm_base",), "shoulder", FrameGraphError, r"rover: arm_base 'shoulder'"),
        (("base_frame",), "world", FrameGraphError, r"rover: base_frame 'world'"),
        (("frames", "tilt", "type"), "prismatic", FrameGraphError, r"frames\.tilt\.type"),
    ],
)
def test_from_dict_errors_name_the_key(
    rig: Rig,
    manifest: dict[str, Any],
    path: tuple[str, ...],
    value: Any,
    error: type[Exception],
    match: str,
) -> None:
    bad = _mutated(manifest, path, value)
    with pytest.raises(error, match=match):
        Rig.from_dict(bad, load_model=FakeLoader(rig), where="traverse.yaml: rover")


def test_from_dict_rejects_a_non_mapping(rig: Rig) -> None:
    with pytest.raises(CalibrationError, match="rover: expected a mapping"):
        Rig.from_dict(["frames"], load_model=FakeLoader(rig))  # type: ignore[arg-type]


def test_constructor_checks(rig: Rig) -> None:
    model = rig.cameras["mast_left"]
    with pytest.raises(FrameGraphError, match="no frame of its name"):
        Rig(rig.graph, {"ghost": model})
    with pytest.raises(CalibrationError, match=r"cameras\.mast_left: expected a CameraModel"):
        Rig(rig.graph, {"mast_left": "model.cahvor"})  # type: ignore[dict-item]
    g = FrameGraph()
    g.add_frame("rover")
    g.add_revolute("rover", "tilt", "tilt", [0.0, 1.0, 0.0])
    g.add_revolute("rover", "pan", "pan", [0.0, 0.0, 1.0])
    g.add_fixed("tilt", "cam", np.eye(4))
    with pytest.raises(FrameGraphError, match="must ride on the pan joint"):
        Rig(g, {"cam": model})


# ---------------------------------------------------------------------- queries
def test_mast_and_body_cameras_of_the_default_rig(rig: Rig) -> None:
    assert rig.mast_cameras == MAST_CAMERAS
    assert rig.body_cameras == HAZ_CAMERAS + REAR_HAZ_CAMERAS
    front_only = default_rig()
    assert front_only.body_cameras == HAZ_CAMERAS
    assert "arm_base" not in rig.cameras and rig.arm_base == "arm_base"


def test_check_camera(rig: Rig) -> None:
    assert rig.check_camera("mast_left", mast=True) is rig.cameras["mast_left"]
    assert rig.check_camera("hazcam_front_left") is rig.cameras["hazcam_front_left"]
    with pytest.raises(CalibrationError, match=r"no camera 'pancam'; cameras: \["):
        rig.check_camera("pancam")
    with pytest.raises(CalibrationError, match="'hazcam_front_left' is not on the mast"):
        rig.check_camera("hazcam_front_left", mast=True)


def test_camera_in_moves_the_model_with_the_joints(rig: Rig) -> None:
    T = rig.T_from_camera("mast_left", joints=JOINTS)
    cam = rig.camera_in("mast_left", joints=JOINTS)
    assert cam.frame == "rover"
    point = T[:3, :3] @ [0.2, -0.1, 5.0] + T[:3, 3]  # 5 m in front of the camera, rover frame
    own = rig.cameras["mast_left"].project([0.2, -0.1, 5.0])
    np.testing.assert_allclose(cam.project(point), own, atol=1e-9)  # px
    # A body camera needs no joints, and ignores them.
    ahead = rig.T_from_camera("hazcam_front_left")[:3, 3] + [1.0, 0.0, 1.0]
    np.testing.assert_array_equal(
        rig.camera_in("hazcam_front_left").project(ahead),
        rig.camera_in("hazcam_front_left", joints=JOINTS).project(ahead),
    )
    with pytest.raises(FrameGraphError, match="no value for joint 'tilt'"):
        rig.camera_in("mast_left")


def test_with_cameras_replaces_models_only(rig: Rig) -> None:
    other = default_rig(mast_size=(512, 512)).cameras["mast_left"]
    new = rig.with_cameras({"mast_left": other})
    assert new.cameras["mast_left"] is other
    assert new.cameras["mast_right"] is rig.cameras["mast_right"]
    assert new.graph is rig.graph and new.stereo_pairs == rig.stereo_pairs


# ---------------------------------------------------------------------- no mast
def mastless(manifest: dict[str, Any]) -> dict[str, Any]:
    """The manifest's rover without its mast: the pan/tilt head and its cameras dropped."""
    d = copy.deepcopy(manifest)
    gone = {"pan", "tilt", *MAST_CAMERAS}
    d["frames"] = {k: v for k, v in d["frames"].items() if k not in gone}
    d["cameras"] = {k: v for k, v in d["cameras"].items() if k not in gone}
    d["stereo_pairs"] = {k: v for k, v in d["stereo_pairs"].items() if not set(v) & gone}
    d["mast"] = None
    return d


def test_a_rover_without_a_mast(rig: Rig, manifest: dict[str, Any]) -> None:
    d = mastless(manifest)
    back = Rig.from_dict(d, load_model=FakeLoader(rig))
    assert not back.mast and back.mast_cameras == ()
    assert back.body_cameras == (*HAZ_CAMERAS, *REAR_HAZ_CAMERAS)
    assert "mast" not in back.stereo_pairs and back.stereo_pairs
    with pytest.raises(CalibrationError, match="this rover has no pointable mast"):
        back.check_camera("hazcam_front_left", mast=True)
    p = {k: v for k, v in paths(rig).items() if k in back.cameras}
    assert back.to_dict(p) == d  # mast: null round-trips
    assert not back.with_cameras({}).mast
    # No mast key and no pan/tilt joints: no mast either; a mast key naming them: an error.
    del d["mast"]
    assert not Rig.from_dict(d, load_model=FakeLoader(rig)).mast
    d["mast"] = {"pan_joint": "pan", "tilt_joint": "tilt"}
    with pytest.raises(FrameGraphError, match=r"rover: mast\.pan_joint 'pan' is not a joint"):
        Rig.from_dict(d, load_model=FakeLoader(rig))


def test_the_manifest_schema_accepts_a_null_mast(rig: Rig, manifest: dict[str, Any]) -> None:
    from rovertrack.datasets.schema import schema_errors

    doc = {"format": "rovertrack-traverse", "version": 1, "name": "x", "captures": "c.csv"}
    for cam in manifest["cameras"].values():
        cam["bits"] = 12  # the manifest's camera entries also give a bit depth
    assert list(schema_errors({**doc, "rover": mastless(manifest)})) == []
    assert [k for k, _ in schema_errors({**doc, "rover": {**manifest, "mast": 3}})] == [
        "rover.mast"
    ]
