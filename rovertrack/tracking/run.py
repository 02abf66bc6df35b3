"""Track the designated target through a traverse: the stage that knows traverses and cameras.

:func:`track_traverse` (or :func:`iter_track_traverse`, one result at a time) runs a tracker
(``"rovertrack"`` or a baseline of :mod:`rovertrack.tracking.baselines`) over the images of a
:class:`~rovertrack.datasets.Traverse` as the rover would have, and returns one
:class:`~rovertrack.tracking.result.TrackResult` per image of the tracked cameras;
:func:`write_results` / :func:`read_results` put them on disk.

1. **Designation**: the designated pixel is located in 3D with the stereo partner
   (:func:`~rovertrack.pointing.designate`, plus the mast head's pointing accuracy,
   :func:`~rovertrack.pointing.with_joint_uncertainty`); the tracker cuts its templates there.
2. **Mast stream**: for every later image of the designation camera, the pixel is predicted from
   the current 3D target, the estimated pose and the measured joint angles
   (:func:`~rovertrack.pointing.predict_pixel`; covariance from the target's, the joints'
   ``joint_sigma_rad`` and the growth of the pose covariance since the target was measured);
   ``expected_scale`` is the ratio of the ranges, and our tracker also gets ``expected_warp``,
   the whole change of the target's image since the previous image (scale, rotation,
   foreshortening: :func:`~rovertrack.tracking.warp_prediction.predict_warp` from the two
   estimated camera models and the 3D target). The tracker's answer is then checked in 3D.
3. **3D check**: the answer is matched into the other image of the stereo pair and triangulated
   (:func:`~rovertrack.pointing.designate` at the answer). A point farther from the current 3D
   target than ``check_3d_max_m + n_sigma * sigma`` (``sigma``: first-order standard deviation
   of that distance from both points' stereo and joint covariances and the pose covariance
   gained in between) is rejected: status ``"fallback"`` at the predicted pixel (``"lost"``
   when the prediction is off the image), reason ``"check_3d_failed"``, and the tracker's update
   is undone (:meth:`Tracker.reject_last <rovertrack.tracking.tracker.Tracker.reject_last>`).
   An answer that cannot be matched into the partner image is kept as ``"fallback"``,
   ``"check_3d_unverified"``. Accepted points of tracked answers become the 3D target.
   Baselines get no rejection (``check_3d=False`` by default for them: they have no failure
   signal, which is what the benchmark measures) but their answers still move the 3D target,
   as on a rover.
4. **Near the rock**: at the first mast image within ``relief_rerun_range_m`` of the target
   (tracked and verified) the approach is tracked again from the designation with that image's
   dense stereo as every earlier template's relief (:mod:`rovertrack.tracking.near_relief`),
   and the runner goes on with that tracker (reason ``"relief_rerun"``); closer than
   ``relief_correction_max_range_m`` each answer is moved by the offsets its chain's relief
   left on the rock (:mod:`rovertrack.tracking.relief_correction`).
5. **Body cameras** (from the handoff stage on): the left camera of each body stereo pair gets a
   tracker at its first verified start (:mod:`~rovertrack.tracking.handoff_start`: the mast's
   dense stereo at the last verified stop rendered into the body camera and matched there,
   :mod:`rovertrack.handoff`, reason ``"handoff_image"``); later images are predicted from the
   estimated rover motion and checked with the body pair.

Without a stereo partner the designation is made from one camera and a range source (the
capture's range map, a terrain mesh or DEM, a stated range: :mod:`rovertrack.pointing.one_camera`)
and the steps that need the partner (3, 4 and the image handoff of 5) are skipped;
:func:`checks_skipped` lists them for the run's ``metrics.json``. On a rover without a mast the
designation camera is a body camera, tracked as in step 5 from the designation on.

Only answers the tracker refined (status ``"tracked"``) that pass the 3D check move the 3D
target. An unrefined answer (a ``"fallback"`` at the NCC pixel or at a projection) is checked
and reported but leaves the target where it was: otherwise its error, a few pixels that the 3D
check cannot tell from the target's own uncertainty, becomes the next prediction's centre, and
a chain of fallbacks walks away from the rock while every image still passes the check.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.calib.stereo import RectificationCache
from rovertrack.errors import ConfigError, DatasetError, ShapeError
from rovertrack.geometry import skew
from rovertrack.tracking.handoff_start import start_body_tracker
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.results_io import read_results, write_results
from rovertrack.tracking.tracker import Tracker, TrackerLike
from rovertrack.tracking.view import NearView, StereoInputs, StereoView
from rovertrack.tracking.warp_prediction import predict_warp

if TYPE_CHECKING:
    from rovertrack.datasets import Capture, Traverse
    from rovertrack.datasets.schema import RangeSpec
    from rovertrack.pointing import Designation3D, Prediction

__all__ = [
    "checks_skipped",
    "iter_track_traverse",
    "make_method",
    "read_results",
    "track_traverse",
    "write_results",
]

# Range limits (metres) of the stereo matches of the 3D check: hazard cameras see the target
# from ~0.5 m.
_MIN_RANGE_M, _MAX_RANGE_M = 0.15, 100.0


def make_method(method: str, params: TrackerParams) -> TrackerLike:
    """A new tracker: ``"rovertrack"`` itself, any other name from the baselines' registry.

    Raises
    ------
    ConfigError
        For an unknown name, listing the available methods (only ``rovertrack`` when the
        baselines module is missing).
    """
    if method == "rovertrack":
        return Tracker(params, method_name="rovertrack")
    try:
        from rovertrack.tracking import baselines
    except ImportError as err:
        msg = f"unknown tracking method {method!r}; available: rovertrack (no baselines: {err})"
        raise ConfigError(msg) from err
    tracker: TrackerLike = baselines.make_tracker(method, params)
    return tracker


# ------------------------------------------------------------------------------ 3D target
@dataclass(frozen=True)
class _Target:
    """The current 3D target and where it was measured."""

    point_world: FloatArray
    cov_world: FloatArray  # stereo + joints, without the absolute pose covariance
    pose_cov: FloatArray | None  # pose covariance of the capture it was measured at
    capture: Capture  # the (left) capture it was measured in
    pixel: FloatArray  # the tracked pixel there


def _pose_cov_since(now: FloatArray | None, then: FloatArray | None) -> FloatArray | None:
    """Pose covariance gained between two captures: ``now - then`` clipped to PSD."""
    if now is None:
        return None
    if then is None:
        return now
    d = 0.5 * ((now - then) + (now - then).T)
    w, V = np.linalg.eigh(d)
    out: FloatArray = (V * np.maximum(w, 0.0)) @ V.T
    return out


def _joints(tr: Traverse, cap: Capture) -> dict[str, float] | None:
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


def _partner(tr: Traverse, camera: str) -> str | None:
    for left, right in tr.rig.stereo_pairs.values():
        if left == camera:
            return right
    return None


def _centre(model: Any) -> FloatArray:
    """A camera model's centre (the origin of its central pixel's ray)."""
    o, _ = model.unproject([(model.width - 1) / 2.0, (model.height - 1) / 2.0])
    return np.asarray(o, dtype=np.float64)


class _Runner:
    """State of one run: the traverse, the 3D target, the streams."""

    def __init__(
        self, tr: Traverse, params: TrackerParams, joint_sigma_rad: float, check_3d: bool
    ) -> None:
        self.tr, self.params, self.check_3d = tr, params, check_3d
        self.joint_cov = np.eye(2) * joint_sigma_rad**2
        self.target: _Target | None = None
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
            right = _partner(tr, cap.camera)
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
        joints = _joints(tr, cap)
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
        S = _pose_cov_since(cap.pose_cov_est, self.target.pose_cov)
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
        if _partner(self.tr, cap.camera) is None:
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
                reason=_join(res.reason, f"check_3d_unverified:{why}"),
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
        self.target = _Target(
            np.asarray(d.point_world, dtype=np.float64),
            np.asarray(d.cov_world, dtype=np.float64),
            cap.pose_cov_est,
            cap,
            np.asarray(res.pixel, dtype=np.float64),
        )
        return out

    def designate(
        self, cap: Capture, pixel: FloatArray, image: NDArray[Any], spec: RangeSpec | None
    ) -> Designation3D | None:
        """The designation: by stereo (``spec`` None), else from one camera and ``spec``
        (:func:`~rovertrack.pointing.one_camera.designate_one_camera`), with the mast head's
        joint uncertainty for a mast camera."""
        from rovertrack.pointing import with_joint_uncertainty
        from rovertrack.pointing.one_camera import designate_one_camera

        if spec is None:
            return self.measure(cap, pixel, image)[0]
        d = designate_one_camera(self.tr, cap, pixel, spec)
        joints = _joints(self.tr, cap)
        if joints is not None and d.ok:
            d = with_joint_uncertainty(
                d, self.tr.rig, cap.camera, joints, self.joint_cov,
                T_world_from_rover=cap.T_world_from_rover_est,
            )  # fmt: skip
        return d

    # -------------------------------------------------------------- prediction
    def predict(self, cap: Capture) -> Prediction:
        from rovertrack.pointing import predict_pixel

        assert self.target is not None
        joints = _joints(self.tr, cap)
        return predict_pixel(
            self.tr.rig,
            cap.camera,
            self.target.point_world,
            cap.T_world_from_rover_est,
            joints,
            pose_cov=_pose_cov_since(cap.pose_cov_est, self.target.pose_cov),
            target_cov=self.target.cov_world,
            joint_cov=self.joint_cov if joints is not None else None,
        )

    def range_to_target(self, model_world: Any) -> float:
        """Distance from a camera (its model in the world frame) to the 3D target, metres."""
        assert self.target is not None
        return float(np.linalg.norm(self.target.point_world - _centre(model_world)))


# The relief correction's dense stereo: points within this many pixels of the answer (the
# far anchors' template footprints: 6 px at 9 m is 45 px at 1.2 m), the smallest move it
# makes and the largest offset on the rock it believes (outside them the answer is left as
# it is, and the reason says so).
# * Under 0.3 px a move is within the correction's own scatter: with the stereo pair's
#   per-pixel scatter drawn five times (bench/bench_relief.py) the corrected answers moved by
#   ~0.3 px; applied whatever its size, on 29 simulated traverses the correction made 12 last
#   images better and 11 worse, from 0.3 px 6 better and none worse.
# * Over 10 mm it is refused: the relief a chain leaves is a few millimetres (at most 5.4 mm
#   on those 29 traverses, seed22's, which took its last image from 4.9 to 0.3 px), while a
#   correction measured on another surface, or from a chain of very few far-apart links, can
#   claim centimetres (31 mm on a 512x512 traverse with 1 m steps, which would have moved a
#   0.6 px answer 7 px off). A cap in pixels cannot tell the two apart: 3 px refused seed22's
#   right 4.6 px move, 8 px let that wrong 7 px one through.
_RELIEF_REACH_PX = 60
_RELIEF_MIN_MOVE_PX = 0.3
_RELIEF_MAX_OFFSET_M = 0.010


# The rerun with the near relief (rovertrack.tracking.near_relief): half the dense stereo's
# region around the near image's answer (the far templates' footprint there: the 21 px
# template from 9 m seen from 2 m at a grazing 63 deg is ~100 x 210 px), and the farthest its
# answer may land from the first run's on the rock (a chain's relief leaves millimetres).
_RERUN_REACH_PX = 140
_RERUN_MAX_MOVE_M = 0.010


@dataclass(frozen=True)
class _Step:
    """One image of the designation camera as the runner tracked it: what the tracker was
    given (prediction, scale and warp, the 3D target before the image) and the result."""

    cap: Capture
    model: Any
    pred: Prediction
    scale: float
    warp: FloatArray
    target_before: _Target
    result: TrackResult


def _rerun_near(
    run: _Runner,
    start: tuple[Capture, NDArray[Any], FloatArray],
    history: Sequence[_Step],
    now: _Step,
    image: NDArray[Any],
) -> tuple[Tracker, list[Any], Any, TrackResult] | str:
    """Track again from the designation (``start``: its capture, image and pixel) over the
    images so far (``history``, then ``now``: the first near image, tracked and verified)
    with the templates' relief from ``now``'s dense stereo
    (:class:`~rovertrack.tracking.near_relief.NearSurface`; :class:`NearView`).

    Returns the new tracker, its anchors' models, its last tracked image's model and its
    result for ``now`` (3D-checked, reason noting ``relief_rerun``), or the note why the
    first run goes on (``relief_rerun_failed:WHY``: no dense stereo; ``relief_rerun_refused:
    WHY``: the rerun's answer was not tracked, failed the 3D check or landed farther than
    ``_RERUN_MAX_MOVE_M`` from the first run's). The images are read again; the earlier
    images' rejections by the 3D check are repeated (``reject_last``), their answers are not
    reported again.
    """
    from rovertrack.geometry import apply
    from rovertrack.handoff.stereo import StereoParams, dense_stereo
    from rovertrack.tracking.near_relief import NearSurface

    t0 = time.perf_counter()
    tr, p = run.tr, run.params
    cap0, image0, pixel0 = start
    cap, first = now.cap, now.result
    pixel = np.asarray(first.pixel, dtype=np.float64)
    st, _, _ = run.stereo(cap)
    if st is None:
        return "relief_rerun_failed:no_stereo"
    r = run.range_to_target(now.model)
    sp = StereoParams(min_depth_m=0.7 * r, max_depth_m=1.4 * r, roi_half_px=_RERUN_REACH_PX)
    cloud = dense_stereo(
        image, st.right_image, st.left_model, st.right_model, params=sp, centre=pixel,
        saturation=p.saturation, pair=st.pair,
    )  # fmt: skip
    if not cloud.ok:
        return f"relief_rerun_failed:{cloud.reason}"
    X = np.asarray(cloud.point_at(pixel, radius_px=4.0), dtype=np.float64)
    if int(cloud.valid.sum()) < 100 or not np.all(np.isfinite(X)):
        return "relief_rerun_failed:no_surface"
    T = cap.T_world_from_rover_est
    near = NearSurface(
        np.asarray(apply(T, cloud.points[cloud.valid])), np.asarray(apply(T, X[None]))[0]
    )
    tracker = Tracker(p)
    tracker.start(image0, pixel0, geometry=NearView(run.view(cap0, image0), near, pixel0))
    anchors: list[Any] = [tr.camera_model(cap0, "world")]
    last_tracked = anchors[0]
    for step in history:
        img, _ = _read_image(tr, step.cap)
        if img is None:
            continue  # read once already: a file that went away since
        answer = step.result.pixel if step.result.status == "tracked" else None
        view = run.view(step.cap, img, step.model, step.target_before.point_world)
        res = tracker.update(
            img, step.pred, frame=step.cap.frame, camera=step.cap.camera,
            expected_scale=step.scale, expected_warp=step.warp,
            geometry=NearView(view, near, answer),
        )  # fmt: skip
        if step.result.reason == "check_3d_failed":
            tracker.reject_last()
            continue
        notes = res.reason.split("+")
        if "reanchored_previous" in notes:
            anchors.append(last_tracked)
        if "reanchored" in notes:
            anchors.append(step.model)
        if res.status == "tracked":
            last_tracked = step.model
    res = tracker.update(
        image, now.pred, frame=cap.frame, camera=cap.camera, expected_scale=now.scale,
        expected_warp=now.warp,
        geometry=run.view(cap, image, now.model, now.target_before.point_world),
    )  # fmt: skip
    ms = 1e3 * (time.perf_counter() - t0)
    if res.status != "tracked":
        return f"relief_rerun_refused:{res.reason or res.status}"
    checked_target = run.target
    run.target = now.target_before
    res = dataclasses.replace(res, predicted_cov=now.pred.cov_px)
    res = run.check(res, cap, now.pred, tracker.reject_last, image)
    moved = float(np.linalg.norm(np.asarray(res.point_world) - np.asarray(first.point_world)))
    if res.status != "tracked" or not moved <= _RERUN_MAX_MOVE_M:
        run.target = checked_target
        why = "check_3d_failed" if res.status != "tracked" else "too_far"
        return f"relief_rerun_refused:{why}"
    # The first run's update of this image is what "predict" and the tracker's own time
    # report; the rerun is the runner's stage, timed on its own.
    timings = {**first.timings_ms, "relief_rerun": ms}
    timings["total"] = timings.get("total", 0.0) + ms
    res = dataclasses.replace(res, reason=_join(res.reason, "relief_rerun"), timings_ms=timings)
    return tracker, anchors, last_tracked, res


def _join(*notes: str) -> str:
    return "+".join(n for n in notes if n)


def _designated(
    cap: Capture, pixel: FloatArray, method: str, d: Designation3D | None
) -> TrackResult:
    ok = d is not None and d.ok
    return TrackResult.create(
        frame=cap.frame,
        camera=cap.camera,
        method=method,
        status="tracked" if ok else "lost",
        reason="designated" if ok else f"designation_failed:{'none' if d is None else d.reason}",
        pixel=pixel if ok else None,
        warp=np.hstack([np.eye(2), pixel[:, None]]) if ok else None,
        predicted_pixel=pixel,
        point_world=None if d is None else d.point_world,
        check_3d_m=0.0 if ok else math.nan,
    )


def iter_track_traverse(
    traverse: Traverse,
    *,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    camera_streams: Sequence[str] | None = None,
    check_3d: bool | None = None,
    range_source: RangeSpec | None = None,
) -> Iterator[TrackResult]:
    """Track the designated target through every image of the tracked cameras, one result at
    a time (as each image is done).

    An image that cannot be read (missing or corrupt file) gives a ``"missing_image"`` result
    whose reason names the file; the tracker's state is kept and the next image goes on.

    Parameters
    ----------
    traverse : Traverse
        With a designation in the left camera of a stereo pair.
    method : str
        ``"rovertrack"`` or a baseline name (:data:`rovertrack.tracking.baselines.METHODS`).
    params : TrackerParams, optional
        Also given to the baselines (they use the keys they share with it).
    joint_sigma_rad : float
        Pointing accuracy of the mast head per joint, radians (prediction and 3D covariances).
    camera_streams : sequence of str, optional
        Cameras to track: the designation camera and any left cameras of body stereo pairs.
        Default: the designation camera and the left camera of every body pair.
    check_3d : bool, optional
        Whether the 3D check may reject answers; default True for ``"rovertrack"``, False for
        the baselines.
    range_source : RangeSpec, optional
        Designate from the designation camera alone with this range source
        (:mod:`rovertrack.pointing.one_camera`); default: the manifest's
        ``designation.range``, else stereo with the camera's partner, else the capture's
        range map. Without a partner the designation camera's answers get no 3D check, no
        rerun near the rock and no relief correction, and the body cameras no image handoff
        (:func:`checks_skipped` lists them).

    Yields
    ------
    TrackResult
        In frame order: the designation image (``"designated"``), then one per image of each
        tracked camera.

    Raises
    ------
    DatasetError
        No designation, or a designation camera with neither a stereo partner nor a range
        source.
    ConfigError
        Unknown method or camera stream, a bad range source.
    """
    params = TrackerParams() if params is None else params
    if not (math.isfinite(joint_sigma_rad) and joint_sigma_rad >= 0):
        msg = f"joint_sigma_rad: expected a number >= 0, got {joint_sigma_rad!r}"
        raise ShapeError(msg)
    tr, rig = traverse, traverse.rig
    des = tr.designation
    if des is None:
        msg = f"{tr.path}: the traverse has no designation to track"
        raise DatasetError(msg)
    spec = _designation_source(tr, range_source)
    stereo_des = _partner(tr, des.camera) is not None
    mast_des = des.camera in rig.mast_cameras  # else a rover without a mast: body cameras only
    body = [left for left, _ in rig.stereo_pairs.values() if left in rig.body_cameras]
    body = [c for c in body if c != des.camera]
    streams = [des.camera, *body] if camera_streams is None else list(camera_streams)
    allowed = {des.camera, *body}
    bad = [c for c in streams if c not in allowed]
    if bad or des.camera not in streams:
        msg = (
            f"camera_streams: expected the designation camera {des.camera!r} and any of "
            f"{sorted(body)}, got {streams}"
        )
        raise ConfigError(msg)
    run = _Runner(
        tr, params, joint_sigma_rad, method == "rovertrack" if check_3d is None else bool(check_3d)
    )

    cap0 = tr.capture(des.frame, des.camera)
    pixel0 = np.asarray(des.pixel, dtype=np.float64)
    later = sorted(
        (c for c in tr.captures if c.camera in streams and c.frame > des.frame),
        key=lambda c: (c.frame, streams.index(c.camera)),
    )
    image0, problem = _read_image(tr, cap0)
    if image0 is None:
        first = TrackResult.create(
            frame=cap0.frame,
            camera=cap0.camera,
            method=method,
            status="missing_image",
            reason=problem,
            predicted_pixel=pixel0,
        )
        d0 = None
    else:
        d0 = run.designate(cap0, pixel0, image0, spec)
        first = _designated(cap0, pixel0, method, d0)
    yield first
    if d0 is None or not d0.ok:
        reason = "designation_failed:missing_image" if image0 is None else first.reason
        for c in later:
            yield TrackResult.create(
                frame=c.frame, camera=c.camera, method=method, status="lost", reason=reason
            )
        return
    run.target = _Target(
        np.asarray(d0.point_world), np.asarray(d0.cov_world), cap0.pose_cov_est, cap0, pixel0
    )
    assert image0 is not None
    trackers: dict[str, TrackerLike] = {des.camera: make_method(method, params)}
    first_tracker = trackers[des.camera]
    if isinstance(first_tracker, Tracker):
        first_tracker.start(image0, pixel0, geometry=run.view(cap0, image0))
    else:
        first_tracker.start(image0, pixel0)
    started = {des.camera}
    last_model = {des.camera: tr.camera_model(cap0, "world")}
    last_range = {des.camera: run.range_to_target(last_model[des.camera])}
    # The designation camera's anchors (their world models), for the relief correction, and
    # the model of its last tracked image (where a retry re-anchors: "reanchored_previous").
    anchors = [last_model[des.camera]]
    last_tracked_model = last_model[des.camera]
    # The designation camera's images so far, for the rerun with the near relief.
    history: list[_Step] = []
    relief = isinstance(first_tracker, Tracker) and mast_des and stereo_des
    rerun_range = params.relief_rerun_range_m if relief else 0.0
    for cap in later:
        cam = cap.camera
        image, problem = _read_image(tr, cap)
        if image is None:
            yield TrackResult.create(
                frame=cap.frame,
                camera=cam,
                method=method,
                status="missing_image",
                reason=problem,
            )
            continue
        if cam not in started:
            trackers.setdefault(cam, make_method(method, params))
            res, ok = start_body_tracker(run, trackers[cam], cap, method, image=image)
            if ok:
                started.add(cam)
                last_model[cam] = tr.camera_model(cap, "world")
                last_range[cam] = run.range_to_target(last_model[cam])
            yield res
            continue
        t0 = time.perf_counter()
        pred = run.predict(cap)
        model = tr.camera_model(cap, "world")
        rng = run.range_to_target(model)
        scale = last_range[cam] / rng if rng > 0 and math.isfinite(rng) else 1.0
        tracker = trackers[cam]
        extra: dict[str, Any] = {}
        if isinstance(tracker, Tracker):
            # Our tracker takes the whole predicted change of the target's image (rotation
            # and foreshortening too); the baselines get the range ratio, as in their designs.
            assert run.target is not None
            extra["expected_warp"] = predict_warp(last_model[cam], model, run.target.point_world)
            extra["geometry"] = run.view(cap, image, model, run.target.point_world)
        last_range[cam], last_model[cam] = rng, model
        t_pred = 1e3 * (time.perf_counter() - t0)
        res = tracker.update(
            image, pred, frame=cap.frame, camera=cam, expected_scale=scale, **extra
        )
        res = dataclasses.replace(
            res, predicted_cov=pred.cov_px, timings_ms={**res.timings_ms, "predict": t_pred}
        )
        lk_tracked = res.status == "tracked"
        target_before = run.target
        if res.ok:
            res = run.check(res, cap, pred, getattr(tracker, "reject_last", None), image)
        if isinstance(tracker, Tracker) and cam == des.camera and mast_des:
            assert target_before is not None  # set before the designation camera's images
            step = _Step(cap, model, pred, scale, extra["expected_warp"], target_before, res)
            if rerun_range > 0 and res.status == "tracked" and 0 < rng <= rerun_range:
                rerun_range = 0.0  # once
                got = _rerun_near(run, (cap0, image0, pixel0), history, step, image)
                if isinstance(got, str):
                    res = dataclasses.replace(res, reason=_join(res.reason, got))
                else:
                    tracker, anchors, last_tracked_model, res = got
                    trackers[cam] = tracker
                    lk_tracked = True
            if rerun_range > 0:
                history.append(step)
            notes = res.reason.split("+")
            if "reanchored_previous" in notes:
                anchors.append(last_tracked_model)
            limit = params.relief_correction_max_range_m
            if res.status == "tracked" and 0 < rng <= limit and relief:
                res = _relief_corrected(run, res, cap, image, anchors, model, rng)
            if "reanchored" in notes:
                anchors.append(model)
            if lk_tracked and res.reason != "check_3d_failed":  # as the tracker counts it
                last_tracked_model = model
        timings = dict(res.timings_ms)
        timings["total"] = timings.get("total", 0.0) + t_pred + timings.get("check_3d", 0.0)
        yield dataclasses.replace(res, timings_ms=timings)


def _designation_source(tr: Traverse, given: RangeSpec | None) -> RangeSpec | None:
    """The range source of the designation (None: stereo with the partner).

    Raises
    ------
    DatasetError
        The designation camera has neither a partner nor a range source.
    """
    from rovertrack.pointing.one_camera import range_source_for

    des = tr.designation
    assert des is not None
    cap = tr.capture(des.frame, des.camera)
    if given is None and des.range is None and _partner(tr, des.camera) is not None:
        return None
    spec = range_source_for(tr, cap, given)
    if spec is None:
        msg = (
            f"{tr.path}: designation camera {des.camera!r} has no stereo partner and no range "
            "source: give designation.range in the manifest, a depth column for its capture, "
            "or --range-m R --range-sigma-m S, --mesh FILE or --dem FILE"
        )
        raise DatasetError(msg)
    return spec


def checks_skipped(traverse: Traverse, range_source: RangeSpec | None = None) -> list[str]:
    """What :func:`iter_track_traverse` cannot check on this traverse, one line each.

    Empty for a designation camera with a stereo partner on a mast (every check runs).

    Raises
    ------
    DatasetError
        As :func:`iter_track_traverse` (no designation, no range source).
    """
    tr, rig = traverse, traverse.rig
    des = tr.designation
    if des is None:
        msg = f"{tr.path}: the traverse has no designation to track"
        raise DatasetError(msg)
    spec = _designation_source(tr, range_source)
    cam = des.camera
    out: list[str] = []
    if spec is not None:
        out.append(f"stereo_designation: designated in {cam} from {spec.describe()}")
    if _partner(tr, cam) is None:
        why = f"no stereo partner for {cam}"
        out += [
            f"3d_check: {why} (its answers are not verified; the 3D target stays where "
            "it was designated)",
            f"relief_rerun: {why}",
            f"relief_correction: {why}",
        ]
        body = [left for left, _ in rig.stereo_pairs.values() if left in rig.body_cameras]
        if cam in rig.mast_cameras and body:
            out.append(f"handoff_image: {why} (no mast stereo to render into {body})")
    if not rig.mast:
        out.append(
            f"mast_pointing: the rover has no pointable mast (tracked in the body cameras "
            f"from {cam}; no handoff)"
        )
    elif cam not in rig.mast_cameras:
        out.append(f"relief_rerun: {cam} is a body camera (no mast approach)")
    return out


def _relief_corrected(
    run: _Runner,
    res: TrackResult,
    cap: Capture,
    image: NDArray[np.float32],
    anchors: Sequence[Any],
    model: Any,
    r: float,
) -> TrackResult:
    """``res`` (an image ``r`` metres from the 3D target) with its pixel moved by the
    offsets its template chain's links left on the rock
    (:mod:`rovertrack.tracking.relief_correction`), measured from this image's dense stereo;
    the tracker's own state is not changed, the 3D target (verified at this image) moves with
    the answer. The reason notes ``relief_corrected``, or ``relief_uncorrected:WHY`` when it
    could not be done."""
    from rovertrack.geometry import apply
    from rovertrack.handoff.stereo import StereoParams, dense_stereo
    from rovertrack.tracking.relief_correction import link_offset_sum

    t0 = time.perf_counter()
    p = run.params

    def done(note: str, pixel: FloatArray | None = None) -> TrackResult:
        timings = {**res.timings_ms, "relief_correction": 1e3 * (time.perf_counter() - t0)}
        timings["total"] = timings.get("total", 0.0) + timings["relief_correction"]
        out = dataclasses.replace(res, reason=_join(res.reason, note), timings_ms=timings)
        if pixel is not None:
            warp = np.array(res.warp, dtype=np.float64)
            warp[:, 2] = pixel
            out = dataclasses.replace(out, pixel=pixel, warp=warp)
        return out

    st, _, _ = run.stereo(cap)
    if st is None or run.target is None:
        return done("relief_uncorrected:no_stereo")
    pixel = np.asarray(res.pixel, dtype=np.float64)
    sp = StereoParams(min_depth_m=0.8 * r, max_depth_m=1.25 * r, roi_half_px=_RELIEF_REACH_PX + 20)
    cloud = dense_stereo(
        image, st.right_image, st.left_model, st.right_model, params=sp, centre=pixel,
        saturation=p.saturation, pair=st.pair,
    )  # fmt: skip
    if not cloud.ok:
        return done(f"relief_uncorrected:{cloud.reason}")
    near = cloud.valid & (np.hypot(*(cloud.pixels_left - pixel).T) <= _RELIEF_REACH_PX)
    X_rover = cloud.point_at(pixel, radius_px=4.0)
    if int(near.sum()) < 100 or not np.all(np.isfinite(X_rover)):
        return done("relief_uncorrected:no_surface")
    T = cap.T_world_from_rover_est
    points = np.asarray(apply(T, cloud.points[near]))
    X = np.asarray(apply(T, np.asarray(X_rover)[None]))[0]
    centres = np.array([_centre(m) for m in anchors])
    focal = np.array([_focal_towards(m, X) for m in anchors])
    ends = np.vstack([centres[1:], _centre(model)[None]])
    got = link_offset_sum(centres, focal, ends, points, X, half_px=p.lk_fine_half_px)
    shift = np.asarray(model.project(np.stack([X - got.offset, X])), dtype=np.float64)
    move = shift[0] - shift[1]
    if not np.all(np.isfinite(move)) or float(np.linalg.norm(got.offset)) > _RELIEF_MAX_OFFSET_M:
        return done("relief_uncorrected:too_large")
    if float(np.hypot(*move)) < _RELIEF_MIN_MOVE_PX:
        return done("relief_uncorrected:within_noise")
    src = run.target.capture
    if (src.frame, src.camera) == (cap.frame, cap.camera):
        # The 3D target this image verified moves with its answer: the next predictions and
        # the hazard cameras' handoff (which starts from the target's pixel) start from it.
        run.target = dataclasses.replace(run.target, point_world=X - got.offset, pixel=pixel + move)
    return done("relief_corrected", pixel + move)


def _focal_towards(model: Any, X: FloatArray) -> float:
    """Pixels per radian of ``model`` around its ray to ``X``."""
    C = _centre(model)
    u = (X - C) / np.linalg.norm(X - C)
    side = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    px = np.asarray(model.project(np.stack([C + u, C + u + 1e-3 * side])), dtype=np.float64)
    return float(np.linalg.norm(px[1] - px[0])) / 1e-3


def track_traverse(
    traverse: Traverse,
    *,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    camera_streams: Sequence[str] | None = None,
    check_3d: bool | None = None,
    range_source: RangeSpec | None = None,
) -> list[TrackResult]:
    """All of :func:`iter_track_traverse`'s results, in frame order (same arguments)."""
    return list(
        iter_track_traverse(
            traverse,
            method=method,
            params=params,
            joint_sigma_rad=joint_sigma_rad,
            camera_streams=camera_streams,
            check_3d=check_3d,
            range_source=range_source,
        )
    )


def _read_image(tr: Traverse, cap: Capture) -> tuple[NDArray[Any] | None, str]:
    """The capture's image, or None and ``"missing_image:<the problem, naming the file>"``."""
    try:
        return tr.image(cap), ""
    except DatasetError as err:
        return None, f"missing_image:{err}"
