"""``rovertrack place``: base placement at each base-placement stop of a traverse.

:func:`place_traverse` reads the target as a previous ``rovertrack run`` tracked it in the body
cameras (``RUN/NAME/frames.csv``: computed once, reported many times), runs dense stereo of the
body pair around the tracked pixel, fits the surface (:func:`~rovertrack.placement.surface.
surface_from_stereo`) and plans the move (:func:`~rovertrack.placement.base.
plan_base_placement`). It also solves the arm where the rover stands (no move): at the last
stop that is the deployment, and where the traverse has truth ``placement_err_mm`` is the
tool tip (the IK solution's forward kinematics) against the true target in that capture's
rover frame (the manifest's world target moved by the capture's true pose). The arm is the
traverse's ``rover.arm``, else a given URDF, else the packaged one on ``rover.arm_base``.
Tracking never reads truth; truth enters only the metric.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack.errors import ConfigError, DatasetError
from rovertrack.placement.arm import Arm, default_arm, load_arm
from rovertrack.placement.base import MoveLimits, PlacementParams, plan_base_placement
from rovertrack.placement.surface import SurfaceEstimate, surface_from_stereo

__all__ = ["PLACEMENT_COLUMNS", "place_traverse", "placement_csv"]

_USABLE = ("tracked", "fallback")
#: Columns of ``placement.csv`` (one row per base-placement stop).
PLACEMENT_COLUMNS = (
    "stop", "frame", "camera", "u", "v", "track_status", "status", "reason",
    "dx_m", "dy_m", "dheading_rad", "manipulability", "manipulability_here",
    "joint_margin_rad", "predicted_err_mm", "approach_sigma_rad", "surface_tilt_rad",
    "target_x_m", "target_y_m", "target_z_m", "surface_points", "deploy_status",
    "deploy_err_mm", "time_stereo_ms", "time_plan_ms",
)  # fmt: skip


def _arm_for(traverse: Any, arm_urdf: Path | None, tool_frame: str) -> tuple[Arm, str, str]:
    rig = traverse.rig
    if arm_urdf is not None:
        if rig.arm_base is None and rig.arm is None:
            msg = f"{traverse.path}/traverse.yaml: rover.arm_base: null: nowhere to mount --arm"
            raise ConfigError(msg)
        mount = rig.arm.base_frame if rig.arm is not None else rig.arm_base
        return load_arm(arm_urdf, tool_frame=tool_frame), mount, str(arm_urdf)
    if rig.arm is not None:
        try:  # the path as the traverse names it
            name = Path(rig.arm.urdf).relative_to(Path(traverse.path).resolve()).as_posix()
        except ValueError:
            name = rig.arm.urdf
        where = f"traverse.yaml: rover.arm.urdf ({name})"
        arm = load_arm(rig.arm.urdf, tool_frame=rig.arm.tool_frame, where=where)
        return arm, rig.arm.base_frame, name
    if rig.arm_base is None:
        msg = (
            f"{traverse.path}/traverse.yaml: rover: no arm and arm_base is null "
            "(give rover.arm or --arm with an arm_base frame)"
        )
        raise ConfigError(msg)
    arm = default_arm()
    return arm, rig.arm_base, arm.source


def _frames_path(run_out: Path, name: str) -> Path:
    for p in (run_out / name / "frames.csv", run_out / "frames.csv"):
        if p.is_file():
            return p
    msg = f"{run_out}: no frames.csv of traverse {name!r} (expected {run_out / name}/frames.csv)"
    raise DatasetError(msg)


def _stop_rows(frames: list[dict[str, Any]], left_cams: Mapping[str, str]) -> dict[int, Any]:
    """The last body-camera row per base-placement stop (a left camera of a stereo pair)."""
    out: dict[int, Any] = {}
    for r in frames:
        later = r["stop"] not in out or int(r["frame"]) >= int(out[r["stop"]]["frame"])
        if r["stage"] == "base_placement" and r["camera"] in left_cams and later:
            out[int(r["stop"])] = r
    return dict(sorted(out.items()))


def _surface(traverse: Any, row: Mapping[str, Any], right: str) -> tuple[SurfaceEstimate, Any]:
    from rovertrack.handoff.stereo import dense_stereo

    cap_l = traverse.capture(int(row["frame"]), str(row["camera"]))
    cap_r = traverse.capture(int(row["frame"]), right)
    m_l = traverse.camera_model(cap_l, frame="rover")
    m_r = traverse.camera_model(cap_r, frame="rover")
    pixel = np.array([float(row["u"]), float(row["v"])])
    cloud = dense_stereo(traverse.image(cap_l), traverse.image(cap_r), m_l, m_r, centre=pixel)
    return surface_from_stereo(cloud, m_l, pixel), cap_l


def place_traverse(
    traverse_path: str | Path,
    run_out: str | Path,
    *,
    arm_urdf: str | Path | None = None,
    tool_frame: str = "tool",
    params: PlacementParams | None = None,
) -> dict[str, Any]:
    """Base placement at every base-placement stop of a traverse (see the module docstring).

    Returns
    -------
    dict
        ``traverse``, ``arm`` (source, mount frame, joints), ``stops`` (one entry per stop:
        the tracked pixel, the surface, the plan's :meth:`PlacementResult.to_dict`, the
        deployment without moving and its ``deploy_err_mm`` where truth exists) and
        ``metrics`` (``placement_err_mm`` at the last stop, NaN as None; ``stops``, ``planned``).

    Raises
    ------
    RovertrackError
        A traverse, run output or URDF that cannot be used (one line naming the file).
    """
    from rovertrack.datasets import open_traverse
    from rovertrack.results.frames import read_frames

    tr = open_traverse(traverse_path)
    arm, mount, source = _arm_for(tr, None if arm_urdf is None else Path(arm_urdf), tool_frame)
    rig = tr.rig
    T_ra = rig.graph.transform(rig.base_frame, mount)
    frames = read_frames(_frames_path(Path(run_out), tr.name))
    pairs = {left: right for left, right in rig.stereo_pairs.values() if left in rig.body_cameras}
    prm = params or PlacementParams()
    here_prm = PlacementParams(**{**prm.__dict__, "limits": MoveLimits(0.0, 0.0, 0.0, 0.0)})
    stops: list[dict[str, Any]] = []
    for stop, row in _stop_rows(frames, pairs).items():
        entry: dict[str, Any] = {
            "stop": stop, "frame": int(row["frame"]), "camera": row["camera"],
            "pixel": [row["u"], row["v"]], "track_status": row["status"],
        }  # fmt: skip
        ok_px = math.isfinite(float(row["u"])) and math.isfinite(float(row["v"]))
        if row["status"] not in _USABLE or not ok_px:
            entry.update(status="failed", reason=f"no_tracked_pixel:{row['status']}")
            stops.append(entry)
            continue
        t0 = time.perf_counter()
        surf, cap = _surface(tr, row, pairs[row["camera"]])
        entry["surface"] = surf.to_dict()
        entry["time_stereo_ms"] = 1e3 * (time.perf_counter() - t0)
        if not surf.ok:
            entry.update(status="failed", reason=f"surface:{surf.reason}")
            stops.append(entry)
            continue
        args = (arm, T_ra, surf.position, surf.normal, surf.cov_position, surf.cov_normal)
        t0 = time.perf_counter()
        plan = plan_base_placement(*args, params=prm)
        entry["time_plan_ms"] = 1e3 * (time.perf_counter() - t0)
        here = plan_base_placement(*args, params=here_prm)
        entry.update(status=plan.status, reason=plan.reason, plan=plan.to_dict())
        entry["deploy"] = {
            "status": here.status, "reason": here.reason, "q": here.to_dict()["q"],
            "tool_rover_m": [None if not math.isfinite(v) else float(v)
                             for v in here.T_rover_from_tool[:3, 3]],
        }  # fmt: skip
        err = math.nan
        if here.ok and tr.target_world is not None and cap.T_world_from_rover_true is not None:
            truth = np.linalg.solve(cap.T_world_from_rover_true, np.append(tr.target_world, 1.0))
            err = 1e3 * float(np.linalg.norm(here.T_rover_from_tool[:3, 3] - truth[:3]))
            entry["deploy"]["true_target_rover_m"] = truth[:3].tolist()
        entry["deploy_err_mm"] = err if math.isfinite(err) else None
        stops.append(entry)
    last = stops[-1] if stops else None
    return {
        "traverse": tr.name,
        "arm": {
            "urdf": source,
            "mount_frame": mount,
            "tool_frame": arm.tool_frame,
            "joints": list(arm.joint_names),
        },
        "stops": stops,
        "metrics": {
            "placement_err_mm": None if last is None else last.get("deploy_err_mm"),
            "final_stop": None if last is None else last["stop"],
            "stops": len(stops),
            "planned": sum(1 for s in stops if s["status"] == "ok"),
        },
    }


def placement_csv(report: Mapping[str, Any]) -> str:
    """``placement.csv``: one row per stop of :func:`place_traverse`'s report."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PLACEMENT_COLUMNS)
    for s in report["stops"]:
        plan = s.get("plan") or {}
        surf = s.get("surface") or {}
        move = plan.get("move") or [None] * 3
        pos = surf.get("position_m") or [None] * 3
        deploy = s.get("deploy") or {}
        vals = [
            s["stop"], s["frame"], s["camera"], *s["pixel"], s["track_status"], s["status"],
            s["reason"], *move, plan.get("manipulability"), plan.get("manipulability_here"),
            plan.get("joint_margin_rad"), plan.get("predicted_err_mm"),
            plan.get("approach_sigma_rad"), plan.get("surface_tilt_rad"), *pos,
            surf.get("n_points"), deploy.get("status"), s.get("deploy_err_mm"),
            s.get("time_stereo_ms"), s.get("time_plan_ms"),
        ]  # fmt: skip
        w.writerow(["" if v is None or (isinstance(v, float) and not math.isfinite(v)) else
                    repr(v) if isinstance(v, float) else v for v in vals])  # fmt: skip
    return buf.getvalue()
