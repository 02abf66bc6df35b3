"""Tests of rovertrack.geometry.frames."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from rovertrack.errors import FrameGraphError, ShapeError
from rovertrack.geometry.frames import FixedEdge, FrameGraph, RevoluteJoint
from rovertrack.geometry.rotations import R_from_rpy
from rovertrack.geometry.se3 import apply, invert, make_T

# The camera frame (x right, y down, z forward) on a head whose zero pose looks along rover +x.
R_TILT_FROM_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def mast_graph(*, pan_offset: float = 0.0) -> FrameGraph:
    """rover -> mast_base -> pan -> tilt -> mast_left, and rover -> hazcam_front.

    The pan axis is offset 5 cm from the mast base, the tilt axis 10 cm from the pan axis,
    and the camera 5 cm / 10 cm from the tilt axis: no two of them intersect.
    """
    g = FrameGraph()
    g.add_fixed("rover", "mast_base", make_T(np.eye(3), [0.5, 0.0, -1.0]))
    g.add_revolute(
        "mast_base",
        "pan",
        "pan",
        [0.0, 0.0, 1.0],
        origin=[0.05, 0.0, 0.0],
        T_parent_from_child_at_zero=make_T(np.eye(3), [0.05, 0.0, -0.3]),
        zero_offset=pan_offset,
        limits=(-np.pi, np.pi),
    )
    g.add_revolute(
        "pan",
        "tilt",
        "tilt",
        [0.0, 1.0, 0.0],
        origin=[0.1, 0.0, 0.0],
        T_parent_from_child_at_zero=make_T(np.eye(3), [0.1, 0.0, 0.0]),
        limits=(-1.6, 0.8),
    )
    g.add_fixed("tilt", "mast_left", make_T(R_TILT_FROM_CAM, [0.05, 0.1, -0.05]))
    g.add_fixed(
        "rover",
        "hazcam_front",
        make_T(R_from_rpy([-np.pi / 2 - 0.8, 0.0, -np.pi / 2]), [0.6, 0, 0]),
    )
    return g


def rot_about(axis: np.ndarray, origin: np.ndarray, angle: float) -> np.ndarray:
    """Rotation about a line, built independently with scipy."""
    R = Rotation.from_rotvec(np.asarray(axis) / np.linalg.norm(axis) * angle).as_matrix()
    return make_T(R, origin - R @ origin)


# --------------------------------------------------------------------------- transforms
def test_offset_pan_tilt_chain_by_hand() -> None:
    # Worked out on paper: pan +90 deg about z, tilt -90 deg about y; the camera looks straight
    # down (+z of the rover), its x axis along rover -x, its centre at (0.45, 0.15, -1.25).
    g = mast_graph()
    T = g.transform("rover", "mast_left", joints={"pan": np.pi / 2, "tilt": -np.pi / 2})
    expected = np.array(
        [
            [-1.0, 0.0, 0.0, 0.45],
            [0.0, -1.0, 0.0, 0.15],
            [0.0, 0.0, 1.0, -1.25],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    np.testing.assert_allclose(T, expected, atol=1e-15)
    # at zero: pure translations, the camera looks along rover +x
    T0 = g.transform("rover", "mast_left", joints={"pan": 0.0, "tilt": 0.0})
    np.testing.assert_allclose(T0[:3, :3], R_TILT_FROM_CAM, atol=1e-15)
    np.testing.assert_allclose(T0[:3, 3], [0.5 + 0.05 + 0.1 + 0.05, 0.1, -1.0 - 0.3 - 0.05])


def test_chain_matches_independent_product() -> None:
    g = mast_graph()
    rng = np.random.default_rng(0)
    for _ in range(20):
        pan, tilt = rng.uniform(-3, 3), rng.uniform(-1.5, 0.7)
        expected = (
            make_T(np.eye(3), [0.5, 0.0, -1.0])
            @ rot_about(np.array([0.0, 0, 1]), np.array([0.05, 0, 0]), pan)
            @ make_T(np.eye(3), [0.05, 0.0, -0.3])
            @ rot_about(np.array([0.0, 1, 0]), np.array([0.1, 0, 0]), tilt)
            @ make_T(np.eye(3), [0.1, 0.0, 0.0])
            @ make_T(R_TILT_FROM_CAM, [0.05, 0.1, -0.05])
        )
        T = g.transform("rover", "mast_left", {"pan": pan, "tilt": tilt})
        np.testing.assert_allclose(T, expected, atol=1e-14)


def test_axis_points_stay_fixed_and_non_perpendicular_axes() -> None:
    g = FrameGraph()
    axis = np.array([0.3, -0.2, 1.0])
    origin = np.array([0.2, -0.4, 0.1])
    g.add_revolute("base", "link", "q", axis, origin=origin)
    on_axis = origin + np.outer(np.linspace(-2, 2, 5), axis)
    for q in (-2.0, 0.4, 3.0):
        T = g.transform("base", "link", {"q": q})
        np.testing.assert_allclose(apply(T, on_axis), on_axis, atol=1e-14)
        np.testing.assert_allclose(T, rot_about(axis, origin, q), atol=1e-14)
    joint = g.joint("q")
    np.testing.assert_allclose(joint.axis, axis / np.linalg.norm(axis))
    assert not joint.axis.flags.writeable


def test_up_and_down_paths() -> None:
    g = mast_graph()
    joints = {"pan": 0.7, "tilt": -0.3}
    T_rover_from_cam = g.transform("rover", "mast_left", joints)
    T_cam_from_rover = g.transform("mast_left", "rover", joints)
    np.testing.assert_allclose(T_cam_from_rover, invert(T_rover_from_cam), atol=1e-14)
    # across branches: through the common ancestor "rover"
    T_rover_from_haz = g.transform("rover", "hazcam_front")
    T_haz_from_cam = g.transform("hazcam_front", "mast_left", joints)
    np.testing.assert_allclose(T_haz_from_cam, invert(T_rover_from_haz) @ T_rover_from_cam)
    # inside one branch, partly up: pan -> mast_left needs tilt only
    T_pan_from_cam = g.transform("pan", "mast_left", {"tilt": -0.3})
    T_rover_from_pan = g.transform("rover", "pan", {"pan": 0.7})
    np.testing.assert_allclose(T_rover_from_pan @ T_pan_from_cam, T_rover_from_cam, atol=1e-14)
    np.testing.assert_array_equal(g.transform("tilt", "tilt"), np.eye(4))
    assert g.joints_on_path("hazcam_front", "mast_left") == ("tilt", "pan")
    assert g.joints_on_path("rover", "hazcam_front") == ()


def test_zero_offset() -> None:
    g = mast_graph(pan_offset=0.25)
    T = g.transform("mast_base", "pan", {"pan": 0.25})
    np.testing.assert_allclose(T, make_T(np.eye(3), [0.05, 0.0, -0.3]), atol=1e-15)
    plain = mast_graph()
    np.testing.assert_allclose(
        g.transform("rover", "mast_left", {"pan": 1.25, "tilt": 0.1}),
        plain.transform("rover", "mast_left", {"pan": 1.0, "tilt": 0.1}),
        atol=1e-15,
    )


def test_vectorised_joint_values() -> None:
    g = mast_graph()
    pans = np.linspace(-1, 1, 5)
    tilts = np.array([-0.5, 0.0, 0.5])
    T = g.transform("rover", "mast_left", {"pan": pans[:, None], "tilt": tilts})
    assert T.shape == (5, 3, 4, 4)
    np.testing.assert_allclose(
        T[3, 1], g.transform("rover", "mast_left", {"pan": pans[3], "tilt": tilts[1]}), atol=1e-15
    )
    Ti = g.transform("mast_left", "rover", {"pan": pans, "tilt": 0.2})
    assert Ti.shape == (5, 4, 4)
    T_fwd = g.transform("rover", "mast_left", {"pan": pans, "tilt": 0.2})
    np.testing.assert_allclose(Ti @ T_fwd, np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-14)


def test_extra_joint_values_are_ignored() -> None:
    g = mast_graph()
    a = g.transform("rover", "pan", {"pan": 0.3})
    b = g.transform("rover", "pan", {"pan": 0.3, "tilt": 5.0, "arm_shoulder": 1.0})
    np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- jacobian
@pytest.mark.parametrize(
    ("to_frame", "from_frame"),
    [
        ("rover", "mast_left"),
        ("mast_left", "rover"),
        ("hazcam_front", "mast_left"),
        ("mast_left", "hazcam_front"),
        ("pan", "mast_left"),
    ],
)
def test_transform_jacobian_matches_finite_differences(to_frame: str, from_frame: str) -> None:
    g = mast_graph(pan_offset=0.1)
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(5):
        joints = {"pan": rng.uniform(-3, 3), "tilt": rng.uniform(-1.5, 0.7)}
        for name in ("pan", "tilt"):
            plus = dict(joints, **{name: joints[name] + h})
            minus = dict(joints, **{name: joints[name] - h})
            numeric = (
                g.transform(to_frame, from_frame, plus) - g.transform(to_frame, from_frame, minus)
            ) / (2 * h)
            J = g.transform_jacobian(to_frame, from_frame, joints, name)
            np.testing.assert_allclose(J, numeric, atol=1e-8)
    # pan is not between pan and mast_left
    J = g.transform_jacobian("pan", "mast_left", {"tilt": 0.1, "pan": 0.0}, "pan")
    np.testing.assert_array_equal(J, np.zeros((4, 4)))


def test_transform_jacobian_vectorised_and_errors() -> None:
    g = mast_graph()
    pans = np.array([0.1, 0.2, 0.3])
    J = g.transform_jacobian("rover", "mast_left", {"pan": pans, "tilt": 0.0}, "pan")
    assert J.shape == (3, 4, 4)
    np.testing.assert_allclose(
        J[2], g.transform_jacobian("rover", "mast_left", {"pan": 0.3, "tilt": 0.0}, "pan")
    )
    with pytest.raises(
        FrameGraphError, match="unknown joint 'roll'; known joints: \\['pan', 'tilt'"
    ):
        g.transform_jacobian("rover", "mast_left", {"pan": 0.0, "tilt": 0.0}, "roll")


# --------------------------------------------------------------------------- errors
def test_unknown_frame_lists_known_ones() -> None:
    g = mast_graph()
    with pytest.raises(FrameGraphError, match="unknown frame 'mast_right'; known frames: \\[") as e:
        g.transform("rover", "mast_right", {"pan": 0.0, "tilt": 0.0})
    assert "'mast_left'" in str(e.value)
    assert isinstance(e.value, KeyError)
    with pytest.raises(FrameGraphError, match="unknown frame 'nope'"):
        g.parent("nope")


def test_missing_joint_is_named() -> None:
    g = mast_graph()
    with pytest.raises(FrameGraphError, match="no value for joint 'tilt' \\(pan -> tilt\\)") as e:
        g.transform("rover", "mast_left", {"pan": 0.0})
    assert "given: ['pan']" in str(e.value)
    with pytest.raises(FrameGraphError, match="no value for joint 'tilt'"):
        g.transform("rover", "mast_left")


def test_bad_joint_values() -> None:
    g = mast_graph()
    with pytest.raises(ShapeError, match=r"joints\['pan'\]: expected finite angles"):
        g.transform("rover", "pan", {"pan": np.nan})
    with pytest.raises(ShapeError, match=r"joints\['pan'\]: expected an angle"):
        g.transform("rover", "pan", {"pan": "up"})


def test_structure_errors() -> None:
    g = mast_graph()
    with pytest.raises(FrameGraphError, match="would close a cycle, 'rover' is already an anc"):
        g.add_fixed("mast_left", "rover", np.eye(4))
    with pytest.raises(FrameGraphError, match="'pan' already has parent 'mast_base'"):
        g.add_fixed("rover", "pan", np.eye(4))
    with pytest.raises(FrameGraphError, match="own parent"):
        g.add_fixed("rover", "rover", np.eye(4))
    with pytest.raises(FrameGraphError, match="joint 'pan' exists already"):
        g.add_revolute("mast_left", "extra", "pan", [0.0, 0.0, 1.0])
    with pytest.raises(FrameGraphError, match="frame name: expected a non-empty string"):
        g.add_frame("")
    with pytest.raises(ShapeError, match=r"T_rover_from_x: expected shape \(4, 4\), got \(3, 3\)"):
        g.add_fixed("rover", "x", np.eye(3))
    with pytest.raises(ShapeError, match="joint 'j': axis: zero vector"):
        g.add_revolute("rover", "y", "j", [0.0, 0.0, 0.0])
    with pytest.raises(FrameGraphError, match="joint 'j': limits: expected lower <= upper"):
        g.add_revolute("rover", "y", "j", [0.0, 0.0, 1.0], limits=(1.0, -1.0))
    # a failed add leaves the graph as it was
    assert "x" not in g
    assert "y" not in g
    assert g.joint_names == ("pan", "tilt")


def test_edges_in_any_order_and_forests() -> None:
    g = FrameGraph()
    g.add_fixed("tilt", "cam", make_T(np.eye(3), [0.0, 0.0, 1.0]))
    g.add_revolute("rover", "tilt", "tilt", [0.0, 1.0, 0.0])
    assert g.parent("tilt") == "rover"
    assert g.parent("rover") is None
    assert g.children("rover") == ("tilt",)
    g.add_frame("world")
    with pytest.raises(FrameGraphError, match="'world' and 'cam' are not connected"):
        g.transform("world", "cam", {"tilt": 0.0})
    g.add_fixed("world", "rover", np.eye(4))  # a root can be attached later
    np.testing.assert_allclose(g.transform("world", "cam", {"tilt": 0.0})[:3, 3], [0, 0, 1.0])
    assert isinstance(g.edge("cam"), FixedEdge)
    assert isinstance(g.edge("tilt"), RevoluteJoint)
    with pytest.raises(FrameGraphError, match="'world' is a root"):
        g.edge("world")
    assert len(g) == 4
    assert set(g.frames) == {"world", "rover", "tilt", "cam"}


def test_limits() -> None:
    g = mast_graph()
    assert g.joint("tilt").limits == (-1.6, 0.8)
    assert g.within_limits({"pan": 0.0, "tilt": 0.8})
    assert not g.within_limits({"pan": 0.0, "tilt": 0.81})
    assert g.within_limits({"tilt": 0.81}, atol=0.02)
    assert not g.within_limits({"pan": np.array([0.0, 3.5])})
    assert g.within_limits({})
    with pytest.raises(FrameGraphError, match="unknown joint 'arm'"):
        g.within_limits({"arm": 0.0})
    free = FrameGraph()
    free.add_revolute("a", "b", "spin", [1.0, 0.0, 0.0])
    assert free.joint("spin").limits is None
    assert free.within_limits({"spin": 100.0})


# --------------------------------------------------------------------------- dicts
def test_to_dict_from_dict_round_trip_through_yaml() -> None:
    g = mast_graph(pan_offset=0.3)
    g.add_frame("world")
    d = g.to_dict()
    text = yaml.safe_dump(d)  # sorts keys: entries come back in another order
    again = FrameGraph.from_dict(yaml.safe_load(text))
    assert again.to_dict() == d
    assert set(again.frames) == set(g.frames)
    joints = {"pan": 0.4, "tilt": -0.2}
    for a, b in (("rover", "mast_left"), ("hazcam_front", "mast_left")):
        np.testing.assert_array_equal(again.transform(a, b, joints), g.transform(a, b, joints))
    assert again.joint("pan").limits == g.joint("pan").limits
    entry = d["frames"]["pan"]
    assert entry["type"] == "revolute"
    assert entry["zero_offset_rad"] == 0.3
    assert entry["limits_rad"] == [-np.pi, np.pi]
    assert d["frames"]["rover"] == {"parent": None}


def base_dict() -> dict[str, Any]:
    return mast_graph().to_dict()


def test_from_dict_urdf_style_pose() -> None:
    d = {
        "frames": {
            "cam": {
                "parent": "rover",
                "type": "fixed",
                "xyz_m": [1.0, 2.0, 3.0],
                "rpy_rad": [0.1, 0.2, 0.3],
            },
            "head": {
                "parent": "rover",
                "type": "revolute",
                "joint": "pan",
                "axis": [0, 0, 2],
                "xyz_m": [0, 0, -1],
            },
        }
    }
    g = FrameGraph.from_dict(d)
    np.testing.assert_allclose(
        g.transform("rover", "cam"), make_T(R_from_rpy([0.1, 0.2, 0.3]), [1.0, 2.0, 3.0])
    )
    np.testing.assert_allclose(g.joint("pan").axis, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(g.transform("rover", "head", {"pan": 0.0})[:3, 3], [0, 0, -1.0])


@pytest.mark.parametrize(
    ("edit", "error", "pattern"),
    [
        (
            lambda d: d["frames"]["pan"].pop("axis"),
            FrameGraphError,
            r"frames\.pan: missing key 'axis'",
        ),
        (
            lambda d: d["frames"]["pan"].update(axes=[0, 0, 1]),
            FrameGraphError,
            r"frames\.pan: unknown keys \['axes'\]",
        ),
        (
            lambda d: d["frames"]["pan"].update(axis=[0, 1]),
            ShapeError,
            r"frames\.pan\.axis: expected shape \(3,\), got \(2,\)",
        ),
        (
            lambda d: d["frames"]["pan"].update(axis=["a", 0, 1]),
            ShapeError,
            r"frames\.pan\.axis: expected numbers",
        ),
        (
            lambda d: d["frames"]["pan"].update(type="prismatic"),
            FrameGraphError,
            r"frames\.pan\.type: expected 'fixed' or 'revolute', got 'prismatic'",
        ),
        (
            lambda d: d["frames"]["pan"].update(limits_rad=[1.0]),
            ShapeError,
            r"frames\.pan\.limits_rad: expected \(lower, upper\)",
        ),
        (
            lambda d: d["frames"]["pan"].update(zero_offset_rad="x"),
            ShapeError,
            r"frames\.pan\.zero_offset_rad: expected a number",
        ),
        (
            lambda d: d["frames"]["pan"].update(xyz_m=[0, 0, 0]),
            FrameGraphError,
            r"frames\.pan: give either 'T_parent_from_child_at_zero' or",
        ),
        (
            lambda d: d["frames"]["mast_left"].pop("T_parent_from_child"),
            FrameGraphError,
            r"frames\.mast_left: missing key 'T_parent_from_child'",
        ),
        (
            lambda d: d["frames"]["mast_left"].update(
                T_parent_from_child=[[1, 0, 0, 0]] * 3 + [[0, 0, 0, 1]]
            ),
            ShapeError,
            r"frames\.mast_left\.T_parent_from_child: rotation part is not orthonormal",
        ),
        (
            lambda d: d["frames"]["mast_base"].update(parent="mast_left"),
            FrameGraphError,
            r"frames\.\w+: edge .* would close a cycle",
        ),
        (
            lambda d: d["frames"]["rover"].update(type="fixed"),
            FrameGraphError,
            r"frames\.rover: unknown keys \['type'\] for a root frame",
        ),
        (
            lambda d: d["frames"]["rover"].pop("parent"),
            FrameGraphError,
            r"frames\.rover: missing key 'parent'",
        ),
        (
            lambda d: d["frames"].update(cam=[1, 2]),
            FrameGraphError,
            r"frames\.cam: expected a mapping",
        ),
        (
            lambda d: d["frames"]["tilt"].update(joint="pan"),
            FrameGraphError,
            r"frames\.tilt: joint 'pan' exists already",
        ),
        (lambda d: d.update(version=2), FrameGraphError, r"unknown keys \['version'\]"),
        (lambda d: d.pop("frames"), FrameGraphError, r"expected a mapping with key 'frames'"),
    ],
)
def test_from_dict_errors_name_the_key(edit: Any, error: type[Exception], pattern: str) -> None:
    d = copy.deepcopy(base_dict())
    edit(d)
    with pytest.raises(error, match=pattern):
        FrameGraph.from_dict(d)


def test_from_dict_where_prefix() -> None:
    d = copy.deepcopy(base_dict())
    d["frames"]["tilt"]["origin_m"] = [0.0, np.inf, 0.0]
    with pytest.raises(
        ShapeError, match=r"^rover\.yaml: kinematics\.frames\.tilt\.origin_m: contains"
    ):
        FrameGraph.from_dict(d, where="rover.yaml: kinematics")
    with pytest.raises(FrameGraphError, match=r"^rover\.yaml: kinematics: expected a mapping"):
        FrameGraph.from_dict([], where="rover.yaml: kinematics")  # type: ignore[arg-type]
