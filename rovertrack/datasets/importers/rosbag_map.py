"""MAP.yaml of ``rovertrack import rosbag``: which topics and tf frames are the traverse's parts.

:func:`read_bag_map` reads and checks the file (every problem names the file and the key) into a
:class:`BagMap`. The layout, with every key and its default, is documented in
``docs/dataset-format.md`` ("Importing ROS bags"); ``docs/examples/rosbag-map.yaml`` is a
complete example.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rovertrack.calib.base import FloatArray
from rovertrack.datasets.schema import STAGES
from rovertrack.errors import DatasetError

__all__ = ["BagCamera", "BagJoint", "BagMap", "read_bag_map"]

_CAMERA_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class BagCamera:
    """One camera: its image and CameraInfo topics, its tf frame and its images' bit depth."""

    name: str
    image: str
    info: str
    frame: str | None = None  # tf frame; None: the CameraInfo's header.frame_id
    bits: int | None = None  # None: 8 for 8-bit encodings, else 16


@dataclass(frozen=True)
class BagJoint:
    """A mast joint: its JointState name, the tf frame it moves and its axis in that frame."""

    joint: str
    frame: str
    axis: FloatArray
    limits_rad: tuple[float, float] | None = None


@dataclass(frozen=True)
class BagMap:
    """The contents of MAP.yaml (see the module notes); ``source`` names the file in errors."""

    source: str
    rover_frame: str
    cameras: dict[str, BagCamera]
    pan: BagJoint
    tilt: BagJoint
    pose_topic: str
    world_frame: str | None = None
    truth_topic: str | None = None
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"
    joint_states_topic: str = "/joint_states"
    stereo_pairs: dict[str, tuple[str, str]] = field(default_factory=dict)
    arm_base: str | None = None
    pair_tolerance_s: float = 0.05
    pose_tolerance_s: float = 0.5
    stop_topic: str | None = None
    stop_speed_mps: float = 0.01
    stop_rate_radps: float = 0.005
    stop_min_duration_s: float = 2.0
    stages: dict[int, str] | None = None
    designation: tuple[int, str, float, float] | None = None
    target_world_m: FloatArray | None = None
    raw: dict[str, Any] = field(default_factory=dict)


class _Doc:
    """Typed access to the YAML mapping, raising :class:`DatasetError` with the key's path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, message: str) -> DatasetError:
        return DatasetError(f"{self.source}: {key}: {message}")

    def mapping(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"expected a mapping, got {type(value).__name__}")
        return dict(value)

    def keys(self, d: Mapping[str, Any], key: str, allowed: set[str], required: set[str]) -> None:
        unknown = sorted(str(k) for k in d if k not in allowed)
        if unknown:
            where = f"{key}.{unknown[0]}" if key else unknown[0]
            raise self.fail(where, f"unknown key (known: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(d))
        if missing:
            where = f"{key}.{missing[0]}" if key else missing[0]
            raise self.fail(where, "missing key")

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {value!r}")
        return value

    def number(self, value: Any, key: str, *, minimum: float = 0.0) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {value!r}")
        if not math.isfinite(value) or value < minimum:
            raise self.fail(key, f"expected a finite number >= {minimum:g}, got {value!r}")
        return float(value)

    def integer(self, value: Any, key: str, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.fail(key, f"expected an integer {lo}..{hi}, got {value!r}")
        return value

    def vector(self, value: Any, key: str, n: int) -> FloatArray:
        ok = isinstance(value, list) and len(value) == n
        if ok:
            ok = all(not isinstance(x, bool) and isinstance(x, (int, float)) for x in value)
        if not ok or not np.all(np.isfinite(np.asarray(value, dtype=float))):
            raise self.fail(key, f"expected {n} finite numbers, got {value!r}")
        return np.asarray(value, dtype=np.float64)


def _joint(doc: _Doc, value: Any, key: str) -> BagJoint:
    d = doc.mapping(value, key)
    doc.keys(d, key, {"joint", "frame", "axis", "limits_rad"}, {"joint", "frame", "axis"})
    axis = doc.vector(d["axis"], f"{key}.axis", 3)
    n = float(np.linalg.norm(axis))
    if n < 1e-9:
        raise doc.fail(f"{key}.axis", "expected a non-zero axis")
    limits = None
    if d.get("limits_rad") is not None:
        lo, hi = doc.vector(d["limits_rad"], f"{key}.limits_rad", 2)
        if not lo < hi:
            raise doc.fail(f"{key}.limits_rad", f"expected [lower, upper], got {[lo, hi]}")
        limits = (float(lo), float(hi))
    return BagJoint(
        doc.string(d["joint"], f"{key}.joint"), doc.string(d["frame"], f"{key}.frame"),
        axis / n, limits,
    )  # fmt: skip


def _camera(doc: _Doc, name: Any, value: Any) -> BagCamera:
    key = f"cameras.{name}"
    if not isinstance(name, str) or not _CAMERA_NAME.match(name):
        raise doc.fail(key, "a camera name is a file name: letters, digits, '_', '.', '-'")
    d = doc.mapping(value, key)
    doc.keys(d, key, {"image", "info", "frame", "bits"}, {"image", "info"})
    frame = None if d.get("frame") is None else doc.string(d["frame"], f"{key}.frame")
    bits = None if d.get("bits") is None else doc.integer(d["bits"], f"{key}.bits", 1, 16)
    return BagCamera(
        name, doc.string(d["image"], f"{key}.image"), doc.string(d["info"], f"{key}.info"),
        frame, bits,
    )  # fmt: skip


_TOP = {
    "rover_frame", "world_frame", "cameras", "stereo_pairs", "mast", "arm_base", "topics",
    "pairing", "stops", "stages", "designation", "target",
}  # fmt: skip
_TOPICS = {"pose", "truth", "tf", "tf_static", "joint_states"}


def parse_bag_map(doc_value: Any, *, source: str) -> BagMap:
    """Check a MAP.yaml document (already loaded) and return its :class:`BagMap`.

    Raises
    ------
    DatasetError
        Naming ``source`` and the key, for an unknown or missing key or a value of the wrong
        type or range, a stereo pair of unknown cameras, or a stage that is not one of the
        format's.
    """
    doc = _Doc(source)
    d = doc.mapping(doc_value, "(top)")
    doc.keys(d, "", _TOP, {"rover_frame", "cameras", "mast", "topics"})
    cams_d = doc.mapping(d["cameras"], "cameras")
    if not cams_d:
        raise doc.fail("cameras", "expected at least one camera")
    cameras = {str(n): _camera(doc, n, v) for n, v in cams_d.items()}
    pairs: dict[str, tuple[str, str]] = {}
    for pname, cams in doc.mapping(d.get("stereo_pairs") or {}, "stereo_pairs").items():
        ok = isinstance(cams, list) and len(cams) == 2 and all(c in cameras for c in cams)
        if not ok:
            raise doc.fail(
                f"stereo_pairs.{pname}",
                f"expected [left, right] of {sorted(cameras)}, got {cams!r}",
            )
        pairs[str(pname)] = (cams[0], cams[1])
    mast = doc.mapping(d["mast"], "mast")
    doc.keys(mast, "mast", {"pan", "tilt"}, {"pan", "tilt"})
    topics = doc.mapping(d["topics"], "topics")
    doc.keys(topics, "topics", _TOPICS, {"pose"})
    for k, v in topics.items():
        doc.string(v, f"topics.{k}")
    pairing = doc.mapping(d.get("pairing") or {}, "pairing")
    doc.keys(pairing, "pairing", {"tolerance_s", "pose_tolerance_s"}, set())
    stops = doc.mapping(d.get("stops") or {}, "stops")
    doc.keys(stops, "stops", {"topic", "speed_mps", "rate_radps", "min_duration_s"}, set())
    stages = None
    if d.get("stages") is not None:
        stages = {}
        for f, s in doc.mapping(d["stages"], "stages").items():
            frame = doc.integer(f, f"stages.{f}", 0, 2**62)
            if s not in STAGES:
                raise doc.fail(f"stages.{f}", f"expected one of {', '.join(STAGES)}, got {s!r}")
            stages[frame] = str(s)
    designation = None
    if d.get("designation") is not None:
        des = doc.mapping(d["designation"], "designation")
        doc.keys(des, "designation", {"frame", "camera", "pixel"}, {"frame", "camera", "pixel"})
        cam = doc.string(des["camera"], "designation.camera")
        if cam not in cameras:
            raise doc.fail("designation.camera", f"expected one of {sorted(cameras)}, got {cam!r}")
        u, v = doc.vector(des["pixel"], "designation.pixel", 2)
        designation = (doc.integer(des["frame"], "designation.frame", 0, 2**62), cam, u, v)
    target = None
    if d.get("target") is not None:
        t = doc.mapping(d["target"], "target")
        doc.keys(t, "target", {"position_world_m"}, {"position_world_m"})
        target = doc.vector(t["position_world_m"], "target.position_world_m", 3)
    opt = {k: doc.string(d[k], k) for k in ("world_frame", "arm_base") if d.get(k) is not None}
    return BagMap(
        source=source,
        rover_frame=doc.string(d["rover_frame"], "rover_frame"),
        cameras=cameras,
        pan=_joint(doc, mast["pan"], "mast.pan"),
        tilt=_joint(doc, mast["tilt"], "mast.tilt"),
        pose_topic=topics["pose"],
        world_frame=opt.get("world_frame"),
        truth_topic=topics.get("truth"),
        tf_topic=topics.get("tf", "/tf"),
        tf_static_topic=topics.get("tf_static", "/tf_static"),
        joint_states_topic=topics.get("joint_states", "/joint_states"),
        stereo_pairs=pairs,
        arm_base=opt.get("arm_base"),
        pair_tolerance_s=doc.number(pairing.get("tolerance_s", 0.05), "pairing.tolerance_s"),
        pose_tolerance_s=doc.number(
            pairing.get("pose_tolerance_s", 0.5), "pairing.pose_tolerance_s"
        ),
        stop_topic=None
        if stops.get("topic") is None
        else doc.string(stops["topic"], "stops.topic"),
        stop_speed_mps=doc.number(stops.get("speed_mps", 0.01), "stops.speed_mps"),
        stop_rate_radps=doc.number(stops.get("rate_radps", 0.005), "stops.rate_radps"),
        stop_min_duration_s=doc.number(stops.get("min_duration_s", 2.0), "stops.min_duration_s"),
        stages=stages,
        designation=designation,
        target_world_m=target,
        raw=d,
    )


def read_bag_map(path: str | os.PathLike[str]) -> BagMap:
    """Read MAP.yaml (see :func:`parse_bag_map`).

    Raises
    ------
    DatasetError
        If the file cannot be read or parsed, or for any problem :func:`parse_bag_map` finds.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        msg = f"{p}: cannot read the map file ({err})"
        raise DatasetError(msg) from err
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "(top)"
        msg = f"{p}: {where}: not valid YAML ({getattr(err, 'problem', err)})"
        raise DatasetError(msg) from err
    return parse_bag_map(value, source=str(p))
