"""The rover's side of the closed loop: images, logged joints and estimated poses in, commands out.

:class:`Onboard` holds what the rover knows (the calibrated rig, the arm, the tracked 3D target
in the world of the *estimated* poses) and makes every decision of a single-command approach:
the stereo designation (:func:`rovertrack.pointing.designate`), the mast pointing
(:func:`rovertrack.pointing.point_camera`), tracking (:class:`rovertrack.tracking.Tracker`,
predicted by :func:`rovertrack.pointing.predict_pixel` and checked in 3D by stereo), the drive
(:func:`rovertrack.navigation.plan_stop` on the mast pair's dense stereo, or a straight step
when the map has no safe arc), the handoff to the front hazard pair, base placement
(:func:`rovertrack.placement.surface_from_stereo`, :func:`rovertrack.placement.base.
plan_base_placement`) and the arm's final pose. Nothing here reads the simulator's truth: the
methods take images, measured joint angles and the odometry's pose only, so the same code
could run on a rover. :mod:`rovertrack.sim.closed_loop` drives it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.geometry import apply, invert

__all__ = ["DriveCommand", "LoopParams", "Onboard", "TrackStep", "decide_drive"]


@dataclass(frozen=True)
class LoopParams:
    """The onboard system's settings.

    Attributes
    ----------
    standoff_m : float
        Navigation goal distance short of the target (base placement does the rest).
    handoff_range_m : float
        The hazard cameras take over when the estimated target is this near (horizontal).
    joint_sigma_rad : float
        Pointing accuracy of the mast head assumed by the prediction and the designation.
    max_target_jump_m : float
        A stereo fix of a tracked pixel farther than this from the carried target is rejected
        (the 3D check): the track stays at the prediction and the answer counts as missed.
    max_missed : int
        Consecutive stops without a verified track after which the loop stops (``lost_track``).
    base_moves : int
        Most base-placement moves before the arm is deployed.
    min_move_m : float
        A planned base move shorter than this (and under 3 deg of turn) is not driven.
    straight_step_m : float
        Length of the straight step towards the goal when no arc is safe.
    on_no_safe_arc : {"straight", "stop"}
        What to do when the map has no safe arc.
    max_deploy_disagree_m : float
        At deployment, the hazard stereo's target farther than this from the carried
        estimate flags ``target_disagrees`` (a track on the wrong rock) and the arm stays.
    max_surface_tilt_deg : float
        Steepest surface the tool is placed on (the placement's ``max_surface_tilt_rad``;
        a rock face steeper than this ends the loop with ``surface_too_steep``). 75 deg, not
        the placement's 45 (made for level ground): the simulator's default targets are rock
        faces, which the hazard stereo measures at 50-62 deg on the small preset's seeds 0-3;
        up to 75 deg the IK's reach and joint margins decide.
    base_move_max_m, base_turn_max_deg : float
        Limits of one base-placement move (forward, back and crab; turn). Short moves keep
        the hazard camera's view of the target close enough for the tracker to follow it;
        a longer one is driven in several, replanned after each (0.2 m and 5 deg: chosen on
        small seeds 0-9 and demo seed 200, where 0.3 m and 15 deg lost the track).
    view_margin_px : float
        A move is allowed only where the target stays this far inside the left hazard
        image (the tracker needs it in view after the move).
    require_image_handoff : bool
        End the loop (``handoff_unverified``) when the image handoff failed and only the
        geometric one (the carried target projected, unconfirmed by any image) is left: a
        drifted mast track then puts the tool centimetres off with nothing to say so.
    pointing : {"exact", "naive"}
        The mast pointing: :func:`~rovertrack.pointing.point_camera`, or the baseline
        :func:`~rovertrack.pointing.point_camera_naive` (aim the head as if the camera sat on
        the axes).
    handoff : {"image", "geometric"}
        The handoff: the image one (geometric when it fails), or the geometric one alone
        (the baseline; ``require_image_handoff`` is then not applied).
    """

    standoff_m: float = 1.0
    handoff_range_m: float = 1.4
    joint_sigma_rad: float = 0.012
    max_target_jump_m: float = 0.25
    max_missed: int = 2
    base_moves: int = 4
    min_move_m: float = 0.02
    straight_step_m: float = 0.5
    on_no_safe_arc: str = "straight"
    max_deploy_disagree_m: float = 0.15
    max_surface_tilt_deg: float = 75.0
    base_move_max_m: float = 0.2
    base_turn_max_deg: float = 5.0
    view_margin_px: float = 24.0
    require_image_handoff: bool = True
    pointing: str = "exact"
    handoff: str = "image"

    def __post_init__(self) -> None:
        if self.pointing not in ("exact", "naive"):
            msg = f"loop.pointing: expected exact or naive, got {self.pointing!r}"
            raise ValueError(msg)
        if self.handoff not in ("image", "geometric"):
            msg = f"loop.handoff: expected image or geometric, got {self.handoff!r}"
            raise ValueError(msg)
        if self.on_no_safe_arc not in ("straight", "stop"):
            msg = f"loop.on_no_safe_arc: expected straight or stop, got {self.on_no_safe_arc!r}"
            raise ValueError(msg)
        for key in ("standoff_m", "handoff_range_m", "max_target_jump_m", "straight_step_m"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                msg = f"loop.{key}: expected a distance > 0 m, got {v!r}"
                raise ValueError(msg)
        if self.max_missed < 0 or self.base_moves < 0:
            msg = "loop.max_missed, loop.base_moves: expected integers >= 0"
            raise ValueError(msg)


@dataclass(frozen=True)
class TrackStep:
    """One image's tracking decision: the tracker's status and whether the 3D target moved."""

    status: str
    reason: str
    pixel: FloatArray
    target_updated: bool
    ms: float
    predicted: FloatArray = field(default_factory=lambda: np.full(2, np.nan))


@dataclass(frozen=True)
class DriveCommand:
    """A drive decision: ``T_now_from_next`` (rover frame), identity when ``kind`` is
    ``"none"`` (at the goal, or stopped)."""

    kind: str  # "arc", "straight", "none"
    reason: str
    T_now_from_next: FloatArray = field(repr=False)
    curvature: float = math.nan
    length_m: float = math.nan
    ms: float = 0.0
    map_ms: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "kind": self.kind,
            "reason": self.reason,
            "curvature": num(self.curvature),
            "length_m": num(self.length_m),
            "dx_m": float(self.T_now_from_next[0, 3]),
            "dy_m": float(self.T_now_from_next[1, 3]),
            "dheading_rad": float(
                math.atan2(self.T_now_from_next[1, 0], self.T_now_from_next[0, 0])
            ),
            "ms": self.ms,
            "map_ms": self.map_ms,
        }


def _planar(dx: float, dy: float, dyaw: float) -> FloatArray:
    c, s = math.cos(dyaw), math.sin(dyaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [dx, dy]
    return T


class Onboard:
    """What the rover knows and decides (see the module docstring).

    Parameters
    ----------
    rig : Rig
        The calibrated rig (as logged), never the simulator's true one.
    mast : (str, str)
        Left and right mast cameras (the left one is pointed and tracked).
    haz : (str, str)
        Left and right front hazard cameras.
    params : LoopParams
    tracker_params : TrackerParams, optional
        The tracker's (default: its defaults, made for 1024 px images).
    """

    def __init__(
        self,
        rig: Rig,
        mast: tuple[str, str],
        haz: tuple[str, str],
        params: LoopParams | None = None,
        tracker_params: Any = None,
    ) -> None:
        from rovertrack.placement.arm import default_arm, load_arm
        from rovertrack.tracking.params import TrackerParams

        self.rig, self.mast, self.haz = rig, mast, haz
        self.p = params or LoopParams()
        if rig.arm is not None:
            self.arm = load_arm(rig.arm.urdf, tool_frame=rig.arm.tool_frame)
            mount = rig.arm.base_frame
        elif rig.arm_base is not None:
            self.arm, mount = default_arm(), rig.arm_base
        else:
            msg = "rig: no arm and arm_base is null: nowhere to mount the arm"
            raise ValueError(msg)
        self.T_rover_from_arm = rig.graph.transform(rig.base_frame, mount)
        self.tracker_params = tracker_params or TrackerParams()
        self.tracker: Any = None
        self.camera = mast[0]
        self.target_world = np.full(3, np.nan)
        self.target_cov = np.eye(3)
        self.missed = 0
        self.last_range = math.nan
        self.last_model: Any = None  # the tracked camera's world model at its last image
        self.frame = 0

    # ------------------------------------------------------------------ helpers
    def _joint_cov(self) -> FloatArray:
        return np.eye(2) * self.p.joint_sigma_rad**2

    def _models(self, cams: tuple[str, str], joints: dict[str, float] | None) -> tuple[Any, Any]:
        return (
            self.rig.camera_in(cams[0], joints=joints),
            self.rig.camera_in(cams[1], joints=joints),
        )

    def target_rover(self, T_est: FloatArray) -> FloatArray:
        """The carried target in the rover frame of the estimated pose."""
        return apply(invert(T_est), self.target_world)

    def target_distance(self, T_est: FloatArray) -> float:
        """Horizontal distance of the carried target from the rover origin, metres."""
        t = self.target_rover(T_est)
        return float(np.hypot(t[0], t[1]))

    def _stereo_fix(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        cams: tuple[str, str],
        joints: dict[str, float] | None,
        pixel: FloatArray,
        T_est: FloatArray,
        cov: FloatArray,
    ) -> Any:
        from rovertrack.pointing import designate, with_joint_uncertainty

        ml, mr = self._models(cams, joints)
        d = designate(images[0], images[1], ml, mr, pixel, T_world_from_rover=T_est, pose_cov=cov)
        if d.ok and joints is not None:
            d = with_joint_uncertainty(
                d, self.rig, cams[0], joints, self._joint_cov(), T_world_from_rover=T_est
            )
        return d

    # ------------------------------------------------------------------ decisions
    def designate(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        joints: dict[str, float],
        pixel: FloatArray,
        T_est: FloatArray,
        cov: FloatArray,
    ) -> Any:
        """Stop 0: the designated left-mast pixel in 3D (stereo); starts the mast tracker.

        Returns the :class:`~rovertrack.pointing.Designation3D` (``ok`` False: nothing started).
        """
        from rovertrack.tracking.tracker import Tracker

        d = self._stereo_fix(images, self.mast, joints, pixel, T_est, cov)
        if d.ok:
            self.target_world = np.asarray(d.point_world, dtype=np.float64)
            self.target_cov = np.asarray(d.cov_world, dtype=np.float64)
            self.tracker = Tracker(self.tracker_params)
            self.tracker.start(images[0], pixel)
            self.last_range = float(d.range_m)
            self.last_model = self.rig.camera_in(self.mast[0], joints=joints).transformed(
                T_est, frame="world"
            )
        return d

    def point(self, T_est: FloatArray) -> tuple[dict[str, float] | None, str]:
        """Exact pointing of the left mast camera at the carried target: commanded joints, or
        None with the reason; past a joint limit, the in-front solution clamped into it."""
        from rovertrack.pointing import point_camera, point_camera_naive

        solve = point_camera if self.p.pointing == "exact" else point_camera_naive
        res = solve(self.rig, self.mast[0], self.target_rover(T_est))
        if res.status == "ok":
            return res.joints(), ""
        names = (self.rig.pan_joint, self.rig.tilt_joint)
        best, best_cost = None, math.inf
        for sol in res.solutions:
            if not sol.in_front:
                continue
            q = dict(zip(names, (sol.pan_rad, sol.tilt_rad), strict=True))
            clamped = {}
            for n, v in q.items():
                lim = self.rig.graph.joint(n).limits
                clamped[n] = v if lim is None else min(max(v, lim[0]), lim[1])
            c = sum(abs(clamped[n] - q[n]) for n in names)
            if c < best_cost:
                best, best_cost = clamped, c
        if best is None:
            return None, f"pointing_failed:{res.reason}"
        return best, f"pointing_clamped:{res.reason}"

    def track(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        cams: tuple[str, str],
        joints: dict[str, float] | None,
        T_est: FloatArray,
        cov: FloatArray,
    ) -> TrackStep:
        """Track the target in a new left image, verify it by stereo, move the 3D target.

        A tracked pixel whose stereo fix lies within ``max_target_jump_m`` of the carried
        target (the 3D check) replaces it; anything else keeps the carried target, undoes the
        tracker's update and counts as a missed stop.
        """
        from rovertrack.pointing import predict_pixel

        t0 = time.perf_counter()
        self.frame += 1
        pred = predict_pixel(
            self.rig, cams[0], self.target_world, T_est, joints,
            pose_cov=cov, target_cov=self.target_cov,
            joint_cov=self._joint_cov() if joints is not None else None,
        )  # fmt: skip
        if pred.status not in ("ok", "outside_image"):
            self.missed += 1
            return TrackStep("lost", f"prediction_{pred.status}", pred.pixel, False, _ms(t0))
        from rovertrack.tracking.warp_prediction import predict_warp

        centre = self.rig.T_from_camera(cams[0], joints=joints)[:3, 3]
        rng = float(np.linalg.norm(self.target_rover(T_est) - centre))
        scale = self.last_range / rng if math.isfinite(self.last_range) and rng > 0 else 1.0
        model_now = self.rig.camera_in(cams[0], joints=joints).transformed(T_est, frame="world")
        warp = None
        if self.last_model is not None:
            warp = predict_warp(self.last_model, model_now, self.target_world)
        res = self.tracker.update(
            images[0], pred, frame=self.frame, camera=cams[0], expected_scale=scale,
            expected_warp=warp,
        )  # fmt: skip
        self.last_model = model_now
        if res.status != "tracked":
            self.missed += 1
            return TrackStep(res.status, res.reason, res.pixel, False, _ms(t0), pred.pixel)
        d = self._stereo_fix(images, cams, joints, res.pixel, T_est, cov)
        jump = (
            float(np.linalg.norm(np.asarray(d.point_world) - self.target_world))
            if d.ok
            else math.inf
        )
        if not d.ok or jump > self.p.max_target_jump_m:
            self.tracker.reject_last()
            self.missed += 1
            why = f"check_3d_failed:{d.reason}" if not d.ok else f"check_3d_jump_{jump:.2f}m"
            return TrackStep("fallback", why, res.pixel, False, _ms(t0), pred.pixel)
        self.target_world = np.asarray(d.point_world, dtype=np.float64)
        self.target_cov = np.asarray(d.cov_world, dtype=np.float64)
        self.last_range = float(d.range_m)
        self.missed = 0
        return TrackStep("tracked", res.reason, res.pixel, True, _ms(t0), pred.pixel)

    def plan_drive(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        joints: dict[str, float],
        T_est: FloatArray,
    ) -> DriveCommand:
        """The drive toward the goal ``standoff_m`` short of the carried target: the
        navigation's arc on the mast pair's dense stereo, or a straight step (turn to face the
        goal, then drive) when no arc is safe; ``kind="none"`` at the goal."""
        from rovertrack.handoff.stereo import StereoParams, dense_stereo

        t0 = time.perf_counter()
        ml, mr = self._models(self.mast, joints)
        c_left = self.rig.T_from_camera(self.mast[0], joints=joints)[:3, 3]
        height = -float(c_left[2])
        sp = StereoParams(roi_half_px=None, min_depth_m=max(0.3, 0.5 * height))
        sc = dense_stereo(images[0], images[1], ml, mr, params=sp)
        if sc.ok:
            ray = sc.points - c_left
            r = np.linalg.norm(ray, axis=1)
            with np.errstate(invalid="ignore"):
                keep = sc.valid & (ray[:, 2] >= math.sin(0.02) * r)
            pts = sc.points[keep]
        else:
            pts = np.zeros((0, 3))
        return decide_drive(pts, T_est, self.target_world, self.p, t0)

    def handoff(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        T_est: FloatArray,
        cov: FloatArray,
        mast: tuple[tuple[NDArray[Any], NDArray[Any]], dict[str, float], FloatArray] | None = None,
    ) -> tuple[str, str, FloatArray]:
        """Hand the target to the left hazard camera and start its tracker.

        With ``mast`` (the stop's mast images, measured joints and tracked pixel), the image
        handoff (:func:`rovertrack.handoff.core.image_handoff`: the mast pair's dense stereo
        around the target rendered into the hazard camera and matched, searched around the
        geometric prior); without it, or when it fails (its reason is kept, ``+geometric``),
        the geometric handoff (the carried target projected), refused when
        ``require_image_handoff``. The pixel is then fixed by the hazard stereo (the 3D
        check). Returns status, reason, pixel.
        """
        from rovertrack.pointing import predict_pixel
        from rovertrack.tracking.tracker import Tracker

        pred = predict_pixel(self.rig, self.haz[0], self.target_world, T_est, None)
        if not pred.ok:
            return "failed", f"handoff_prediction_{pred.status}", pred.pixel
        pixel, why = np.asarray(pred.pixel, dtype=np.float64), "geometric"
        if mast is not None and self.p.handoff == "image":
            got = self._image_handoff(images[0], mast, T_est)
            if isinstance(got, str):
                why = f"{got}+geometric"
            else:
                pixel, why = got, "image"
        if why != "image" and self.p.require_image_handoff and self.p.handoff == "image":
            return "failed", f"handoff_unverified:{why}", pixel
        d = self._stereo_fix(images, self.haz, None, pixel, T_est, cov)
        if not d.ok:
            return "failed", f"handoff_stereo:{d.reason}", pixel
        jump = float(np.linalg.norm(np.asarray(d.point_world) - self.target_world))
        if jump > self.p.max_target_jump_m:
            return "failed", f"handoff_jump_{jump:.2f}m", pixel
        self.target_world = np.asarray(d.point_world, dtype=np.float64)
        self.target_cov = np.asarray(d.cov_world, dtype=np.float64)
        self.tracker = Tracker(self.tracker_params)
        self.tracker.start(images[0], pixel)
        self.camera = self.haz[0]
        self.last_range = float(d.range_m)
        self.last_model = self.rig.camera_in(self.haz[0]).transformed(T_est, frame="world")
        self.missed = 0
        return "ok", why, pixel

    def _image_handoff(
        self,
        haz_left: NDArray[Any],
        mast: tuple[tuple[NDArray[Any], NDArray[Any]], dict[str, float], FloatArray],
        T_est: FloatArray,
    ) -> FloatArray | str:
        """The image handoff's pixel, or why it failed (as ``rovertrack handoff --method
        image``: the target where the mast cloud's texture has it, the geometric prior's
        window from the target's and the extrinsic's covariances)."""
        import dataclasses

        from rovertrack.handoff.core import image_handoff
        from rovertrack.handoff.geometric import geometric_handoff, search_half_size
        from rovertrack.handoff.result import HandoffParams
        from rovertrack.handoff.stereo import dense_stereo

        (ml_img, mr_img), joints, mast_px = mast
        if not np.all(np.isfinite(mast_px)):
            return "no_mast_pixel"
        hp = HandoffParams()
        ml, mr = self._models(self.mast, joints)
        target = self.target_rover(T_est)
        c = self.rig.T_from_camera(self.mast[0], joints=joints)[:3, 3]
        z = float(np.linalg.norm(target - c))
        lo, hi = hp.depth_interval or (0.5, 2.0)
        sp = dataclasses.replace(hp.stereo, min_depth_m=lo * z, max_depth_m=hi * z)
        cloud = dense_stereo(ml_img, mr_img, ml, mr, params=sp, centre=mast_px)
        if not cloud.ok:
            return f"mast_stereo:{cloud.reason}"
        X, why = cloud.target_point(mast_px)  # the target where the cloud's texture has it
        if why == "target_disparity_inconsistent":
            return f"image_handoff:{why}"
        if np.all(np.isfinite(X)):
            target = np.asarray(X, dtype=np.float64)
        prior_pred = geometric_handoff(
            self.rig, self.haz[0], apply(T_est, target), T_est, target_cov=self.target_cov,
            extrinsic_sigma_rad=hp.extrinsic_sigma_rad, extrinsic_sigma_m=hp.extrinsic_sigma_m,
        )  # fmt: skip
        if not prior_pred.ok:
            return f"image_handoff:prior_{prior_pred.status}"
        half = search_half_size(
            prior_pred, n_sigma=hp.n_sigma, min_px=hp.min_search_half_px,
            max_px=hp.max_search_half_px,
        )  # fmt: skip
        v = cloud.valid
        got = image_handoff(
            cloud.points[v], cloud.intensities[v], self.rig.camera_in(self.haz[0]),
            haz_left, target, np.asarray(prior_pred.pixel), half,
            body_mask=np.asarray(haz_left) < hp.saturation, params=hp.match,
        )  # fmt: skip
        if not got.match.ok:
            return f"image_handoff:{got.match.reason}"
        return np.asarray(got.match.pixel, dtype=np.float64)

    def plan_base(
        self,
        images: tuple[NDArray[Any], NDArray[Any]],
        pixel: FloatArray,
        *,
        moves_left: int,
    ) -> tuple[Any, Any]:
        """Surface at the tracked hazard pixel and the base-placement plan (a move when
        ``moves_left`` > 0, else the arm where the rover stands). Returns (surface, plan)."""
        from rovertrack.handoff.stereo import dense_stereo
        from rovertrack.placement.base import MoveLimits, PlacementParams, plan_base_placement
        from rovertrack.placement.surface import surface_from_stereo

        ml, mr = self._models(self.haz, None)
        cloud = dense_stereo(images[0], images[1], ml, mr, centre=pixel)
        surf = surface_from_stereo(cloud, ml, pixel)
        if not surf.ok:
            return surf, None
        tilt = math.radians(self.p.max_surface_tilt_deg)
        d, turn = self.p.base_move_max_m, math.radians(self.p.base_turn_max_deg)
        step = min(0.1, d) if d > 0 else 0.1
        limits = MoveLimits(d, d, d, turn, step_m=step, step_rad=min(turn, math.radians(7.5)))
        if moves_left <= 0:
            limits = MoveLimits(0.0, 0.0, 0.0, 0.0)
        prm = PlacementParams(limits=limits, max_surface_tilt_rad=tilt)
        cam = self.rig.camera_in(self.haz[0])
        w, h = cam.image_size
        m = self.p.view_margin_px
        target = np.asarray(surf.position, dtype=np.float64)

        def in_view(T_now_from_moved: FloatArray) -> bool:
            with np.errstate(invalid="ignore"):
                uv = np.asarray(cam.project(apply(invert(T_now_from_moved), target)))
            return bool(
                np.all(np.isfinite(uv)) and m <= uv[0] <= w - 1 - m and m <= uv[1] <= h - 1 - m
            )

        plan = plan_base_placement(
            self.arm, self.T_rover_from_arm, surf.position, surf.normal,
            surf.cov_position, surf.cov_normal, params=prm,
            traversable=in_view if moves_left > 0 else None,
        )  # fmt: skip
        return surf, plan

    def worth_moving(self, plan: Any) -> bool:
        """Whether a base-placement plan's move is large enough to drive."""
        dx, dy, dh = (float(v) for v in plan.move)
        return math.hypot(dx, dy) >= self.p.min_move_m or abs(dh) >= math.radians(3.0)


def decide_drive(
    points_rover: FloatArray,
    T_est: FloatArray,
    target_world: FloatArray,
    params: LoopParams,
    t0: float | None = None,
) -> DriveCommand:
    """The drive from a stop's cloud: :func:`~rovertrack.navigation.plan_stop`'s arc, or,
    when no arc is safe, a straight step of ``straight_step_m`` towards the goal (turn to
    face it, then drive; the reason kept) or none (``on_no_safe_arc="stop"``).

    Parameters
    ----------
    points_rover : (N, 3) ndarray, metres in the rover frame
    T_est : (4, 4) ndarray
        The estimated pose.
    target_world : (3,) ndarray
        The carried target.
    params : LoopParams
    t0 : float, optional
        ``time.perf_counter()`` at the start of the decision (for ``ms``).
    """
    from rovertrack.navigation import arc_end_pose, goal_short_of, plan_stop

    t0 = time.perf_counter() if t0 is None else t0
    plan = plan_stop(points_rover, T_est, target_world, standoff_m=params.standoff_m)
    ch = plan.choice
    if ch.ok:
        x, y, yaw = arc_end_pose(plan.T_world_from_map, ch.curvature, ch.length_m)
        T_next = T_est.copy()
        T_next[:3, :3] = _planar(0, 0, yaw - _yaw(T_est))[:3, :3] @ T_est[:3, :3]
        T_next[:2, 3] = [x, y]
        dT = invert(T_est) @ T_next
        dT = _planar(float(dT[0, 3]), float(dT[1, 3]), math.atan2(dT[1, 0], dT[0, 0]))
        return DriveCommand("arc", "", dT, ch.curvature, ch.length_m, _ms(t0), plan.map_ms)
    if ch.status == "at_goal":
        return DriveCommand("none", ch.reason, np.eye(4), ms=_ms(t0), map_ms=plan.map_ms)
    reason = ch.reason or "no_safe_arc"
    if params.on_no_safe_arc == "stop":
        return DriveCommand("none", reason, np.eye(4), ms=_ms(t0), map_ms=plan.map_ms)
    t = apply(invert(T_est), target_world)
    goal = goal_short_of(t[:2], params.standoff_m)
    heading = math.atan2(float(t[1]), float(t[0]))
    step = min(params.straight_step_m, float(np.hypot(*goal)))
    dT = _planar(step * math.cos(heading), step * math.sin(heading), heading)
    return DriveCommand("straight", reason, dT, 0.0, step, _ms(t0), plan.map_ms)


def _yaw(T: FloatArray) -> float:
    return float(math.atan2(T[1, 0], T[0, 0]))


def _ms(t0: float) -> float:
    return 1e3 * (time.perf_counter() - t0)
