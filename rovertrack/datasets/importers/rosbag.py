"""Import a traverse from ROS 1 / ROS 2 bags (``rosbags``; no ROS installation needed).

:func:`import_rosbag` reads the bags once (:func:`~.rosbag_read.read_bags`), builds the rig
from /tf_static, /tf, /joint_states and the first CameraInfo of each camera
(:func:`~.rosbag_rig.bag_rig`), groups the images into frames (:func:`group_images`), takes
each frame's pose, covariance and joint angles (interpolated between the messages around it
within ``pairing.pose_tolerance_s``, else the nearest), its stop (a stop topic, else
:func:`still_intervals` of the odometry) and its stage (the map's, else :func:`rule_stages`),
then decodes the images again and writes them. A camera whose CameraInfo changes gets
per-capture models from then on. The rules, MAP.yaml and the frame conventions are in
``docs/dataset-format.md`` ("Importing ROS bags").

The traverse is written into a hidden folder beside OUT and renamed into place: it appears
whole or not at all. Bad input raises :class:`~rovertrack.errors.DatasetError` naming the bag,
topic and message index; with ``skip_bad`` the message is left out and listed, with the
frames it affects.
"""

from __future__ import annotations

import bisect
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack import __version__
from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.datasets.importers.rosbag_map import BagMap, read_bag_map
from rovertrack.datasets.importers.rosbag_read import (
    BagContents,
    ImageRef,
    Problems,
    info_at,
    iter_images,
    read_bags,
)
from rovertrack.datasets.importers.rosbag_rig import bag_rig
from rovertrack.datasets.layout import LAYOUT
from rovertrack.errors import DatasetError
from rovertrack.geometry import R_from_rotvec, make_T, rotvec_from_R

__all__ = ["RosbagImport", "group_images", "import_rosbag", "rule_stages", "still_intervals"]


@dataclass(frozen=True)
class RosbagImport:
    """What :func:`import_rosbag` wrote.

    Attributes
    ----------
    path : pathlib.Path
    n_frames, n_captures : int
    skipped : tuple of str
        One line per problem left out under ``skip_bad`` (bag, topic, message, reason).
    affected : tuple of str
        The frames those problems changed (an image missing, a frame dropped).
    notes : tuple of str
        What the importer decided that a user should know (stops while moving, ...).
    """

    path: Path
    n_frames: int
    n_captures: int
    skipped: tuple[str, ...] = ()
    affected: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def group_images(images: Sequence[ImageRef], tolerance_ns: int) -> list[list[ImageRef]]:
    """Images (any order) grouped into frames, as the module notes say."""
    frames: list[list[ImageRef]] = []
    for im in sorted(images, key=lambda r: (r.stamp_ns, r.camera)):
        f = frames[-1] if frames else None
        if (
            f
            and im.stamp_ns - f[0].stamp_ns <= tolerance_ns
            and im.camera not in {r.camera for r in f}
        ):
            f.append(im)
        else:
            frames.append([im])
    return frames


def _at(times: list[int], t_ns: int, tol_ns: int) -> tuple[int, int, float] | None:
    """Indices (i, j) and weight w of ``t_ns`` between samples i and j (i == j: exact/nearest)."""
    k = bisect.bisect_left(times, t_ns)
    if k < len(times) and times[k] == t_ns:
        return k, k, 0.0
    lo, hi = k - 1, k
    ok_lo = lo >= 0 and t_ns - times[lo] <= tol_ns
    ok_hi = hi < len(times) and times[hi] - t_ns <= tol_ns
    if ok_lo and ok_hi:
        return lo, hi, (t_ns - times[lo]) / (times[hi] - times[lo])
    if ok_lo or ok_hi:
        i = lo if ok_lo and (not ok_hi or t_ns - times[lo] <= times[hi] - t_ns) else hi
        return i, i, 0.0
    return None


def _pose_at(samples: Sequence[tuple[int, FloatArray, Any]], t_ns: int, tol_ns: int
             ) -> tuple[FloatArray, Any] | None:  # fmt: skip
    """The pose (and the nearer sample's extra value) at ``t_ns``; None when too far."""
    hit = _at([s[0] for s in samples], t_ns, tol_ns)
    if hit is None:
        return None
    i, j, w = hit
    if i == j:
        return samples[i][1], samples[i][2]
    T0, T1 = samples[i][1], samples[j][1]
    R = T0[:3, :3] @ R_from_rotvec(w * rotvec_from_R(T0[:3, :3].T @ T1[:3, :3]))
    t = (1.0 - w) * T0[:3, 3] + w * T1[:3, 3]
    return make_T(R, t), samples[i if w <= 0.5 else j][2]


def _joint_at(samples: list[tuple[int, float]], t_ns: int, tol_ns: int) -> float | None:
    hit = _at([s[0] for s in samples], t_ns, tol_ns)
    if hit is None:
        return None
    i, j, w = hit
    return samples[i][1] if i == j else (1.0 - w) * samples[i][1] + w * samples[j][1]


def still_intervals(
    poses: Sequence[tuple[int, FloatArray, Any]], *, speed_mps: float, rate_radps: float,
    min_duration_s: float,
) -> list[tuple[int, int]]:  # fmt: skip
    """``[(start_ns, end_ns)]`` where the poses stand still (see the module notes)."""
    out: list[tuple[int, int]] = []
    start: int | None = None
    prev = None
    for t, T, _ in poses:
        if prev is not None:
            t0, T0 = prev
            dt = (t - t0) / 1e9
            move = float(np.linalg.norm(T[:3, 3] - T0[:3, 3]))
            turn = float(np.linalg.norm(rotvec_from_R(T0[:3, :3].T @ T[:3, :3])))
            still = dt > 0 and move <= speed_mps * dt and turn <= rate_radps * dt
            if still and start is None:
                start = t0
            if not still and start is not None:
                out.append((start, t0))
                start = None
        prev = (t, T)
    if start is not None and prev is not None:
        out.append((start, prev[0]))
    return [(a, b) for a, b in out if (b - a) / 1e9 >= min_duration_s]


def rule_stages(frames: Sequence[Sequence[str]], stops: Sequence[int], rig: Rig) -> list[str]:
    """Stages by rule: the first frame ``panorama``; every frame of the first stop where a
    body camera images ``handoff``; body-camera-only frames of later stops
    ``base_placement``; every other frame ``approach``.

    ``frames`` holds each frame's cameras, ``stops`` each frame's stop.
    """
    body = set(rig.body_cameras)
    handoff = next((s for f, s in zip(frames, stops, strict=True) if body & set(f)), None)
    out = []
    for i, (f, s) in enumerate(zip(frames, stops, strict=True)):
        if i == 0:
            out.append("panorama")
        elif handoff is not None and s == handoff:
            out.append("handoff")
        elif handoff is not None and s > handoff and set(f) <= body:
            out.append("base_placement")
        else:
            out.append("approach")
    return out


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        msg = f"{out}: exists and is not a folder"
        raise DatasetError(msg)
    entries = sorted(e.name for e in out.iterdir()) if out.exists() else []
    if entries and not overwrite:
        msg = f"{out}: folder exists and is not empty; pass --overwrite to replace it"
        raise DatasetError(msg)
    foreign = [e for e in entries if e not in LAYOUT and not e.startswith(".")]
    if foreign:
        msg = f"{out}: not a traverse folder (holds {foreign[:5]}); refusing to replace it"
        raise DatasetError(msg)


def _stops(contents: BagContents, m: BagMap, times: list[int], problems: Problems
           ) -> tuple[list[int], list[str]]:  # fmt: skip
    """Each frame's stop index and notes."""
    notes: list[str] = []
    keys: list[Any] = []
    if m.stop_topic is not None:
        st = [t for t, _ in contents.stops]
        for i, t in enumerate(times):
            k = bisect.bisect_right(st, t) - 1
            if k < 0:
                problems.report(
                    f"topic {m.stop_topic}: no stop index at or before frame {i} ({t / 1e9:.9f} s)",
                    fatal=True,
                )
            keys.append(("topic", contents.stops[k][1]))
    else:
        spans = still_intervals(
            contents.poses, speed_mps=m.stop_speed_mps, rate_radps=m.stop_rate_radps,
            min_duration_s=m.stop_min_duration_s,
        )  # fmt: skip
        moving: list[int] = []
        for i, t in enumerate(times):
            span = next((j for j, (a, b) in enumerate(spans) if a <= t <= b), None)
            keys.append(("still", span) if span is not None else ("moving", i))
            if span is None:
                moving.append(i)
        if moving:
            notes.append(
                f"frames {moving} were taken while {m.pose_topic} moved (over "
                f"{m.stop_speed_mps} m/s or {m.stop_rate_radps} rad/s): a stop each"
            )
    return _renumber(keys), notes


def _renumber(keys: list[Any]) -> list[int]:
    """Consecutive equal keys share a stop; stops numbered 0, 1, ... in order."""
    out: list[int] = []
    for i, k in enumerate(keys):
        out.append(0 if i == 0 else out[-1] + (k != keys[i - 1]))
    return out


def import_rosbag(
    out: str | os.PathLike[str],
    bags: Sequence[str | os.PathLike[str]],
    *,
    bag_map: BagMap | str | os.PathLike[str],
    name: str | None = None,
    description: str | None = None,
    designation: tuple[int, str, float, float] | None = None,
    skip_bad: bool = False,
    overwrite: bool = False,
) -> RosbagImport:
    """Write a traverse from ROS bags (see the module notes).

    Parameters
    ----------
    out : str or path-like
        The traverse folder to write (it appears whole or not at all).
    bags : sequence of str or path-like
        ROS 1 ``.bag`` files, ROS 2 bag folders (sqlite3 or mcap), read together.
    bag_map : BagMap, str or path-like
        MAP.yaml (see ``docs/dataset-format.md``, "Importing ROS bags").
    name, description : str, optional
    designation : (frame, camera, u, v), optional
        The designated pixel; overrides the map's ``designation``.
    skip_bad : bool
        Leave bad messages out (listed in the result) instead of refusing the bags.
    overwrite : bool
        Replace an existing traverse at ``out``.

    Returns
    -------
    RosbagImport

    Raises
    ------
    DatasetError
        For bad input (naming the bag, topic, message index or map key and what was
        expected) unless ``skip_bad`` leaves it out; always for a missing pose, joint or tf
        topic, a rig that cannot be built, or no frame left.
    """
    from rovertrack.datasets.writer import TraverseWriter

    out_p = Path(out)
    if not bags:
        msg = "import_rosbag: no bags given"
        raise DatasetError(msg)
    _check_out(out_p, overwrite)
    m = bag_map if isinstance(bag_map, BagMap) else read_bag_map(bag_map)
    problems = Problems(skip_bad)
    contents = read_bags(bags, m, problems)
    if not any(contents.images.values()):
        msg = f"{', '.join(str(b) for b in bags)}: no usable image of the map's cameras"
        raise DatasetError(msg)
    rig, _ = bag_rig(contents, m)
    tol = round(m.pose_tolerance_s * 1e9)
    groups = group_images([r for refs in contents.images.values() for r in refs],
                          round(m.pair_tolerance_s * 1e9))  # fmt: skip
    mast = set(rig.mast_cameras)
    affected: list[str] = []
    kept: list[tuple[list[ImageRef], FloatArray, Any, dict[str, float], FloatArray | None]] = []
    for g in groups:
        t = g[0].stamp_ns
        pose = _pose_at(contents.poses, t, tol)
        joints = {j: _joint_at(contents.joints.get(j, []), t, tol)
                  for j in (m.pan.joint, m.tilt.joint)}  # fmt: skip
        why = None
        if pose is None:
            why = f"no {m.pose_topic} message within {m.pose_tolerance_s} s"
        elif mast & {r.camera for r in g} and any(v is None for v in joints.values()):
            why = (
                f"no {m.joint_states_topic} sample of the mast joints within {m.pose_tolerance_s} s"
            )
        if why is not None:
            problems.report(f"images at {t / 1e9:.9f} s ({g[0].where}): {why}")
            affected.append(f"images at {t / 1e9:.9f} s ({', '.join(r.camera for r in g)}): "
                            f"dropped ({why})")  # fmt: skip
            continue
        assert pose is not None
        truth = _pose_at([(s, T, None) for s, T in contents.truth], t, tol)
        q = {k: (math.nan if v is None else v) for k, v in joints.items()}
        kept.append((g, pose[0], pose[1], q, None if truth is None else truth[0]))
    if not kept:
        msg = f"{', '.join(str(b) for b in bags)}: no frame has a pose (and mast angles)"
        raise DatasetError(msg)
    times = [g[0].stamp_ns for g, *_ in kept]
    stops, notes = _stops(contents, m, times, problems)
    frames_cams = [[r.camera for r in g] for g, *_ in kept]
    if m.stages is not None:
        keys = sorted(m.stages)
        stages = [m.stages[keys[bisect.bisect_right(keys, i) - 1]] if i >= keys[0] else "approach"
                  for i in range(len(kept))]  # fmt: skip
    else:
        stages = rule_stages(frames_cams, stops, rig)
    tol_pair = round(m.pair_tolerance_s * 1e9)
    for cam, t_img, t_log, why in problems.images:
        # the frame taken when it was logged (its stamp may be the bad part), else by stamp
        hit = [i for i, t in enumerate(times) if abs(t - t_log) <= tol_pair] or [
            i for i, t in enumerate(times) if abs(t - t_img) <= tol_pair
        ]
        where = f"frame {hit[0]}" if hit else f"no frame (image at {t_img / 1e9:.9f} s)"
        affected.append(f"{where}: no {cam} image ({why})")
    for cam in contents.dropped_cameras:
        affected.append(f"every frame: no camera {cam} (its topics are missing or bad)")
    des = designation if designation is not None else m.designation
    provenance = {
        "generator": "rovertrack import rosbag",
        "version": __version__,
        "parameters": {
            "bags": [Path(b).name for b in bags],
            "map": m.raw,
            "skip_bad": skip_bad,
            "skipped": list(problems.lines),
        },
    }
    n_bags = len(bags)
    text = description or (
        f"{len(kept)} frames from {n_bags} ROS bag{'s' if n_bags > 1 else ''} "
        f"({', '.join(Path(b).name for b in bags)}); world = {m.pose_topic}'s frame as NED"
    )
    tmp = out_p.parent / f".{out_p.name}.rosbag-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    out_p.parent.mkdir(parents=True, exist_ok=True)
    n_captures = 0
    try:
        writer = TraverseWriter(
            tmp, rig, name=name or out_p.name, description=text, image_bits=dict(contents.bits),
            provenance=provenance,
        )  # fmt: skip
        wanted = {(r.camera, r.stamp_ns) for g, *_ in kept for r in g}
        slot = {(r.camera, r.stamp_ns): i for i, (g, *_) in enumerate(kept) for r in g}
        ready: dict[int, dict[str, Any]] = {}
        left = {i: len(g) for i, (g, *_) in enumerate(kept)}
        nxt = 0
        for cam, t_img, img in iter_images(bags, m, set(wanted)):
            i = slot[(cam, t_img)]
            ready.setdefault(i, {})[cam] = img
            left[i] -= 1
            while nxt < len(kept) and left[nxt] == 0:
                g, T_est, cov, q, T_true = kept[nxt]
                for r in g:
                    model = info_at(contents.infos[r.camera], r.stamp_ns)
                    per = None
                    if model.parameters() != rig.cameras[r.camera].parameters():
                        per = model.transformed(rig.T_from_camera(r.camera, joints=q),
                                                frame=rig.base_frame)  # fmt: skip
                    writer.add_capture(
                        time_ns=times[nxt], frame=nxt, stop=stops[nxt], stage=stages[nxt],
                        camera=r.camera, image=ready[nxt][r.camera], T_world_from_rover_est=T_est,
                        pose_cov_est=cov, pan_measured_rad=q[m.pan.joint],
                        tilt_measured_rad=q[m.tilt.joint], T_world_from_rover_true=T_true,
                        model=per,
                    )  # fmt: skip
                    n_captures += 1
                ready.pop(nxt)
                nxt += 1
        if nxt != len(kept):
            msg = f"{', '.join(str(b) for b in bags)}: the images changed while being read"
            raise DatasetError(msg)
        if des is not None:
            writer.set_designation(int(des[0]), str(des[1]), [float(des[2]), float(des[3])])
        if m.target_world_m is not None:
            writer.set_target(m.target_world_m)
        writer.close()
        old = out_p.parent / f".{out_p.name}.old-{os.getpid()}"
        if out_p.exists():
            out_p.rename(old)
        tmp.rename(out_p)
        if old.exists():
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return RosbagImport(
        out_p, len(kept), n_captures, tuple(problems.lines), tuple(affected), tuple(notes)
    )
