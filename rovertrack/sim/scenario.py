"""A simulated single-command approach, like the paper's, written as a traverse with ground truth.

:func:`simulate` builds a Mars-Yard-like field (:mod:`rovertrack.sim.terrain`), puts the target
on a rock ``target_range_m`` ahead, and drives the default rover (:mod:`rovertrack.sim.rover`)
through the scenario of the paper:

1. **panorama** (stop 0): the mast is pointed so the target lands ``panorama_offset_px`` from
   the centre of the left mast image; that pixel is the designation.
2. **approach** (stops 1 .. K-1): stop-and-go steps of ``step_m`` along a path around the rocks
   taller than ``max_step_height_m``. At every stop the rover points the left mast camera with
   exact pointing (:func:`rovertrack.pointing.point_camera`) at the target as the onboard system
   knows it: triangulated at the previous stop from the stereo pair (true pixels plus
   ``triangulation_sigma_px`` of matching noise, through the models at the *measured* joint
   angles) and carried forward by the *estimated* motion. The estimate drifts from the truth
   (:mod:`rovertrack.sim.motion`); the head reaches the commanded angles only up to a kinematic
   pointing error (``pointing_sigma_rad``), which the logged (measured) angles do not show. So
   the target lands tens of pixels off centre, as on a real rover.
3. **handoff** (stop K): the rover stands ``standoff_m`` from the target, facing it; mast and
   front hazard pairs are imaged.
4. **base_placement** (stops K+1 ..): short motions of 10-30 cm, imaged by the hazard pair.

Calibration error (``rover.*_rotation_rad``, ``*_offset_m``, ``*_bias_rad``): the images come
from the true rig at the true joint angles, while the traverse logs the calibrated rig and the
encoders' angles (``pan_true_rad`` is the true angle, bias included), as on a rover.

Every capture records the estimated pose with its covariance, the true pose, the true target pixel
with its visibility, and the rendered range map. With drift, triangulation and pointing errors at
zero, the target lands exactly (to ~1e-6 px) on the commanded pixel of every left mast image.

Randomness comes from one seed, split into independent streams for the terrain, the scenario
(drift, pointing, matching noise) and the sensor noise; the same seed and configuration write the
same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack import __version__
from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.geometry import apply, invert
from rovertrack.sim.config import SimConfig, to_dict
from rovertrack.sim.motion import drift_covariance, pose_on_ground, propagate_estimate
from rovertrack.sim.path import obstacle_grid, plan_path, split_path
from rovertrack.sim.rover import HAZ_CAMERAS, MAST_CAMERAS, RigErrors, default_rig
from rovertrack.sim.scene import (
    POINTED_CAMERA,
    Scene,
    SimulationError,
    choose_target,
    stream,
    target_truth,
)

__all__ = ["SimulationError", "SimulationSummary", "made_with", "simulate"]

_PATH_CELL_M = 0.1
_NS = 1_000_000_000


@dataclass(frozen=True)
class SimulationSummary:
    """What :func:`simulate` wrote."""

    path: Path
    captures: int
    stops: int
    target_world: FloatArray
    designation_pixel: FloatArray
    seconds: float


@dataclass
class _Onboard:
    """What the rover believes: its pose, the pose covariance and the target in the world."""

    T_est: FloatArray
    cov: FloatArray
    target_world_est: FloatArray


def _rig_for(cfg: SimConfig, *, true: bool = False) -> Rig:
    """The calibrated rig (logged in the traverse), or the true one that takes the images."""
    r = cfg.rover
    errors = RigErrors(
        mast_head_rotation_rad=r.mast_head_rotation_rad,
        mast_head_offset_m=r.mast_head_offset_m,
        mast_stereo_rotation_rad=r.mast_stereo_rotation_rad,
        haz_rotation_rad=r.haz_rotation_rad,
        haz_offset_m=r.haz_offset_m,
    )
    return default_rig(
        mast_baseline_m=r.mast_baseline_m,
        haz_baseline_m=r.haz_baseline_m,
        rear_hazcams=r.rear_hazcams,
        arm=r.arm,
        mast_size=(r.mast_width_px, r.mast_height_px),
        haz_size=(r.haz_width_px, r.haz_height_px),
        errors=errors if true and errors != RigErrors() else None,
    )


def _heading(a: FloatArray, b: FloatArray) -> float:
    d = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    return float(math.atan2(d[1], d[0]))


class _Run:
    """One simulation: state shared by the stops."""

    def __init__(self, cfg: SimConfig, out: Path, *, overwrite: bool) -> None:
        from rovertrack.datasets import TraverseWriter

        self.cfg = cfg
        self.rig = _rig_for(cfg)
        self.rig_true = _rig_for(cfg, true=True)
        r = cfg.rover
        self.bias = {self.rig.pan_joint: r.pan_bias_rad, self.rig.tilt_joint: r.tilt_bias_rad}
        self.rng, self.rng_noise = stream(cfg, "scenario"), stream(cfg, "noise")
        self.scene = Scene(cfg)
        self.writer = TraverseWriter(
            out,
            self.rig,
            name=cfg.name,
            description=(
                f"Simulated Mars-Yard approach: target {cfg.scenario.target_range_m:g} m away, "
                f"seed {cfg.seed}"
            ),
            image_bits=cfg.rover.image_bits,
            provenance=_provenance(cfg, self.scene),
            overwrite=overwrite,
        )
        self.frame = 0
        self.captures = 0
        self.sun_azimuth = cfg.render.sun_azimuth_rad

    # ---------------------------------------------------------------- motion
    def drive(self, onboard: _Onboard, T_true: FloatArray, T_next: FloatArray) -> FloatArray:
        """Move the rover to ``T_next``: the estimate follows with odometry drift; returns it."""
        sc = self.cfg.scenario
        dT = invert(T_true) @ T_next
        Q = drift_covariance(
            float(np.linalg.norm(dT[:2, 3])),
            float(math.atan2(dT[1, 0], dT[0, 0])),
            drift_fraction=sc.drift_fraction,
            heading_drift_rad_per_m=sc.heading_drift_rad_per_m,
            attitude_sigma_rad=sc.attitude_sigma_rad,
        )
        onboard.T_est, onboard.cov = propagate_estimate(onboard.T_est, onboard.cov, dT, Q, self.rng)
        self.sun_azimuth += sc.sun_azimuth_step_rad
        return T_next

    # ---------------------------------------------------------------- joints and pointing
    def _noisy(self, commanded: dict[str, float], sigma: float) -> dict[str, float]:
        return {
            k: v + float(self.rng.normal(0.0, sigma)) if sigma > 0 else v
            for k, v in commanded.items()
        }

    def point(self, target_rover: FloatArray, pixel: FloatArray | None = None) -> dict[str, Any]:
        """Commanded, actual and measured mast angles that aim at ``target_rover``."""
        from rovertrack.pointing import point_camera

        res = point_camera(self.rig, POINTED_CAMERA, target_rover, pixel=pixel)
        clamped = None if res.status == "ok" else self._nearest_within_limits(res)
        if res.status != "ok" and clamped is None:
            msg = f"exact pointing failed at frame {self.frame}: {res.reason}"
            raise SimulationError(msg)
        commanded: dict[str, float] = res.joints() if clamped is None else clamped
        actual = self._noisy(commanded, self.cfg.scenario.pointing_sigma_rad)
        measured = self._noisy(commanded, self.cfg.scenario.encoder_sigma_rad)
        return {"commanded": commanded, "actual": actual, "measured": measured}

    def _nearest_within_limits(self, res: Any) -> dict[str, float] | None:
        """What a rover does when the exact angles lie past a joint limit: the in-front solution
        clamped into the limits (the target lands off the commanded pixel, maybe out of view)."""
        rig = self.rig
        names = (rig.pan_joint, rig.tilt_joint)
        best, best_cost = None, math.inf
        for sol in res.solutions:
            if not sol.in_front:
                continue
            q = dict(zip(names, (sol.pan_rad, sol.tilt_rad), strict=True))
            clamped = {}
            for n, v in q.items():
                lim = rig.graph.joint(n).limits
                clamped[n] = v if lim is None else min(max(v, lim[0]), lim[1])
            cost = sum(abs(clamped[n] - q[n]) for n in names)
            if cost < best_cost:
                best, best_cost = clamped, cost
        return best

    # ---------------------------------------------------------------- imaging
    def image_pair(
        self,
        cams: tuple[str, str],
        stop: int,
        stage: str,
        T_true: FloatArray,
        onboard: _Onboard,
        target_world: FloatArray,
        joints: dict[str, Any] | None,
    ) -> dict[str, tuple[FloatArray, str]]:
        """Render and record a stereo pair; return each camera's true target pixel, visibility."""
        from rovertrack.sim.render import sun_direction

        rig, cfg = self.rig, self.cfg
        # The true rig at the true angles (the encoders' zero offsets added) takes the images.
        actual = (
            {k: v + self.bias.get(k, 0.0) for k, v in joints["actual"].items()} if joints else {}
        )
        if joints and not any(self.bias.values()):
            actual = joints["actual"]
        T_cams = {c: T_true @ self.rig_true.T_from_camera(c, joints=actual) for c in cams}
        renderer = self.scene.renderer_for_stop(stop, T_cams[cams[0]][:3, 3], target_world)
        sun = sun_direction(self.sun_azimuth, cfg.render.sun_elevation_rad)
        time_ns = round(stop * cfg.scenario.stop_interval_s * _NS) + self.frame * _NS
        truth: dict[str, tuple[FloatArray, str]] = {}
        for cam in cams:
            model = rig.cameras[cam]
            rendering = renderer.render(model, T_cams[cam], rng=self.rng_noise, sun_dir_world=sun)
            pixel, vis = target_truth(model, T_cams[cam], target_world, renderer)
            truth[cam] = (pixel, vis)
            nan = math.nan
            self.writer.add_capture(
                time_ns=time_ns,
                frame=self.frame,
                stop=stop,
                stage=stage,
                camera=cam,
                image=rendering.image,
                T_world_from_rover_est=onboard.T_est,
                pose_cov_est=onboard.cov,
                pan_measured_rad=joints["measured"][rig.pan_joint] if joints else nan,
                tilt_measured_rad=joints["measured"][rig.tilt_joint] if joints else nan,
                pan_commanded_rad=joints["commanded"][rig.pan_joint] if joints else nan,
                tilt_commanded_rad=joints["commanded"][rig.tilt_joint] if joints else nan,
                T_world_from_rover_true=T_true,
                pan_true_rad=actual[rig.pan_joint] if joints else nan,
                tilt_true_rad=actual[rig.tilt_joint] if joints else nan,
                target_pixel_true=pixel if vis != "outside" else None,
                target_visibility=vis,
                depth_m=rendering.range_m,
            )
            self.captures += 1
        self.frame += 1
        return truth

    def triangulate_onboard(
        self, truth: dict[str, tuple[FloatArray, str]], joints: dict[str, Any], onboard: _Onboard
    ) -> None:
        """The rover's stereo fix of the target: true pixels + matching noise, measured joints."""
        from rovertrack.calib.stereo import triangulate

        (pl, vl), (pr, vr) = truth[MAST_CAMERAS[0]], truth[MAST_CAMERAS[1]]
        if vl != "visible" or vr != "visible":
            return  # lost from view: carry the last fix forward
        sigma = self.cfg.scenario.triangulation_sigma_px
        noise = self.rng.normal(0.0, sigma, size=(2, 2)) if sigma > 0 else np.zeros((2, 2))
        left = self.rig.camera_in(MAST_CAMERAS[0], joints=joints["measured"])
        right = self.rig.camera_in(MAST_CAMERAS[1], joints=joints["measured"])
        tri = triangulate(left, right, pl + noise[0], pr + noise[1], sigma_px=max(sigma, 1e-3))
        if bool(tri.valid):
            onboard.target_world_est = apply(onboard.T_est, tri.points)


def _approach_stops(run: _Run) -> tuple[FloatArray, FloatArray]:
    """Stop positions (K, 2) and headings (K,) from the start to the handoff stop."""
    sc, scene = run.cfg.scenario, run.scene
    rocks = scene.terrain.rocks
    tall = rocks.heights_m > sc.max_step_height_m
    near_target = np.linalg.norm(rocks.centres[:, :2] - scene.target_rock_xy, axis=1) < 1e-6
    obstacles = tall & ~near_target
    size = run.cfg.terrain.size_m
    n = round(size / _PATH_CELL_M) + 1
    origin = np.array([-size / 2.0, -size / 2.0])
    blocked = obstacle_grid(
        rocks.centres[obstacles, :2],
        rocks.radii_m[obstacles],
        clearance_m=sc.rover_half_width_m,
        origin_xy=origin,
        shape=(n, n),
        cell_m=_PATH_CELL_M,
    )
    path = plan_path(scene.start_xy, scene.goal_xy, blocked, origin_xy=origin, cell_m=_PATH_CELL_M)
    if path is None:
        msg = (
            "no path around the rocks from the start to the target; lower "
            "terrain.rock_abundance or try another seed"
        )
        raise SimulationError(msg)
    stops = split_path(path, sc.step_m)
    prev = np.vstack([scene.start_xy, stops[:-1]])
    yaws = np.array([_heading(a, b) for a, b in zip(prev, stops, strict=True)])
    yaws[-1] = _heading(stops[-1], scene.target_rock_xy)  # face the target at the handoff stop
    return stops, yaws


#: Parameters added after traverses were first written, with the value that makes what was
#: written before they existed (a manifest without the key was made with that value).
_ADDED_KEYS: dict[str, Any] = {
    "noise_draw": 0,
    "render": {
        "albedo_source": "builtin",
        "albedo_texel_m": 0.003,
        "albedo_seed": 0,
        "mipmap": True,
        "haze": 0.0,
    },
    "terrain": {"rock_shapes": [1.0, 0.0, 0.0, 0.0]},
    "rover": {
        "mast_head_rotation_rad": [0.0, 0.0, 0.0],
        "mast_head_offset_m": [0.0, 0.0, 0.0],
        "mast_stereo_rotation_rad": [0.0, 0.0, 0.0],
        "haz_rotation_rad": [0.0, 0.0, 0.0],
        "haz_offset_m": [0.0, 0.0, 0.0],
        "pan_bias_rad": 0.0,
        "tilt_bias_rad": 0.0,
    },
    "scenario": {"designation_kind": "rock_face", "pebble_diameter_m": [0.05, 0.1]},
}


def _without_added(values: dict[str, Any], added: dict[str, Any]) -> dict[str, Any]:
    """``values`` less the keys that hold their ``added`` value (recursively)."""
    out = {}
    for k, v in values.items():
        a = added.get(k, _MISSING)
        if isinstance(a, dict) and isinstance(v, dict):
            out[k] = _without_added(v, a)
        elif a is _MISSING or a != v:
            out[k] = v
    return out


_MISSING = object()


def _provenance(cfg: SimConfig, scene: Scene) -> dict[str, Any]:
    """The traverse's provenance: the parameters and, for photographic albedo, which
    photographs the seed picked."""
    params = to_dict(cfg)
    # A traverse of one of the classic worlds (every scene-family key at the value of the
    # traverses made before those keys) writes the manifest it always did; any other writes all.
    classic = all(
        params[section][k] == v
        for section, keys in _SCENE_FAMILY_KEYS.items()
        for k, v in keys.items()
    )
    out: dict[str, Any] = {
        "generator": "rovertrack simulate",
        "version": __version__,
        "parameters": _without_added(params, _SCENE_FAMILY_KEYS) if classic else params,
    }
    sources = getattr(scene.renderer.textures, "sources", None)
    if sources is not None:
        out["albedo_photos"] = {"ground": list(sources[:2]), "rocks": sources[2]}
    return out


#: The scene-family keys, written to a manifest only where they differ from these values.
_SCENE_FAMILY_KEYS = {k: v for k, v in _ADDED_KEYS.items() if k != "noise_draw"}


def _with_added(stored: dict[str, Any], added: dict[str, Any]) -> dict[str, Any]:
    """``stored`` with the keys it lacks from ``added`` (recursively)."""
    out = dict(stored)
    for k, v in added.items():
        if k not in out:
            out[k] = v
        elif isinstance(v, dict) and isinstance(out[k], dict):
            out[k] = _with_added(out[k], v)
    return out


def made_with(path: str | Path, cfg: SimConfig) -> bool:
    """Whether the traverse at ``path`` was simulated with exactly this configuration.

    Reads its manifest's provenance; False when there is none or it cannot be read. Callers
    use it to reuse a traverse instead of simulating it again.
    """
    import yaml

    manifest = Path(path) / "traverse.yaml"
    try:
        doc = yaml.safe_load(manifest.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return False
    prov = doc.get("provenance") if isinstance(doc, dict) else None
    stored = prov.get("parameters") if isinstance(prov, dict) else None
    if not isinstance(stored, dict):
        return False
    # Keys added since, at the value that reproduces what was made before they existed.
    return _with_added(stored, _ADDED_KEYS) == to_dict(cfg)


def simulate(
    cfg: SimConfig,
    out: str | Path,
    *,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> SimulationSummary:
    """Simulate the traverse ``cfg`` describes and write it to the folder ``out``.

    Parameters
    ----------
    cfg : SimConfig
        From :func:`rovertrack.sim.config.load_config`.
    out : path
        Traverse folder to write (see ``docs/dataset-format.md``).
    overwrite : bool
        Replace an existing traverse there.
    progress : callable, optional
        Called with a line of text after each stop.

    Raises
    ------
    SimulationError
        When the configuration gives no valid scenario (the message says which and what to change).
    """
    import time

    t0 = time.perf_counter()
    say = progress or (lambda _line: None)
    run = _Run(cfg, Path(out), overwrite=overwrite)
    rig, sc, scene = run.rig, cfg.scenario, run.scene
    mast_pair = (MAST_CAMERAS[0], MAST_CAMERAS[1])

    # Stop 0: the panorama frame, and the designation.
    yaw0 = _heading(scene.start_xy, scene.target_rock_xy)
    T_true = pose_on_ground(scene.ground_z, scene.start_xy, yaw0)
    onboard = _Onboard(T_true.copy(), np.zeros((6, 6)), np.full(3, np.nan))
    target = choose_target(scene, rig, T_true)
    run.writer.set_target(target)
    w, h = rig.cameras[POINTED_CAMERA].image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    joints = run.point(apply(invert(T_true), target), centre + np.asarray(sc.panorama_offset_px))
    truth = run.image_pair(mast_pair, 0, "panorama", T_true, onboard, target, joints)
    pixel, vis = truth[POINTED_CAMERA]
    if vis != "visible":
        msg = f"the target is {vis} in the panorama frame; try another seed"
        raise SimulationError(msg)
    run.writer.set_designation(0, POINTED_CAMERA, pixel)
    run.triangulate_onboard(truth, joints, onboard)
    say(f"stop 0 (panorama): target at {np.round(target, 2).tolist()}, designated {pixel.round(1)}")

    # Approach and handoff.
    stops, yaws = _approach_stops(run)
    for k, (xy, yaw) in enumerate(zip(stops, yaws, strict=True), start=1):
        T_true = run.drive(onboard, T_true, pose_on_ground(scene.ground_z, xy, float(yaw)))
        handoff = k == len(stops)
        stage = "handoff" if handoff else "approach"
        joints = run.point(apply(invert(onboard.T_est), onboard.target_world_est))
        truth = run.image_pair(mast_pair, k, stage, T_true, onboard, target, joints)
        run.triangulate_onboard(truth, joints, onboard)
        if handoff:
            run.image_pair(HAZ_CAMERAS, k, stage, T_true, onboard, target, None)
        off = truth[POINTED_CAMERA][0] - centre
        say(f"stop {k} ({stage}): target {truth[POINTED_CAMERA][1]}, {np.hypot(*off):.1f} px off")

    # Base placement: short crab motions, tracked in the hazard cameras.
    n_stops = len(stops)
    for m in range(sc.base_placement_moves):
        k = n_stops + 1 + m
        length = float(run.rng.uniform(*sc.base_placement_range_m))
        # A crab move that refines the standoff: towards the target when it is farther than
        # standoff_m, away from it when nearer, up to 60 deg to either side.
        target_rover = apply(invert(T_true), target)
        ahead = float(np.hypot(target_rover[0], target_rover[1])) > sc.standoff_m
        angle = float(run.rng.uniform(-math.pi / 3, math.pi / 3)) + (0.0 if ahead else math.pi)
        angle += float(math.atan2(target_rover[1], target_rover[0]))
        d_rover = length * np.array([math.cos(angle), math.sin(angle)])
        R2 = T_true[:2, :2]
        xy = T_true[:2, 3] + R2 @ d_rover
        yaw = float(math.atan2(T_true[1, 0], T_true[0, 0])) + float(run.rng.normal(0.0, 0.03))
        T_true = run.drive(onboard, T_true, pose_on_ground(scene.ground_z, xy, yaw))
        truth = run.image_pair(HAZ_CAMERAS, k, "base_placement", T_true, onboard, target, None)
        say(f"stop {k} (base_placement): moved {length:.2f} m, target {truth[HAZ_CAMERAS[0]][1]}")

    path = run.writer.close()
    return SimulationSummary(
        path=path,
        captures=run.captures,
        stops=n_stops + 1 + sc.base_placement_moves,
        target_world=target,
        designation_pixel=pixel,
        seconds=time.perf_counter() - t0,
    )
