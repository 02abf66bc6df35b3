"""The closed loop: the simulator renders and moves the true rover, rovertrack decides.

:func:`approach` runs a single-command approach end to end. The world, the rig (calibrated and
true), the drift and the pointing errors are those of :mod:`rovertrack.sim.scenario`. At each
stop the simulator renders the mast pair (and, from the handoff on, the front hazard pair) at
the TRUE pose and the TRUE joint angles (commanded + pointing error + encoder bias), and hands
:class:`~rovertrack.sim.onboard.Onboard` only the images, the encoders' angles and the
odometry's pose. Onboard designates (stop 0, stereo), tracks, points the mast, chooses the drive
(an arc, a straight step when no arc is safe, or none at the goal), hands off to the hazard pair
(image handoff, geometric when it fails), plans base-placement moves and the arm's pose. The
simulator drives each command exactly (:func:`rovertrack.sim.motion.pose_on_ground`) while the
estimate follows with the odometry drift of the scenario (``scenario.drift_fraction``, ...).

Output, in a folder: ``traverse/`` (:class:`~rovertrack.datasets.TraverseWriter`; stages
panorama, approach, handoff, base_placement) and ``closed_loop.json``: the placement error
(the IK solution's tool tip, carried into the world by the TRUE pose, against the true
target, cm), stops, drive distance and time, the failure reason (``""``, ``lost_track``,
``no_safe_arc``, ``out_of_reach``, ...), and per stop the decisions and their compute time.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.geometry import apply, invert
from rovertrack.sim.config import SimConfig
from rovertrack.sim.motion import pose_on_ground
from rovertrack.sim.onboard import LoopParams, Onboard
from rovertrack.sim.rover import HAZ_CAMERAS, MAST_CAMERAS
from rovertrack.sim.scenario import _Onboard, _Run
from rovertrack.sim.scene import POINTED_CAMERA, SimulationError, choose_target, target_truth

__all__ = [
    "LOOP_JSON",
    "TRAVERSE_DIR",
    "LoopResult",
    "approach",
    "default_tracker_params",
    "loop_params",
]

#: The files of an approach's output folder: the traverse and the loop's figures.
TRAVERSE_DIR = "traverse"
LOOP_JSON = "closed_loop.json"

_NS = 1_000_000_000
#: Rover speed for the drive time (Rocky 8 / MER class), m/s, and the time a turn in place
#: takes per radian, s.
_SPEED_M_S = 0.05
_TURN_S_PER_RAD = 20.0


@dataclass(frozen=True)
class LoopResult:
    """What :func:`approach` did (the figures of ``closed_loop.json``); ``path`` is the
    traverse's folder."""

    path: Path
    status: str
    failure: str
    placement_err_cm: float
    stops: int
    drive_m: float
    drive_s: float
    seconds: float


class _Sim:
    """The simulator's side: the true pose, rendering, the drift."""

    def __init__(self, cfg: SimConfig, out: Path, overwrite: bool) -> None:
        self.run = _Run(cfg, out, overwrite=overwrite)
        self.cfg = cfg
        self.bits = cfg.rover.image_bits

    def joints(self, commanded: dict[str, float]) -> dict[str, Any]:
        """Commanded -> actual (pointing error) and measured (encoder noise) angles."""
        sc = self.cfg.scenario
        return {
            "commanded": commanded,
            "actual": self.run._noisy(commanded, sc.pointing_sigma_rad),
            "measured": self.run._noisy(commanded, sc.encoder_sigma_rad),
        }

    def capture(
        self,
        cams: tuple[str, str],
        stop: int,
        stage: str,
        T_true: FloatArray,
        est: _Onboard,
        target: FloatArray,
        joints: dict[str, Any] | None,
    ) -> tuple[tuple[NDArray[np.float32], NDArray[np.float32]], dict[str, Any]]:
        """Render and record a pair; return the images as the rover reads them (float in
        [0, 1]) and the true target pixel and visibility per camera (for the record only)."""
        from rovertrack.sim.render import sun_direction

        run, rig, cfg = self.run, self.run.rig, self.cfg
        actual = (
            {k: v + run.bias.get(k, 0.0) for k, v in joints["actual"].items()} if joints else {}
        )
        T_cams = {c: T_true @ run.rig_true.T_from_camera(c, joints=actual) for c in cams}
        renderer = run.scene.renderer_for_stop(stop, T_cams[cams[0]][:3, 3], target)
        sun = sun_direction(run.sun_azimuth, cfg.render.sun_elevation_rad)
        time_ns = round(stop * cfg.scenario.stop_interval_s * _NS) + run.frame * _NS
        images, truth = [], {}
        nan = math.nan
        for cam in cams:
            model = rig.cameras[cam]
            rendering = renderer.render(model, T_cams[cam], rng=run.rng_noise, sun_dir_world=sun)
            pixel, vis = target_truth(model, T_cams[cam], target, renderer)
            truth[cam] = (pixel, vis)
            j = joints or {}
            run.writer.add_capture(
                time_ns=time_ns, frame=run.frame, stop=stop, stage=stage, camera=cam,
                image=rendering.image, T_world_from_rover_est=est.T_est, pose_cov_est=est.cov,
                pan_measured_rad=j["measured"][rig.pan_joint] if joints else nan,
                tilt_measured_rad=j["measured"][rig.tilt_joint] if joints else nan,
                pan_commanded_rad=j["commanded"][rig.pan_joint] if joints else nan,
                tilt_commanded_rad=j["commanded"][rig.tilt_joint] if joints else nan,
                T_world_from_rover_true=T_true,
                pan_true_rad=actual[rig.pan_joint] if joints else nan,
                tilt_true_rad=actual[rig.tilt_joint] if joints else nan,
                target_pixel_true=pixel if vis != "outside" else None,
                target_visibility=vis, depth_m=rendering.range_m,
            )  # fmt: skip
            run.captures += 1
            scale = float(2**self.bits - 1)
            images.append((rendering.image.astype(np.float32) / scale).astype(np.float32))
        run.frame += 1
        return (images[0], images[1]), truth

    def drive(self, est: _Onboard, T_true: FloatArray, dT: FloatArray) -> FloatArray:
        """Execute the rover-frame motion ``dT`` on the ground; the estimate drifts."""
        T_cmd = T_true @ dT
        yaw = float(math.atan2(T_cmd[1, 0], T_cmd[0, 0]))
        T_next = pose_on_ground(self.run.scene.ground_z, T_cmd[:2, 3], yaw)
        return self.run.drive(est, T_true, T_next)


def _json(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json(x.tolist())
    if isinstance(x, np.floating | np.integer):
        return _json(x.item())
    return x


def loop_params(cfg: SimConfig, overrides: dict[str, Any] | None = None) -> LoopParams:
    """The onboard settings for ``cfg``: its ``scenario.standoff_m``, the handoff 0.4 m
    beyond it, and ``overrides`` (``LoopParams`` field -> value).

    Raises
    ------
    ConfigError
        For an unknown key or a bad value (naming the ``loop.`` key).
    """
    import dataclasses

    from rovertrack.errors import ConfigError

    sc = cfg.scenario
    base: dict[str, Any] = {"standoff_m": sc.standoff_m, "handoff_range_m": sc.standoff_m + 0.4}
    names = {f.name: f for f in dataclasses.fields(LoopParams)}
    for k, v in (overrides or {}).items():
        if k not in names:
            msg = f"--set loop.{k}: unknown key; loop keys: {', '.join(names)}"
            raise ConfigError(msg)
        default = getattr(LoopParams(), k)
        if isinstance(default, bool):
            text = str(v).strip().lower()
            if text not in ("true", "false", "1", "0"):
                msg = f"--set loop.{k}={v!r}: expected true or false"
                raise ConfigError(msg)
            base[k] = text in ("true", "1")
            continue
        try:
            base[k] = type(default)(v)
        except (TypeError, ValueError) as err:
            msg = f"--set loop.{k}={v!r}: expected a {type(default).__name__}"
            raise ConfigError(msg) from err
    try:
        return LoopParams(**base)
    except ValueError as err:
        raise ConfigError(str(err)) from err


def default_tracker_params(cfg: SimConfig) -> Any:
    """The onboard tracker's parameters for ``cfg``'s images: the tracker's defaults (made for
    1024 px images) from 512 px wide up; below, the small templates its documentation gives
    for coarse images (4-6 px LK templates at one level, a 12 px NCC template at level 0)."""
    from rovertrack.tracking.params import TrackerParams

    if min(cfg.rover.mast_width_px, cfg.rover.haz_width_px) >= 512:
        return TrackerParams()
    return TrackerParams(
        ncc_template_half_px=12, ncc_level=0, lk_template_half_px=(4, 6), lk_levels=1
    )


def approach(
    cfg: SimConfig,
    out: str | Path,
    *,
    params: LoopParams | None = None,
    tracker_params: Any = None,
    max_stops: int | None = None,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> LoopResult:
    """Run the closed loop of ``cfg`` and write the traverse and ``closed_loop.json`` to ``out``.

    Parameters
    ----------
    cfg : SimConfig
        The world, rover and errors (:func:`rovertrack.sim.config.load_config`);
        ``scenario.standoff_m`` is also the onboard navigation's standoff unless ``params``
        says otherwise.
    out : path
    params : LoopParams, optional
        The onboard system's settings (default :func:`loop_params`).
    tracker_params : TrackerParams, optional
        The onboard tracker's (default :func:`default_tracker_params`).
    max_stops : int, optional
        Approach stops before the loop gives up (``too_many_stops``); default
        ``3 * target_range_m / step_m + 5``.
    overwrite : bool
    progress : callable, optional
        Called with one line per stop.

    Returns
    -------
    LoopResult

    Raises
    ------
    SimulationError
        When the world gives no scenario (the target hidden at the panorama).
    """
    t_start = time.perf_counter()
    say = progress or (lambda _line: None)
    sc = cfg.scenario
    prm = params or loop_params(cfg)
    out = Path(out)
    if overwrite:
        (out / LOOP_JSON).unlink(missing_ok=True)
    sim = _Sim(cfg, out / TRAVERSE_DIR, overwrite)
    run, scene = sim.run, sim.run.scene
    trk = tracker_params or default_tracker_params(cfg)
    onboard = Onboard(run.rig, MAST_CAMERAS, HAZ_CAMERAS, prm, trk)
    limit = max_stops or int(3 * sc.target_range_m / sc.step_m) + 5
    stops: list[dict[str, Any]] = []
    failure, drive_m, drive_s = "", 0.0, 0.0

    # Stop 0: the panorama and the designation (the scenario's designation pixel).
    yaw0 = float(math.atan2(*(scene.target_rock_xy - scene.start_xy)[::-1]))
    T_true = pose_on_ground(scene.ground_z, scene.start_xy, yaw0)
    est = _Onboard(T_true.copy(), np.zeros((6, 6)), np.full(3, np.nan))
    target = choose_target(scene, run.rig, T_true)
    run.writer.set_target(target)
    w, h = run.rig.cameras[POINTED_CAMERA].image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    cmd = run.point(apply(invert(T_true), target), centre + np.asarray(sc.panorama_offset_px))
    joints = sim.joints(cmd["commanded"])
    images, truth = sim.capture(MAST_CAMERAS, 0, "panorama", T_true, est, target, joints)
    pixel, vis = truth[POINTED_CAMERA]
    if vis != "visible":
        msg = f"the target is {vis} in the panorama frame; try another seed"
        raise SimulationError(msg)
    run.writer.set_designation(0, POINTED_CAMERA, pixel)
    t0 = time.perf_counter()
    d = onboard.designate(images, joints["measured"], pixel, est.T_est, est.cov)
    stops.append(
        {"stop": 0, "stage": "panorama", "designation": d.status, "reason": d.reason,
         "compute_ms": 1e3 * (time.perf_counter() - t0)}
    )  # fmt: skip
    if not d.ok:
        failure = f"designation_failed:{d.reason}"
    say(f"stop 0 (panorama): designated {np.round(pixel, 1).tolist()}: {d.status} {d.reason}")

    # Approach: point, image, track, plan, drive; until the handoff.
    k, handed_off, hz_pixel = 0, False, np.full(2, np.nan)
    while not failure:
        ms = 0.0
        entry: dict[str, Any] = {}
        t0 = time.perf_counter()
        drive = onboard.plan_drive(images, joints["measured"], est.T_est)
        ms += 1e3 * (time.perf_counter() - t0)
        stops[-1]["drive"] = drive.to_dict()
        stops[-1]["compute_ms"] = stops[-1]["compute_ms"] + ms
        near = onboard.target_distance(est.T_est) <= prm.handoff_range_m
        if drive.kind == "none" and not near:
            failure = "no_safe_arc" if "no_safe_arc" in drive.reason else f"stopped:{drive.reason}"
            break
        if drive.kind == "none" or near:
            break
        if k + 1 > limit:
            failure = "too_many_stops"
            break
        k += 1
        T_true = sim.drive(est, T_true, drive.T_now_from_next)
        dist = float(math.hypot(drive.T_now_from_next[0, 3], drive.T_now_from_next[1, 3]))
        turn = abs(math.atan2(drive.T_now_from_next[1, 0], drive.T_now_from_next[0, 0]))
        drive_m += dist
        drive_s += dist / _SPEED_M_S + (turn * _TURN_S_PER_RAD if drive.kind == "straight" else 0.0)
        t0 = time.perf_counter()
        cmd_j, why = onboard.point(est.T_est)
        ms = 1e3 * (time.perf_counter() - t0)
        if cmd_j is None:
            failure = why
            break
        joints = sim.joints(cmd_j)
        near = onboard.target_distance(est.T_est) <= prm.handoff_range_m
        stage = "handoff" if near else "approach"
        images, truth = sim.capture(MAST_CAMERAS, k, stage, T_true, est, target, joints)
        step = onboard.track(images, MAST_CAMERAS, joints["measured"], est.T_est, est.cov)
        ms += step.ms
        entry = {"stop": k, "stage": stage, "pointing": why, "track": step.status,
                 "track_reason": step.reason, "pixel": step.pixel, "predicted": step.predicted,
                 "true_pixel": truth[POINTED_CAMERA][0],
                 "true_visibility": truth[POINTED_CAMERA][1], "compute_ms": ms}  # fmt: skip
        stops.append(entry)
        say(f"stop {k} ({stage}): {step.status} {step.reason}; {drive.kind} {drive.reason}")
        if onboard.missed > prm.max_missed:
            failure = "lost_track"
            break
        if near:
            handed_off = True
            haz_images, _ = sim.capture(HAZ_CAMERAS, k, stage, T_true, est, target, None)
            t0 = time.perf_counter()
            mast = (images, joints["measured"], step.pixel) if step.status == "tracked" else None
            hs, hr, hz_pixel = onboard.handoff(haz_images, est.T_est, est.cov, mast)
            entry["handoff"] = {"status": hs, "reason": hr, "pixel": hz_pixel}
            entry["compute_ms"] += 1e3 * (time.perf_counter() - t0)
            if hs != "ok":
                failure = hr if hr.startswith("handoff_") else f"handoff_failed:{hr}"
            images = haz_images
            break

    if not handed_off and not failure:  # near already at the panorama: no handoff stop
        failure = "no_handoff:target_within_handoff_range_at_start"

    # Base placement: plan, move, image the hazard pair, track; then the arm.
    result: dict[str, Any] = {}
    tool_world = np.full(3, np.nan)
    if handed_off and not failure:
        moves = 0
        while True:
            t0 = time.perf_counter()
            surf, plan = onboard.plan_base(images, hz_pixel, moves_left=prm.base_moves - moves)
            ms = 1e3 * (time.perf_counter() - t0)
            stops[-1]["compute_ms"] += ms
            stops[-1]["surface"] = surf.to_dict()
            if plan is None:
                failure = f"surface:{surf.reason}"
                break
            stops[-1]["placement"] = {
                k2: v for k2, v in plan.to_dict().items() if k2 not in ("cov_tool_m2",)
            }
            if not plan.ok:
                failure = plan.reason or "placement_failed"
                break
            left = prm.base_moves - moves
            if left > 0 and onboard.worth_moving(plan):
                pass  # drive the move below
            else:
                if left > 0:  # a move too small to drive: the arm from where the rover stands
                    surf, plan = onboard.plan_base(images, hz_pixel, moves_left=0)
                    if plan is None or not plan.ok:
                        failure = f"surface:{surf.reason}" if plan is None else plan.reason
                        break
                tool_rover = plan.T_rover_from_tool[:3, 3]
                carried = onboard.target_rover(est.T_est)
                gap = float(np.linalg.norm(surf.position - carried))
                result = {"q": plan.q, "joint_names": list(plan.joint_names),
                          "tool_rover_m": tool_rover, "target_rover_est_m": surf.position,
                          "predicted_err_mm": plan.predicted_err_mm,
                          "manipulability": plan.manipulability,
                          "carried_target_gap_m": gap}  # fmt: skip
                if gap > prm.max_deploy_disagree_m:
                    failure = "target_disagrees"
                    break
                tool_world = apply(T_true, tool_rover)
                break
            moves += 1
            k += 1
            T_true = sim.drive(est, T_true, plan.T_now_from_moved)
            dist = float(np.linalg.norm(plan.move[:2]))
            drive_m += dist
            drive_s += dist / _SPEED_M_S + abs(float(plan.move[2])) * _TURN_S_PER_RAD
            images, truth = sim.capture(HAZ_CAMERAS, k, "base_placement", T_true, est, target, None)
            step = onboard.track(images, HAZ_CAMERAS, None, est.T_est, est.cov)
            stops.append({"stop": k, "stage": "base_placement", "track": step.status,
                          "track_reason": step.reason, "pixel": step.pixel,
                          "predicted": step.predicted, "true_pixel": truth[HAZ_CAMERAS[0]][0],
                          "true_visibility": truth[HAZ_CAMERAS[0]][1],
                          "compute_ms": step.ms})  # fmt: skip
            say(f"stop {k} (base_placement): moved {dist:.2f} m; {step.status} {step.reason}")
            if step.status != "tracked":
                failure = "lost_track"
                break
            hz_pixel = step.pixel

    err_cm = 100.0 * float(np.linalg.norm(tool_world - target))
    status = "placed" if not failure and math.isfinite(err_cm) else "failed"
    path = run.writer.close()
    seconds = time.perf_counter() - t_start
    doc = {
        "status": status,
        "failure": failure,
        "placement_err_cm": err_cm,
        "stops": len(stops),
        "drive_m": drive_m,
        "drive_s": drive_s,
        "target_world_true_m": target,
        "target_world_est_m": onboard.target_world,
        "tool_world_m": tool_world,
        "arm": result,
        "compute_ms_max": max(s["compute_ms"] for s in stops),
        "stages": {
            "designation": "stereo (rovertrack.pointing.designate)",
            "tracking": "rovertrack.tracking.Tracker, predicted by predict_pixel, 3D-checked "
            "by stereo designation of the tracked pixel (not the offline runner's near-rock "
            "relief stages)",
            "pointing": "exact (rovertrack.pointing.point_camera)",
            "navigation": "plan_stop on the mast pair's dense stereo; straight step when no "
            f"arc is safe (on_no_safe_arc={prm.on_no_safe_arc})",
            "handoff": "image handoff (mast dense stereo rendered into the hazard camera and "
            "matched) around the geometric prior, the geometric one when it fails; fixed by "
            "the hazard stereo",
            "base_placement": "surface_from_stereo + plan_base_placement",
            "arm": "plan_base_placement without a move: IK to the hazard stereo's target",
        },
        "params": asdict(prm),
        "tracker_params": asdict(trk),
        "seed": cfg.seed,
        "preset": cfg.name,
        "seconds": seconds,
        "per_stop": stops,
    }
    text = json.dumps(_json(doc), indent=2) + "\n"
    from rovertrack.fileio import atomic_write_text

    atomic_write_text(out / LOOP_JSON, text)
    say(f"{status}: {failure or 'placed'}; error {err_cm:.2f} cm; {len(stops)} stops")
    return LoopResult(path, status, failure, err_cm, len(stops), drive_m, drive_s, seconds)
