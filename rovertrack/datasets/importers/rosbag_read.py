"""Read what a traverse needs from ROS bags, message by message, checking each (``rosbags``).

:func:`read_bags` makes one pass over the bags' messages (log-time order, ROS 1 ``.bag``,
ROS 2 sqlite3 and mcap alike, through ``rosbags.highlevel.AnyReader``) and keeps, per topic of
the map, the values the importer uses: static and dynamic transforms, joint positions, poses
with covariances, CameraInfo models and the stamps of the images (the images themselves are
decoded again when written, see :func:`iter_images`). Every message is checked: a stamp that
goes back in time, an image of an unknown encoding or of another size than its CameraInfo,
a bad quaternion. Problems are :class:`Problems`: raised at once, or, with ``skip_bad``, listed
and the message left out.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.datasets.importers.rosbag_map import BagMap
from rovertrack.datasets.importers.rosbag_msgs import (
    camera_model,
    cov_right_from_ros,
    grey_image,
    pose_T,
    stamp_ns,
    transform_T,
    world_pose,
)
from rovertrack.errors import DatasetError

__all__ = ["BagContents", "ImageRef", "Problems", "iter_images", "read_bags"]

_IMAGE = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
_POSE = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")
_TRUTH = (*_POSE, "geometry_msgs/msg/PoseStamped")


class Problems:
    """Bad input found while importing: raised at once, or listed when ``skip_bad``."""

    def __init__(self, skip_bad: bool) -> None:
        self.skip_bad = skip_bad
        self.lines: list[str] = []
        # images left out: (camera, header stamp, log time, why), all ns
        self.images: list[tuple[str, int, int, str]] = []
        self.log_ns: int | None = None  # the log time of the message being read

    def report(
        self, message: str, *, fatal: bool = False, image: tuple[str, int] | None = None
    ) -> None:
        """Raise :class:`DatasetError` (always when ``fatal``), or keep ``message``.

        ``image`` is the (camera, stamp) of an image message left out for this problem.
        """
        if fatal or not self.skip_bad:
            raise DatasetError(message)
        self.lines.append(message)
        if image is not None:
            log = image[1] if self.log_ns is None else self.log_ns
            self.images.append((image[0], image[1], log, message))


@dataclass(frozen=True)
class ImageRef:
    """One good image message: its camera, stamp and where it is (bag, topic index)."""

    camera: str
    stamp_ns: int
    where: str


@dataclass
class BagContents:
    """What :func:`read_bags` keeps (times in ns; poses already in the format's frames)."""

    tf_static: dict[str, tuple[str, FloatArray, str]] = field(default_factory=dict)
    tf: dict[str, list[tuple[int, str, FloatArray, str]]] = field(default_factory=dict)
    joints: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    poses: list[tuple[int, FloatArray, FloatArray | None]] = field(default_factory=list)
    truth: list[tuple[int, FloatArray]] = field(default_factory=list)
    infos: dict[str, list[tuple[int, CameraModel, str]]] = field(default_factory=dict)
    images: dict[str, list[ImageRef]] = field(default_factory=dict)
    bits: dict[str, int] = field(default_factory=dict)
    stops: list[tuple[int, int]] = field(default_factory=list)
    dropped_cameras: list[str] = field(default_factory=list)


def _open(bags: Sequence[str | os.PathLike[str]]) -> Any:
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.rosbag1 import ReaderError as Ros1Error
        from rosbags.rosbag2 import ReaderError as Ros2Error
    except ModuleNotFoundError as err:
        msg = "reading ROS bags needs the rosbags library: pip install 'rovertrack[ros]'"
        raise DatasetError(msg) from err

    paths = [Path(b) for b in bags]
    for p in paths:
        if not p.exists():
            msg = f"{p}: no such bag (a ROS 1 .bag file, or a ROS 2 bag folder or .db3 / .mcap)"
            raise DatasetError(msg)
    reader = AnyReader(paths)
    try:
        reader.open()
    except (AnyReaderError, Ros1Error, Ros2Error, OSError) as err:
        names = ", ".join(str(p) for p in paths)
        msg = f"{names}: cannot be read as ROS bags ({err})"
        raise DatasetError(msg) from err
    return reader


def _bag_name(conn: Any) -> str:
    path = getattr(conn.owner, "path", None) or getattr(conn.owner, "paths", ["bag"])
    if isinstance(path, (list, tuple)):
        path = path[0]
    return Path(path).name


class _Walk:
    """One pass over the messages, with the per-(bag, topic) message index."""

    def __init__(self, reader: Any, bag_map: BagMap, problems: Problems) -> None:
        self.reader, self.map, self.problems = reader, bag_map, problems
        self.types = {c.topic: c.msgtype for c in reader.connections}
        self.index: dict[tuple[int, str], int] = {}
        self.last: dict[str, int] = {}

    def where(self, conn: Any) -> str:
        n = self.index[(id(conn.owner), conn.topic)]
        return f"{_bag_name(conn)}: topic {conn.topic}: message {n}"

    def require(self, topic: str, kinds: tuple[str, ...], what: str, *, fatal: bool) -> bool:
        """Whether ``topic`` is in the bags with one of ``kinds`` (else a problem)."""
        names = ", ".join(sorted({_bag_name(c) for c in self.reader.connections}) or ["bags"])
        if topic not in self.types:
            self.problems.report(
                f"{names}: topic {topic} ({what}, from {self.map.source}): not in the bags "
                f"(topics: {', '.join(sorted(self.types)) or 'none'})",
                fatal=fatal,
            )
            return False
        if self.types[topic] not in kinds:
            self.problems.report(
                f"{names}: topic {topic} ({what}): expected {' or '.join(kinds)}, "
                f"got {self.types[topic]}",
                fatal=fatal,
            )
            return False
        return True

    def in_order(
        self, key: str, t_ns: int, where: str, *, strict: bool, image: str | None = None
    ) -> bool:
        """Whether ``t_ns`` follows the last stamp of ``key`` (else a problem, skipped)."""
        last = self.last.get(key)
        if last is not None and (t_ns < last or (strict and t_ns == last)):
            rel = "before" if t_ns < last else "the same as"
            self.problems.report(
                f"{where}: header stamp {t_ns / 1e9:.9f} s is {rel} the previous one's "
                f"({last / 1e9:.9f} s): out-of-order stamps",
                image=None if image is None else (image, t_ns),
            )
            return False
        self.last[key] = t_ns
        return True


def read_bags(
    bags: Sequence[str | os.PathLike[str]], bag_map: BagMap, problems: Problems
) -> BagContents:
    """One pass over the bags; see the module notes.

    Raises
    ------
    DatasetError
        For bags that cannot be read, a required topic that is missing or of another type
        (a camera's topics are skipped, with the camera, under ``skip_bad``), and, unless
        ``problems.skip_bad``, any bad message (naming the bag, topic and message index).
    """
    m = bag_map
    out = BagContents()
    reader = _open(bags)
    try:
        walk = _Walk(reader, m, problems)
        walk.require(m.pose_topic, _POSE, "pose", fatal=True)
        walk.require(
            m.joint_states_topic, ("sensor_msgs/msg/JointState",), "mast joints", fatal=True
        )
        walk.require(m.tf_static_topic, ("tf2_msgs/msg/TFMessage",), "fixed frames", fatal=True)
        walk.require(m.tf_topic, ("tf2_msgs/msg/TFMessage",), "mast frames", fatal=True)
        if m.truth_topic is not None:
            walk.require(m.truth_topic, _TRUTH, "true pose", fatal=True)
        if m.stop_topic is not None:
            walk.require(m.stop_topic, tuple(f"std_msgs/msg/{t}" for t in (
                "UInt8", "UInt16", "UInt32", "UInt64", "Int8", "Int16", "Int32", "Int64")),
                "stop index", fatal=True)  # fmt: skip
        role: dict[str, tuple[str, str]] = {}
        for bc in m.cameras.values():
            ok = walk.require(bc.image, _IMAGE, f"{bc.name} images", fatal=False)
            ok = walk.require(bc.info, ("sensor_msgs/msg/CameraInfo",), f"{bc.name} CameraInfo",
                              fatal=False) and ok  # fmt: skip
            if ok:
                role[bc.image], role[bc.info] = ("image", bc.name), ("info", bc.name)
                out.images[bc.name], out.infos[bc.name] = [], []
            else:
                out.dropped_cameras.append(bc.name)
        for topic, r in ((m.pose_topic, "pose"), (m.joint_states_topic, "joints"),
                         (m.tf_static_topic, "tf_static"), (m.tf_topic, "tf"),
                         (m.truth_topic, "truth"), (m.stop_topic, "stops")):  # fmt: skip
            if topic is not None:
                role[topic] = (r, "")
        conns = [c for c in reader.connections if c.topic in role]
        pending: dict[str, list[tuple[int, str, int, int, int]]] = {}
        for conn, log_ns, raw in reader.messages(connections=conns):
            problems.log_ns = int(log_ns)
            key = (id(conn.owner), conn.topic)
            walk.index[key] = walk.index.get(key, -1) + 1
            where = walk.where(conn)
            kind, cam = role[conn.topic]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as err:  # rosbags raises several unrelated types
                problems.report(f"{where}: cannot be deserialised as {conn.msgtype} ({err})")
                continue
            try:
                _take(out, walk, m, kind, cam, msg, conn, where, pending)
            except DatasetError as err:  # (a problem raised in _take names its place already)
                img = (cam, stamp_ns(msg)) if kind == "image" else None
                text = str(err) if str(err).startswith(where) else f"{where}: {err}"
                problems.report(text, image=img)
        problems.log_ns = None
        _check_images(out, m, problems, pending)
    finally:
        reader.close()
    return out


def _take(
    out: BagContents, walk: _Walk, m: BagMap, kind: str, cam: str, msg: Any, conn: Any,
    where: str, pending: dict[str, list[tuple[int, str, int, int, int]]],
) -> None:  # fmt: skip
    """Keep one message's values (raise DatasetError for a bad one)."""
    if kind in ("tf_static", "tf"):
        for i, tf in enumerate(msg.transforms):
            child = str(tf.child_frame_id).lstrip("/")
            parent = str(tf.header.frame_id).lstrip("/")
            t_ns = stamp_ns(tf)
            T = transform_T(tf.transform)
            w = f"{where}: transforms[{i}] ({parent} -> {child})"
            if kind == "tf_static":
                old = out.tf_static.get(child)
                if old is not None and (old[0] != parent or not np.allclose(old[1], T, atol=1e-9)):
                    msg_ = f"{w}: differs from the static transform of {child} in {old[2]}"
                    raise DatasetError(msg_)
                out.tf_static[child] = (parent, T, w)
            elif walk.in_order(f"tf:{child}", t_ns, w, strict=False):
                out.tf.setdefault(child, []).append((t_ns, parent, T, w))
        return
    if kind == "stops":  # std_msgs integers have no header: the log time
        t_log = walk.problems.log_ns or 0
        if walk.in_order("stops", t_log, where, strict=False):
            out.stops.append((t_log, int(msg.data)))
        return
    t_ns = stamp_ns(msg)
    if kind == "joints":
        names, pos = list(msg.name), np.asarray(msg.position, dtype=np.float64)
        if len(names) != pos.size:
            msg_ = f"{len(names)} names but {pos.size} positions"
            raise DatasetError(msg_)
        if not walk.in_order("joints", t_ns, where, strict=False):
            return
        for n, q in zip(names, pos, strict=True):
            if n in (m.pan.joint, m.tilt.joint):
                if not np.isfinite(q):
                    msg_ = f"position of {n}: expected a finite angle, got {q}"
                    raise DatasetError(msg_)
                out.joints.setdefault(n, []).append((t_ns, float(q)))
        return
    if kind in ("pose", "truth"):
        if m.world_frame is not None and str(msg.header.frame_id).lstrip("/") != m.world_frame:
            msg_ = f"header.frame_id {msg.header.frame_id!r}: expected the world {m.world_frame!r}"
            raise DatasetError(msg_)
        has_cov = conn.msgtype != "geometry_msgs/msg/PoseStamped"
        pose = msg.pose.pose if has_cov else msg.pose
        T_ros = pose_T(pose)
        if not walk.in_order(kind, t_ns, where, strict=True):
            return
        if kind == "truth":
            out.truth.append((t_ns, world_pose(T_ros)))
            return
        c = np.asarray(msg.pose.covariance, dtype=np.float64)
        cov = None if c.size and c[0] < 0 else cov_right_from_ros(c, T_ros)  # -1: unknown
        out.poses.append((t_ns, world_pose(T_ros), cov))
        return
    if kind == "info":
        if not walk.in_order(f"info:{cam}", t_ns, where, strict=False):
            return
        frame = str(msg.header.frame_id).lstrip("/")
        out.infos[cam].append((t_ns, camera_model(msg, frame=cam), frame))
        return
    # an image: checked now, decoded again when written
    if not walk.in_order(f"image:{cam}", t_ns, where, strict=True, image=cam):
        return
    compressed = conn.msgtype.endswith("CompressedImage")
    img = grey_image(msg, compressed=compressed)
    h, w = img.shape
    top = int(img.max()) if img.size else 0
    pending.setdefault(cam, []).append((t_ns, where, w, h, top))
    bits = 8 if img.dtype == np.uint8 else 16
    out.bits[cam] = max(out.bits.get(cam, 1), bits)


def _check_images(
    out: BagContents, m: BagMap, problems: Problems,
    pending: dict[str, list[tuple[int, str, int, int, int]]],
) -> None:  # fmt: skip
    """Images against their camera's CameraInfo (size) and bit depth; keep the good ones."""
    for cam, items in pending.items():
        infos = out.infos.get(cam) or []
        if not infos:
            problems.report(
                f"topic {m.cameras[cam].info}: no CameraInfo message for camera {cam}",
                fatal=not problems.skip_bad,
            )
            out.dropped_cameras.append(cam)
            continue
        bits = m.cameras[cam].bits or out.bits[cam]
        out.bits[cam] = bits
        for t_ns, where, w, h, top in items:
            model = info_at(infos, t_ns)
            if (w, h) != model.image_size:
                mw, mh = model.image_size
                problems.report(
                    f"{where}: image {w}x{h} px, its CameraInfo says {mw}x{mh}", image=(cam, t_ns)
                )
                continue
            if top > 2**bits - 1:
                problems.report(
                    f"{where}: value {top} does not fit {bits} bits "
                    f"(cameras.{cam}.bits in {m.source})",
                    image=(cam, t_ns),
                )
                continue
            out.images[cam].append(ImageRef(cam, t_ns, where))
    for cam in out.dropped_cameras:
        out.images.pop(cam, None)
        out.infos.pop(cam, None)


def info_at(infos: list[tuple[int, CameraModel, str]], t_ns: int) -> CameraModel:
    """The CameraInfo model in effect at ``t_ns``: the last at or before it, else the first."""
    best = infos[0][1]
    for t, model, _ in infos:
        if t > t_ns:
            break
        best = model
    return best


def iter_images(
    bags: Sequence[str | os.PathLike[str]], bag_map: BagMap, wanted: set[tuple[str, int]]
) -> Iterator[tuple[str, int, NDArray[Any]]]:
    """Decode the images ``(camera, stamp_ns)`` in ``wanted``, in log order."""
    topics = {c.image: c.name for c in bag_map.cameras.values()}
    reader = _open(bags)
    try:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            cam = topics[conn.topic]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception:  # reported by read_bags already
                continue
            t_ns = stamp_ns(msg)
            if (cam, t_ns) in wanted:
                wanted.discard((cam, t_ns))
                compressed = conn.msgtype.endswith("CompressedImage")
                yield cam, t_ns, grey_image(msg, compressed=compressed)
    finally:
        reader.close()
