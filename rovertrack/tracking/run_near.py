"""Near the rock: the approach tracked again with the near relief, and the relief correction.

:func:`rerun_near`: at the first mast image within ``relief_rerun_range_m`` of the target
(tracked and verified) the approach is tracked again from the designation with that image's
dense stereo as every earlier template's relief (:mod:`rovertrack.tracking.near_relief`);
the runner goes on with that tracker (reason ``"relief_rerun"``).
:func:`relief_corrected`: closer than ``relief_correction_max_range_m`` each answer is moved by
the offsets its chain's relief left on the rock (:mod:`rovertrack.tracking.relief_correction`).
Both are stages of the mast approach (:mod:`rovertrack.tracking.run_approach`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run_state import Runner, Target, centre, join_notes, read_image
from rovertrack.tracking.tracker import Tracker
from rovertrack.tracking.view import NearView

if TYPE_CHECKING:
    from rovertrack.datasets import Capture
    from rovertrack.pointing import Prediction

__all__ = ["Step", "focal_towards", "relief_corrected", "rerun_near"]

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
class Step:
    """One image of the designation camera as the runner tracked it: what the tracker was
    given (prediction, scale and warp, the 3D target before the image) and the result."""

    cap: Capture
    model: Any
    pred: Prediction
    scale: float
    warp: FloatArray
    target_before: Target
    result: TrackResult


def rerun_near(
    run: Runner,
    start: tuple[Capture, NDArray[Any], FloatArray],
    history: Sequence[Step],
    now: Step,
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
        img, _ = read_image(tr, step.cap)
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
    res = dataclasses.replace(
        res, reason=join_notes(res.reason, "relief_rerun"), timings_ms=timings
    )
    return tracker, anchors, last_tracked, res


def relief_corrected(
    run: Runner,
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
        out = dataclasses.replace(res, reason=join_notes(res.reason, note), timings_ms=timings)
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
    centres = np.array([centre(m) for m in anchors])
    focal = np.array([focal_towards(m, X) for m in anchors])
    ends = np.vstack([centres[1:], centre(model)[None]])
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


def focal_towards(model: Any, X: FloatArray) -> float:
    """Pixels per radian of ``model`` around its ray to ``X``."""
    C = centre(model)
    u = (X - C) / np.linalg.norm(X - C)
    side = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    px = np.asarray(model.project(np.stack([C + u, C + u + 1e-3 * side])), dtype=np.float64)
    return float(np.linalg.norm(px[1] - px[0])) / 1e-3
