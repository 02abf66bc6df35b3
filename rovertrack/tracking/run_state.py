"""The state a traverse run shares between its stages: the 3D target, stereo inputs, checks.

:class:`Runner` holds the traverse, the current 3D target (:class:`Target`) and the stereo
inputs of the last captures (partner image, models, rectification: made once, shared by the
tracker's relief and the 3D check); it predicts the target's pixel in a capture
(:meth:`Runner.predict`), measures a pixel in 3D with the stereo partner (:meth:`Runner.measure`)
and runs the 3D check of an answer (:meth:`Runner.check`), which moves the 3D target.
:func:`update_image` is one image of a started tracker (prediction, expected warp, update,
3D check), common to the mast approach and the body cameras. The stage order is
:mod:`rovertrack.tracking.run`'s.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.calib.stereo import RectificationCache
from rovertrack.errors import DatasetError
from rovertrack.geometry import skew
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.tracker import Tracker, TrackerLike
from rovertrack.tracking.view import StereoInputs, StereoView
from rovertrack.tracking.warp_prediction import predict_warp

if TYPE_CHECKING:
    from rovertrack.datasets import Capture, Traverse
    from rovertrack.pointing import Designation3D, Prediction

__all__ = [
    "Runner",
    "Target",
    "Update",
    "centre",
    "join_notes",
    "partner",
    "read_image",
    "update_image",
    "with_total",
]

# Range limits (metres) of the stereo matches of the 3D check: hazard cameras see the target
# from ~0.5 m.
_MIN_RANGE_M, _MAX_RANGE_M = 0.15, 100.0


# ------------------------------------------------------------------------------ 3D target
@dataclass(frozen=True)
class Target:
    """The current 3D target and where it was measured."""

    point_world: FloatArray
    cov_world: FloatArray  # stereo + joints, without the absolute pose covariance
    pose_cov: FloatArray | None  # pose covariance of the capture it was measured at
    capture: Capture  # the (left) capture it was measured in
    pixel: FloatArray  # the tracked pixel there


def pose_cov_since(now: FloatArray | None, then: FloatArray | None) -> FloatArray | None:
    """Pose covariance gained between two captures: ``now - then`` clipped to PSD."""
    if now is None:
        return None
    if then is None:
        return now
    d = 0.5 * ((now - then) + (now - then).T)
    w, V = np.linalg.eigh(d)
    out: FloatArray = (V * np.maximum(w, 0.0)) @ V.T
    return out


def joints_of(tr: Traverse, cap: Capture) -> dict[str, float] | None:
    """Measured joint angles of a mast capture (commanded where not measured); None for body."""
    if cap.camera not in tr.rig.mast_cameras:
        return None
    measured, commanded = tr.joints(cap), tr.joints(cap, "commanded")
    out = {k: v if math.isfinite(v) else commanded[k] for k, v in measured.items()}
    for joint, value in out.items():
        if not math.isfinite(value):  # as validate says it, naming the file and the line
            kind = "pan" if joint == tr.rig.pan_joint else "tilt"
            msg = (
                f"{tr.path / tr.where(cap)}: no {kind} angle: {kind}_measured_rad and "
                f"{kind}_commanded_rad are both empty"
            )
            raise DatasetError(msg)
    return out


def partner(tr: Traverse, camera: str) -> str | None:
    """The right camera of the stereo pair whose left camera is ``camera`` (None: no pair)."""
    for left, right in tr.rig.stereo_pairs.values():
        if left == camera:
            return right
    return None


def centre(model: Any) -> FloatArray:
    """A camera model's centre (the origin of its central pixel's ray)."""
    o, _ = model.unproject([(model.width - 1) / 2.0, (model.height - 1) / 2.0])
    return np.asarray(o, dtype=np.float64)


def read_image(tr: Traverse, cap: Capture) -> tuple[NDArray[Any] | None, str]:
    """The capture's image, or None and ``"missing_image:<the problem, naming the file>"``."""
    try:
        return tr.image(cap), ""
    except DatasetError as err:
        return None, f"missing_image:{err}"


def join_notes(*notes: str) -> str:
    """Reasons joined with ``+``, empty ones left out."""
    return "+".join(n for n in notes if n)


class Runner:
    """State of one run: the traverse, the 3D target, the stereo inputs."""

    def __init__(
        self, tr: Traverse, params: TrackerParams, joint_sigma_rad: float, check_3d: bool
    ) -> None:
        self.tr, self.params, self.check_3d = tr, params, check_3d
        self.joint_cov = np.eye(2) * joint_sigma_rad**2
        self.target: Target | None = None
        # Each camera's last "tracked" answer (after its 3D check, if any): where a one-camera
        # run's handoff re-locates the target (handoff_start.relocated_target).
        self.last_tracked: dict[str, tuple[Capture, FloatArray]] = {}
        self._stereo: dict[tuple[int, str], StereoInputs | None] = {}
        # Each stereo pair keeps its own geometry as the head and the rover move: its
        # rectification is found once and moved (calib.stereo.RectificationCache).
        self._rectify = RectificationCache()

    def stereo_view_inputs(self, cap: Capture) -> Callable[[], tuple[StereoInputs | None, float]]:
        """For :class:`StereoView`: the capture's stereo inputs, and the ms spent making them.

        Reading the partner image, making the pair's camera models and rectifying the pair
        are the runner's (the 3D check of the capture needs them too and finds them made): not
        the tracker's time.
        """

        def get() -> tuple[StereoInputs | None, float]:
            st, read_ms, rectify_ms = self.stereo(cap)
            return st, read_ms + rectify_ms

        return get

    def view(
        self,
        cap: Capture,
        image: NDArray[Any],
        model_world: Any = None,
        target_world: FloatArray | None = None,
    ) -> StereoView:
        """The tracker's geometry of a capture (:class:`StereoView`), its stereo inputs this
        runner's (shared with the 3D check)."""
        return StereoView(
            self.tr, cap, image, self.stereo_view_inputs(cap),
            model_world=model_world, target_world=target_world,
        )  # fmt: skip

    def stereo(self, cap: Capture) -> tuple[StereoInputs | None, float, float]:
        """The stereo partner of a left capture: its models, image and rectification.

        Shared by the 3D check and the tracker's relief of the same capture (one image read
        and one rectification); the last two captures' are kept. Returns the inputs (None
        without a partner) and the milliseconds this call spent reading the partner image and
        making the pair's models, and rectifying the pair (0 when they were made already).
        """
        key = (cap.frame, cap.camera)
        read_ms = rectify_ms = 0.0
        if key not in self._stereo:
            tr = self.tr
            right = partner(tr, cap.camera)
            got: StereoInputs | None = None
            if right is not None:
                t0 = time.perf_counter()
                try:
                    cap_r = tr.capture(cap.frame, right)
                    image_r = tr.image(cap_r)
                except DatasetError:
                    cap_r = None
                if cap_r is not None:
                    left_model = tr.camera_model(cap, "rover")
                    right_model = tr.camera_model(cap_r, "rover")
                read_ms = 1e3 * (time.perf_counter() - t0)
                if cap_r is not None:
                    t0 = time.perf_counter()
                    pair = self._rectify(left_model, right_model)
                    rectify_ms = 1e3 * (time.perf_counter() - t0)
                    got = StereoInputs(left_model, right_model, image_r, pair)
            while len(self._stereo) >= 2:
                self._stereo.pop(next(iter(self._stereo)))
            self._stereo[key] = got
        return self._stereo[key], read_ms, rectify_ms

    # -------------------------------------------------------------- stereo
    def measure(
        self, cap: Capture, pixel: FloatArray, left_image: NDArray[np.float32] | None = None
    ) -> tuple[Designation3D | None, float]:
        """The 3D point under ``pixel`` of a left capture (None without a partner image).

        Returns the designation and the milliseconds it took (image reading excluded).
        """
        from rovertrack.pointing import designate, with_joint_uncertainty

        tr = self.tr
        st, _, rectify_ms = self.stereo(cap)
        if st is None:
            return None, 0.0
        t0 = time.perf_counter() - 1e-3 * rectify_ms  # the rectification, not the reading
        left_model, right_model = st.left_model, st.right_model
        w, h = left_model.image_size
        if not (-0.5 <= pixel[0] <= w - 0.5 and -0.5 <= pixel[1] <= h - 0.5):
            return None, 0.0
        image = tr.image(cap) if left_image is None else left_image
        d = designate(
            image,
            st.right_image,
            left_model,
            right_model,
            pixel,
            T_world_from_rover=cap.T_world_from_rover_est,
            min_range_m=_MIN_RANGE_M,
            max_range_m=_MAX_RANGE_M,
            rectified=st.pair,
        )
        joints = joints_of(tr, cap)
        if joints is not None and d.ok:
            d = with_joint_uncertainty(
                d,
                tr.rig,
                cap.camera,
                joints,
                self.joint_cov,
                T_world_from_rover=cap.T_world_from_rover_est,
            )
        return d, 1e3 * (time.perf_counter() - t0)

    def distance_sigma(self, d: Designation3D, cap: Capture) -> float:
        """Standard deviation of |new point - target| (stereo, joints, pose gained since)."""
        assert self.target is not None
        C = np.asarray(d.cov_world) + self.target.cov_world
        S = pose_cov_since(cap.pose_cov_est, self.target.pose_cov)
        if S is not None:
            R = cap.T_world_from_rover_est[:3, :3]
            J = R @ np.hstack([np.eye(3), -skew(np.asarray(d.point_rover))])
            C = C + J @ S @ J.T
        diff = np.asarray(d.point_world) - self.target.point_world
        n = float(np.linalg.norm(diff))
        if n > 1e-9:
            u = diff / n
            return float(np.sqrt(max(float(u @ C @ u), 0.0)))
        return float(np.sqrt(max(float(np.max(np.linalg.eigvalsh(C))), 0.0)))

    def check(
        self,
        res: TrackResult,
        cap: Capture,
        pred: Prediction,
        reject: Any,
        image: NDArray[np.float32] | None = None,
    ) -> TrackResult:
        """The 3D check of an answer; updates the 3D target when it passes.

        A camera without a stereo partner has no 3D check (:func:`checks_skipped` says so):
        its answers are reported as the tracker gave them and the 3D target stays.
        """
        assert self.target is not None
        if partner(self.tr, cap.camera) is None:
            return res
        d, ms = self.measure(cap, res.pixel, image)
        t0 = time.perf_counter()
        timings = dict(res.timings_ms)
        if d is None or not d.ok:
            timings["check_3d"] = ms
            if not self.check_3d:
                return dataclasses.replace(res, timings_ms=timings)
            why = "no_partner_image" if d is None else d.reason
            return dataclasses.replace(
                res,
                status="fallback",
                reason=join_notes(res.reason, f"check_3d_unverified:{why}"),
                timings_ms=timings,
            )
        dist = float(np.linalg.norm(np.asarray(d.point_world) - self.target.point_world))
        limit = self.params.check_3d_max_m + self.params.n_sigma * self.distance_sigma(d, cap)
        timings["check_3d"] = ms + 1e3 * (time.perf_counter() - t0)
        out = dataclasses.replace(
            res, point_world=np.asarray(d.point_world), check_3d_m=dist, timings_ms=timings
        )
        if self.check_3d and dist > limit:
            if reject is not None:
                reject()
            inside = pred.status == "ok"
            return dataclasses.replace(
                out,
                status="fallback" if inside else "lost",
                reason="check_3d_failed",
                pixel=np.asarray(pred.pixel) if inside else np.full(2, np.nan),
                warp=np.full((2, 3), np.nan),
            )
        if res.status != "tracked":
            return out  # an unrefined answer (NCC pixel, projection) never moves the target
        self.target = Target(
            np.asarray(d.point_world, dtype=np.float64),
            np.asarray(d.cov_world, dtype=np.float64),
            cap.pose_cov_est,
            cap,
            np.asarray(res.pixel, dtype=np.float64),
        )
        return out

    # -------------------------------------------------------------- prediction
    def predict(self, cap: Capture) -> Prediction:
        from rovertrack.pointing import predict_pixel

        assert self.target is not None
        joints = joints_of(self.tr, cap)
        return predict_pixel(
            self.tr.rig,
            cap.camera,
            self.target.point_world,
            cap.T_world_from_rover_est,
            joints,
            pose_cov=pose_cov_since(cap.pose_cov_est, self.target.pose_cov),
            target_cov=self.target.cov_world,
            joint_cov=self.joint_cov if joints is not None else None,
        )

    def range_to_target(self, model_world: Any) -> float:
        """Distance from a camera (its model in the world frame) to the 3D target, metres."""
        assert self.target is not None
        return float(np.linalg.norm(self.target.point_world - centre(model_world)))


# ------------------------------------------------------------------------------ one image
@dataclass(frozen=True)
class Update:
    """One image of a started tracker as :func:`update_image` tracked it.

    ``warp`` is the expected warp given to our tracker (None for a baseline); ``target_before``
    the 3D target before the image's 3D check; ``lk_tracked`` whether the tracker refined its
    answer (status ``"tracked"`` before the check); ``predict_ms`` the prediction's time.
    """

    result: TrackResult
    pred: Prediction
    model: Any
    range_m: float
    scale: float
    warp: FloatArray | None
    target_before: Target
    lk_tracked: bool
    predict_ms: float


def update_image(
    run: Runner,
    tracker: TrackerLike,
    cap: Capture,
    image: NDArray[Any],
    last_model: Any,
    last_range: float,
) -> Update:
    """Track one image of a started tracker and check the answer in 3D.

    The pixel is predicted from the 3D target (:meth:`Runner.predict`); ``expected_scale`` is
    the ratio of the ranges from ``last_range`` (the camera's previous image) to this one, and
    our tracker also gets the whole predicted change of the target's image since
    ``last_model`` (:func:`~rovertrack.tracking.warp_prediction.predict_warp`) and the
    capture's geometry (:class:`StereoView`); the baselines get the range ratio, as in their
    designs. An answer with a pixel goes through :meth:`Runner.check`.
    """
    t0 = time.perf_counter()
    pred = run.predict(cap)
    model = run.tr.camera_model(cap, "world")
    rng = run.range_to_target(model)
    scale = last_range / rng if rng > 0 and math.isfinite(rng) else 1.0
    extra: dict[str, Any] = {}
    if isinstance(tracker, Tracker):
        assert run.target is not None
        extra["expected_warp"] = predict_warp(last_model, model, run.target.point_world)
        extra["geometry"] = run.view(cap, image, model, run.target.point_world)
    t_pred = 1e3 * (time.perf_counter() - t0)
    res = tracker.update(
        image, pred, frame=cap.frame, camera=cap.camera, expected_scale=scale, **extra
    )
    res = dataclasses.replace(
        res, predicted_cov=pred.cov_px, timings_ms={**res.timings_ms, "predict": t_pred}
    )
    lk_tracked = res.status == "tracked"
    target_before = run.target
    assert target_before is not None  # set at the designation, before any later image
    if res.ok:
        res = run.check(res, cap, pred, getattr(tracker, "reject_last", None), image)
    if res.status == "tracked":
        run.last_tracked[cap.camera] = (cap, np.asarray(res.pixel, dtype=np.float64))
    warp = extra.get("expected_warp")
    return Update(res, pred, model, rng, scale, warp, target_before, lk_tracked, t_pred)


def with_total(res: TrackResult, predict_ms: float) -> TrackResult:
    """``res`` with the runner's prediction and 3D check added to its ``total`` time."""
    timings = dict(res.timings_ms)
    timings["total"] = timings.get("total", 0.0) + predict_ms + timings.get("check_3d", 0.0)
    return dataclasses.replace(res, timings_ms=timings)
