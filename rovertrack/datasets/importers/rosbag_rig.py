"""The rig of a ROS bag: the frame tree from /tf_static and /tf, the mast joints, the cameras.

:func:`bag_rig` walks up from each camera's optical frame (and the arm base) to the map's
``rover_frame`` and builds a :class:`~rovertrack.geometry.FrameGraph` of the frames on those
paths: static transforms become fixed frames, the map's pan and tilt frames revolute joints.
A ROS joint moves its frame as ``T_parent_from_child(q) = T_origin @ Rot(axis, q)`` (URDF, the
axis in the child frame); ``T_origin`` is taken from the first /tf transform of the frame that
has a /joint_states sample at its stamp, and every other such pair must agree (else the axis
or the joint's name is wrong). The rover frame (ROS FLU) becomes ``rover`` (FRD); each camera
frame takes the camera's name; the camera models are the first CameraInfo of each camera.
"""

from __future__ import annotations

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.datasets.importers.rosbag_map import BagJoint, BagMap
from rovertrack.datasets.importers.rosbag_msgs import R_FLU_FROM_FRD
from rovertrack.datasets.importers.rosbag_read import BagContents
from rovertrack.errors import DatasetError, FrameGraphError
from rovertrack.geometry import FrameGraph, R_about_axis, invert, make_T

__all__ = ["bag_rig", "camera_frames"]

_AGREE_M = 1e-6  # metres (and radians) that two /tf samples of a joint frame may differ by


def camera_frames(contents: BagContents, bag_map: BagMap) -> dict[str, str]:
    """Each camera's tf frame: the map's ``frame``, else its first CameraInfo's frame_id."""
    out = {}
    for cam, infos in contents.infos.items():
        given = bag_map.cameras[cam].frame
        frame = given if given is not None else infos[0][2]
        if not frame:
            msg = (
                f"{bag_map.source}: cameras.{cam}.frame: the CameraInfo names no frame_id; "
                "give the camera's tf frame here"
            )
            raise DatasetError(msg)
        out[cam] = frame.lstrip("/")
    return out


def _joint_origin(contents: BagContents, j: BagJoint, m: BagMap) -> tuple[str, FloatArray]:
    """The parent and ``T_origin`` of a joint frame, from /tf and /joint_states."""
    samples = contents.tf.get(j.frame)
    if not samples:
        msg = (
            f"topic {m.tf_topic}: no transform of the {j.joint} joint's frame {j.frame!r} "
            f"(mast in {m.source})"
        )
        raise DatasetError(msg)
    q_of = dict(contents.joints.get(j.joint, []))
    if not q_of:
        msg = f"topic {m.joint_states_topic}: no position of joint {j.joint!r} (mast in {m.source})"
        raise DatasetError(msg)
    pairs = [(t, p, T, w) for t, p, T, w in samples if t in q_of]
    if not pairs:
        msg = (
            f"topic {m.tf_topic}: no transform of {j.frame!r} has the stamp of a "
            f"{m.joint_states_topic} sample of {j.joint!r} (robot_state_publisher gives both)"
        )
        raise DatasetError(msg)
    t0, parent, T0, _ = pairs[0]
    T_origin = T0 @ invert(make_T(R_about_axis(j.axis, q_of[t0]), np.zeros(3)))
    for t, p, T, w in pairs[1:]:
        pred = T_origin @ make_T(R_about_axis(j.axis, q_of[t]), np.zeros(3))
        err = float(np.max(np.abs(pred - T)))
        if p != parent or err > _AGREE_M:
            msg = (
                f"{w}: disagrees with joint {j.joint} = {q_of[t]} about axis "
                f"{j.axis.tolist()} by {err:.3g} (is the axis or the joint right in {m.source}?)"
            )
            raise DatasetError(msg)
    return parent, T_origin


def bag_rig(contents: BagContents, bag_map: BagMap) -> tuple[Rig, dict[str, str]]:
    """The rig and the graph name of each tf frame on it (see the module notes).

    Raises
    ------
    DatasetError
        If a camera's frame does not link to the rover frame, a moving frame is not a mast
        joint, a joint's /tf disagrees with its axis and angles, or the rig is not valid.
    """
    m = bag_map
    cams = camera_frames(contents, m)
    joints = {m.pan.frame: m.pan, m.tilt.frame: m.tilt}
    parent_of: dict[str, str] = {}
    edge: dict[str, tuple[str, object]] = {}
    for child, (parent, T, _) in contents.tf_static.items():
        parent_of[child] = parent
        edge[child] = ("fixed", T)
    for frame, j in joints.items():
        parent, T_origin = _joint_origin(contents, j, m)
        parent_of[frame] = parent
        edge[frame] = ("joint", (j, T_origin))
    for child, samples in contents.tf.items():
        if child in joints or child in parent_of:
            continue
        parent_of[child] = samples[0][1]
        edge[child] = ("moving", samples)
    names = {m.rover_frame: "rover"}
    for cam, frame in cams.items():
        if frame in names:
            msg = f"{m.source}: cameras.{cam}: frame {frame!r} is also {names[frame]!r}'s"
            raise DatasetError(msg)
        names[frame] = cam
    leaves = [*cams.values(), m.pan.frame, m.tilt.frame] + ([m.arm_base] if m.arm_base else [])
    order: list[str] = []
    for leaf in leaves:
        chain: list[str] = []
        f = leaf
        while f != m.rover_frame:
            if f not in parent_of or f in chain:
                what = {
                    m.arm_base: "the arm base's",
                    m.pan.frame: "the pan joint's",
                    m.tilt.frame: "the tilt joint's",
                }.get(leaf, f"camera {names.get(leaf)}'s")
                msg = (
                    f"tf: {what} frame {leaf!r} does not link to rover_frame {m.rover_frame!r} "
                    f"({' <- '.join([*chain, f])} has no parent in {m.tf_static_topic} or "
                    f"{m.tf_topic})"
                )
                raise DatasetError(msg)
            chain.append(f)
            f = parent_of[f]
        order.extend(x for x in reversed(chain) if x not in order)
    for f in order:
        names.setdefault(f, f)
    T_rover_from_base = make_T(R_FLU_FROM_FRD, np.zeros(3))  # FRD from FLU (its own inverse)
    g = FrameGraph()
    g.add_frame("rover")
    try:
        for f in order:
            parent = parent_of[f]
            pre = T_rover_from_base if parent == m.rover_frame else np.eye(4)
            kind, data = edge[f]
            if kind == "fixed":
                g.add_fixed(names[parent], names[f], pre @ data)  # type: ignore[operator]
            elif kind == "joint":
                j, T_origin = data  # type: ignore[misc]
                T0 = pre @ T_origin
                g.add_revolute(
                    names[parent], names[f], j.joint, T0[:3, :3] @ j.axis, origin=T0[:3, 3],
                    T_parent_from_child_at_zero=T0, limits=j.limits_rad,
                )  # fmt: skip
            else:
                moving: list[tuple[int, str, FloatArray, str]] = data  # type: ignore[assignment]
                T_first = moving[0][2]
                for _t, _p, T, w in moving:
                    if not np.allclose(T, T_first, atol=_AGREE_M):
                        msg = (
                            f"{w}: frame {f!r} moves but is not a mast joint's frame "
                            f"(mast.pan.frame / mast.tilt.frame in {m.source})"
                        )
                        raise DatasetError(msg)
                g.add_fixed(names[parent], names[f], pre @ T_first)
        models: dict[str, CameraModel] = {c: contents.infos[c][0][1] for c in cams}
        pairs = {k: v for k, v in m.stereo_pairs.items() if v[0] in models and v[1] in models}
        rig = Rig(
            g, models, base_frame="rover", pan_joint=m.pan.joint, tilt_joint=m.tilt.joint,
            stereo_pairs=pairs, arm_base=names.get(m.arm_base) if m.arm_base else None,
        )  # fmt: skip
    except FrameGraphError as err:
        msg = f"tf ({m.source}): {err}"
        raise DatasetError(msg) from err
    return rig, names
