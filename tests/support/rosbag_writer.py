"""Write a ROS 1 or ROS 2 bag (rosbags) from a traverse, as a rover's logger would have.

:func:`traverse_events` turns a traverse whose cameras are OpenCV models (pinhole / fisheye,
which CameraInfo can hold) into timed messages: images and CameraInfo per capture, the rig's
fixed frames on /tf_static, the mast joints on /joint_states with robot_state_publisher's
/tf, the estimated pose (and covariance) on /odom at every capture and every second between,
standing still at each stop and moving between stops, the true pose on /ground_truth.
:func:`write_bag` writes events (which a test may edit first) to a bag; :func:`bag_map`
gives the MAP.yaml that describes them. Frames and conventions: ROS FLU / ENU, the format's
FRD / NED (rovertrack.datasets.importers.rosbag_msgs).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from rovertrack.datasets import open_traverse
from rovertrack.datasets.importers.rosbag_msgs import (
    R_FLU_FROM_FRD,
    R_NED_FROM_ENU,
    cov_ros_from_right,
)
from rovertrack.geometry import FixedEdge, make_T, q_wxyz_from_R, q_xyzw_from_q_wxyz

Ros = Literal["ros1", "ros2"]
Storage = Literal["sqlite3", "mcap"]
NS = 1_000_000_000
POSE, TRUTH, JOINTS = "/odom", "/ground_truth", "/joint_states"
JOINT_NAMES = {"pan": "mast_pan_joint", "tilt": "mast_tilt_joint"}
LINKS = {"rover": "base_link", "pan": "mast_pan_link", "tilt": "mast_tilt_link"}


@dataclass
class Event:
    """One message to write: topic, type, log time (ns) and the message object."""

    topic: str
    msgtype: str
    t_ns: int
    msg: Any


def opencv_rig(rig: Any) -> Any:
    """The simulator's rig with OpenCV models that CameraInfo holds: plumb_bob mast cameras
    (the Navcam's field of view, an off-centre principal point, radial and tangential terms)
    and equidistant (Kannala-Brandt) hazard cameras of the hazcam's 124 degrees."""
    from rovertrack.calib import FisheyeModel, PinholeModel
    from rovertrack.calib.rig import Rig

    cams: dict[str, Any] = {}
    for name, m in rig.cameras.items():
        w, h = m.image_size
        if name.startswith("mast"):
            f = (w / 2.0) / np.tan(np.radians(45.0) / 2.0)
            cams[name] = PinholeModel(
                f, f, (w - 1) / 2 + 0.7, (h - 1) / 2 - 0.4, width=w, height=h, frame=m.frame,
                distortion=(-0.05, 0.01, 1e-4, -2e-4, 0.0),
            )  # fmt: skip
        else:
            f = (w / 2.0) / np.radians(62.0)
            cams[name] = FisheyeModel(
                f, f, (w - 1) / 2 - 0.3, (h - 1) / 2 + 0.2, width=w, height=h, frame=m.frame,
                distortion=(0.01, -0.002, 0.0, 0.0),
            )  # fmt: skip
    return Rig(
        rig.graph, cams, base_frame=rig.base_frame, pan_joint=rig.pan_joint,
        tilt_joint=rig.tilt_joint, stereo_pairs=rig.stereo_pairs, arm_base=rig.arm_base,
    )  # fmt: skip


def simulate_opencv(out: Path, overrides: tuple[str, ...] = ()) -> Path:
    """The "small" preset simulated into ``out`` with :func:`opencv_rig`'s cameras."""
    import pytest

    import rovertrack.sim.scenario as scenario
    from rovertrack.sim.config import load_config

    rig_for = scenario._rig_for
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scenario, "_rig_for", lambda *a, **kw: opencv_rig(rig_for(*a, **kw)))
        scenario.simulate(load_config("small", overrides=overrides), out)
    return out


def typestore(ros: Ros) -> Any:
    """rosbags' typestore for ROS 1 Noetic (with tf2_msgs added) or ROS 2 Humble."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros == "ros2":
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                   "tf2_msgs/msg/TFMessage"))  # fmt: skip
    return ts


def _link(frame: str) -> str:
    return LINKS.get(frame, f"{frame}_optical" if frame.startswith(("mast_", "haz")) else frame)


class _Msgs:
    def __init__(self, ros: Ros) -> None:
        self.ros, self.ts = ros, typestore(ros)
        self.T = self.ts.types

    def header(self, t_ns: int, frame: str) -> Any:
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // NS, nanosec=t_ns % NS)
        H = self.T["std_msgs/msg/Header"]
        return H(seq=0, stamp=stamp, frame_id=frame) if self.ros == "ros1" else H(stamp, frame)

    def pose(self, T: np.ndarray) -> Any:
        q = q_xyzw_from_q_wxyz(q_wxyz_from_R(T[:3, :3]))
        P = self.T
        return P["geometry_msgs/msg/Pose"](
            position=P["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=P["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def transform(self, t_ns: int, parent: str, child: str, T: np.ndarray) -> Any:
        q = q_xyzw_from_q_wxyz(q_wxyz_from_R(T[:3, :3]))
        P = self.T
        tf = P["geometry_msgs/msg/Transform"](
            translation=P["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=P["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        return P["geometry_msgs/msg/TransformStamped"](self.header(t_ns, parent), child, tf)


def _ros_pose(T_world_from_rover: np.ndarray) -> np.ndarray:
    """``T_enu_from_flu`` of the format's ``T_world_from_rover`` (NED / FRD)."""
    A, B = np.eye(4), np.eye(4)
    A[:3, :3], B[:3, :3] = R_NED_FROM_ENU.T, R_FLU_FROM_FRD
    return A @ T_world_from_rover @ B


def traverse_events(path: Path, ros: Ros, *, compressed: tuple[str, ...] = ()) -> list[Event]:
    """The messages of a traverse (see the module notes), in time order.

    ``compressed`` names cameras whose images go out as 16-bit PNG CompressedImage.
    """
    tr = open_traverse(path)
    rig, mk = tr.rig, _Msgs(ros)
    P = mk.T
    ev: list[Event] = []
    g = rig.graph
    T_flu_from_rover = make_T(R_FLU_FROM_FRD, np.zeros(3))
    statics = []
    for f in g.frames:
        if f == rig.base_frame:
            continue
        e = g.edge(f)
        if isinstance(e, FixedEdge):
            pre = T_flu_from_rover if e.parent == rig.base_frame else np.eye(4)
            statics.append(
                mk.transform(0, _link(e.parent), _link(f), pre @ e.T_parent_from_child())
            )
    ev.append(
        Event("/tf_static", "tf2_msgs/msg/TFMessage", 0, P["tf2_msgs/msg/TFMessage"](statics))
    )
    caps = sorted(tr.captures, key=lambda c: (c.time_ns, c.camera))
    for c in caps:
        model: Any = tr.rig.cameras[c.camera]
        w, h = model.image_size
        link = _link(c.camera)
        img = np.asarray(tr.image(c, normalize=False))
        if c.camera in compressed:
            ok, buf = cv2.imencode(".png", img)
            assert ok
            msg = P["sensor_msgs/msg/CompressedImage"](
                mk.header(c.time_ns, link), "mono16; png compressed", np.frombuffer(buf, np.uint8)
            )
            ev.append(Event(f"/{c.camera}/image_raw/compressed",
                            "sensor_msgs/msg/CompressedImage", c.time_ns, msg))  # fmt: skip
        else:
            enc = "mono8" if img.dtype == np.uint8 else "mono16"
            data = np.ascontiguousarray(img.astype(img.dtype.newbyteorder("<"))).view(np.uint8)
            msg = P["sensor_msgs/msg/Image"](
                mk.header(c.time_ns, link), h, w, enc, 0, w * img.itemsize, data.reshape(-1)
            )
            ev.append(Event(f"/{c.camera}/image_raw", "sensor_msgs/msg/Image", c.time_ns, msg))
        d = model.distortion_coefficients
        name = "equidistant" if model.kind == "FISHEYE" else (
            "plumb_bob" if d.size <= 5 else "rational_polynomial")  # fmt: skip
        K = model.K
        Pm = np.zeros((3, 4))
        Pm[:, :3] = K
        roi = P["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)
        info_cls = P["sensor_msgs/msg/CameraInfo"]
        info = info_cls(mk.header(c.time_ns, link), h, w, name, d, K.ravel(), np.eye(3).ravel(),
                        Pm.ravel(), 0, 0, roi)  # fmt: skip
        ev.append(Event(f"/{c.camera}/camera_info", "sensor_msgs/msg/CameraInfo", c.time_ns, info))
    # the mast: joint_states and robot_state_publisher's /tf at each sample
    pan, tilt = g.joint(rig.pan_joint), g.joint(rig.tilt_joint)
    samples: list[tuple[int, float, float]] = []
    for c in caps:
        if np.isfinite(c.pan_measured_rad) and (not samples or samples[-1][0] != c.time_ns):
            samples.append((c.time_ns, c.pan_measured_rad, c.tilt_measured_rad))
    t_end = caps[-1].time_ns + 5 * NS
    ticks = sorted({t for t in range(0, t_end, NS)} | {s[0] for s in samples})
    k = 0
    for t in ticks:
        while k + 1 < len(samples) and samples[k + 1][0] <= t:
            k += 1
        _, qp, qt = samples[k]
        js = P["sensor_msgs/msg/JointState"](
            mk.header(t, ""), [JOINT_NAMES["pan"], JOINT_NAMES["tilt"]],
            np.array([qp, qt]), np.zeros(0), np.zeros(0),
        )  # fmt: skip
        ev.append(Event(JOINTS, "sensor_msgs/msg/JointState", t, js))
        tfs = []
        for j, q in ((pan, qp), (tilt, qt)):
            pre = T_flu_from_rover if j.parent == rig.base_frame else np.eye(4)
            T = pre @ j.T_parent_from_child(q)
            tfs.append(mk.transform(t, _link(j.parent), _link(j.child), T))
        ev.append(Event("/tf", "tf2_msgs/msg/TFMessage", t, P["tf2_msgs/msg/TFMessage"](tfs)))
    ev += _poses(caps, mk, ros, ticks)
    return sorted(ev, key=lambda e: e.t_ns)


def _poses(caps: list[Any], mk: _Msgs, ros: Ros, ticks: list[int]) -> list[Event]:
    """/odom (still at each stop, moving between) and /ground_truth events."""
    from rovertrack.geometry import R_from_rotvec, rotvec_from_R

    P = mk.T
    stops: dict[int, list[Any]] = {}
    for c in caps:
        stops.setdefault(c.stop, []).append(c)
    spans = [(cs[0].time_ns - 5 * NS, cs[-1].time_ns + 5 * NS, cs[0]) for cs in stops.values()]

    def at(t: int, which: str) -> tuple[np.ndarray, np.ndarray]:
        attr = "T_world_from_rover_est" if which == "est" else "T_world_from_rover_true"
        for i, (a, b, c) in enumerate(spans):
            if t <= b or i + 1 == len(spans):
                if t >= a or i == 0:
                    cov = c.pose_cov_est if c.pose_cov_est is not None else np.zeros((6, 6))
                    return getattr(c, attr), cov
                a0, _, c0 = spans[i - 1][1], None, spans[i - 1][2]
                w = (t - a0) / (a - a0)
                T0, T1 = getattr(c0, attr), getattr(c, attr)
                R = T0[:3, :3] @ R_from_rotvec(w * rotvec_from_R(T0[:3, :3].T @ T1[:3, :3]))
                cov = c.pose_cov_est if c.pose_cov_est is not None else np.zeros((6, 6))
                return make_T(R, (1 - w) * T0[:3, 3] + w * T1[:3, 3]), cov
        raise AssertionError

    out = []
    for t in ticks:
        T, cov = at(t, "est")
        Tr = _ros_pose(T)
        cov_r = cov_ros_from_right(cov, T).ravel()
        pwc = P["geometry_msgs/msg/PoseWithCovariance"](mk.pose(Tr), cov_r)
        if ros == "ros1":
            msg = P["geometry_msgs/msg/PoseWithCovarianceStamped"](mk.header(t, "odom"), pwc)
            out.append(Event(POSE, "geometry_msgs/msg/PoseWithCovarianceStamped", t, msg))
        else:
            twist = P["geometry_msgs/msg/TwistWithCovariance"](
                P["geometry_msgs/msg/Twist"](
                    P["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                    P["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                ),
                np.zeros(36),
            )
            msg = P["nav_msgs/msg/Odometry"](mk.header(t, "odom"), "base_link", pwc, twist)
            out.append(Event(POSE, "nav_msgs/msg/Odometry", t, msg))
        Tt, _ = at(t, "true")
        if Tt is None:
            continue
        true = P["geometry_msgs/msg/PoseStamped"](mk.header(t, "odom"), mk.pose(_ros_pose(Tt)))
        out.append(Event(TRUTH, "geometry_msgs/msg/PoseStamped", t, true))
    return out


def write_bag(events: list[Event], path: Path, ros: Ros, *, storage: Storage = "sqlite3") -> Path:
    """Write events to a ROS 1 ``.bag`` file or a ROS 2 bag folder; return its path."""
    ts = typestore(ros)
    if ros == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        w1 = Writer1(path)
        w1.open()
        conns: dict[str, Any] = {}
        for e in events:
            if e.topic not in conns:
                conns[e.topic] = w1.add_connection(e.topic, e.msgtype, typestore=ts)
            w1.write(conns[e.topic], e.t_ns, ts.serialize_ros1(e.msg, e.msgtype))
        w1.close()
        return path
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w2 = Writer2(path, version=9, storage_plugin=plugin)
    w2.open()
    conns = {}
    for e in events:
        if e.topic not in conns:
            conns[e.topic] = w2.add_connection(e.topic, e.msgtype, typestore=ts)
        w2.write(conns[e.topic], e.t_ns, ts.serialize_cdr(e.msg, e.msgtype))
    w2.close()
    return path


def bag_map(path: Path, *, compressed: tuple[str, ...] = ()) -> dict[str, Any]:
    """The MAP.yaml document (a dict) of :func:`traverse_events`' bag of traverse ``path``."""
    tr = open_traverse(path)
    rig = tr.rig
    g = rig.graph
    cams = {}
    for c in rig.cameras:
        image = f"/{c}/image_raw/compressed" if c in compressed else f"/{c}/image_raw"
        cams[c] = {"image": image, "info": f"/{c}/camera_info", "bits": tr.image_bits[c]}
    mast = {}
    for role, jname in (("pan", rig.pan_joint), ("tilt", rig.tilt_joint)):
        j = g.joint(jname)
        assert j.zero_offset == 0.0 and np.allclose(j.origin, j.T_at_zero[:3, 3])
        entry: dict[str, Any] = {
            "joint": JOINT_NAMES[role], "frame": _link(j.child),
            "axis": (j.T_at_zero[:3, :3].T @ j.axis).tolist(),
        }  # fmt: skip
        if j.limits is not None:
            entry["limits_rad"] = list(j.limits)
        mast[role] = entry
    out: dict[str, Any] = {
        "rover_frame": "base_link",
        "world_frame": "odom",
        "cameras": cams,
        "stereo_pairs": {k: list(v) for k, v in rig.stereo_pairs.items()},
        "mast": mast,
        "topics": {"pose": POSE, "truth": TRUTH},
        "pairing": {"tolerance_s": 0.05, "pose_tolerance_s": 0.5},
        "stops": {"speed_mps": 0.001, "rate_radps": 0.001, "min_duration_s": 2.0},
    }
    if rig.arm_base is not None:
        out["arm_base"] = _link(rig.arm_base)
    des = tr.designation
    if des is not None:
        out["designation"] = {"frame": des.frame, "camera": des.camera,
                              "pixel": [float(x) for x in des.pixel]}  # fmt: skip
    if tr.target_world is not None:
        out["target"] = {"position_world_m": [float(x) for x in tr.target_world]}
    return out
