"""The start of a body-camera tracker at the handoff: the image-based handoff of issue 6.

A left hazard camera's tracker is started where the mast's dense stereo, rendered into it,
matches its image (:func:`rovertrack.handoff.core.image_handoff`, the paper's section 4):

1. the mast stereo cloud of the capture where the 3D target was last verified
   (``run.target.capture``, around ``run.target.pixel``; computed once per capture and cached
   per run, :func:`mast_cloud`) is moved into the body image's rover frame by the estimated
   motion (identity at the handoff stop itself);
2. the target is the cloud's own point under the tracked mast pixel
   (:meth:`~rovertrack.handoff.stereo.StereoCloud.target_point`), so that it and its texture
   are placed by the same disparities (when its neighbourhood does not share its disparity,
   the start is a fallback with ``target_disparity_inconsistent``);
3. the synthetic image is matched against the body image (masked NCC then masked affine LK)
   in the window of the prediction (``run.predict``) widened by the extrinsic calibration's
   uncertainty (:func:`rovertrack.handoff.geometric.with_calibration`).

Reasons: ``"handoff_image"`` for a refined match, ``"handoff_image+ncc_only:<why>"`` when
only NCC matched (the NCC pixel, reported as ``"fallback"``, like the tracker's own unrefined
answers). Only a start whose refined match succeeded and whose 3D check passed (status
``"tracked"``) starts the tracker: a
tracker started at an unverified pixel would report that pixel's error as "tracked" in every
later image. Otherwise the prediction is reported as ``"fallback"`` with reason
``"handoff_image+<why>"`` (``ncc_below_threshold``, ``ncc_ambiguous``, ``no_stereo_partner``,
``all_invalid_disparity``, ``empty_overlap``, ``template_without_data``,
``target_not_in_synthetic``, ...) and the start is tried again at the next image.
"""

from __future__ import annotations

import dataclasses
import time
import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.tracking.result import TrackResult

if TYPE_CHECKING:
    from rovertrack.datasets import Capture
    from rovertrack.handoff.handoff import HandoffParams
    from rovertrack.handoff.stereo import StereoCloud
    from rovertrack.tracking.run_state import Runner
    from rovertrack.tracking.tracker import TrackerLike

__all__ = ["START_REASON", "mast_cloud", "start_body_tracker"]

#: Reason of a body tracker's start (first note of the result's reason).
START_REASON = "handoff_image"

# Mast clouds per run, keyed by (frame, camera) of the mast capture: one SGBM per handoff.
_CLOUDS: weakref.WeakKeyDictionary[Any, dict[tuple[int, str], tuple[Any, str]]] = (
    weakref.WeakKeyDictionary()
)


def _params(run: Runner, cap: Capture) -> HandoffParams:
    from rovertrack.handoff.handoff import scaled_params

    assert run.target is not None
    src = run.target.capture
    p = scaled_params(run.tr.image_size(src)[0], run.tr.image_size(cap)[0])
    return dataclasses.replace(p, saturation=run.params.saturation)


def mast_cloud(run: Runner, params: HandoffParams) -> tuple[StereoCloud | None, str]:
    """The dense stereo cloud of the mast capture where the target was last verified.

    Cached per run and capture. Returns ``(cloud, "")`` or ``(None or a failed cloud,
    problem)``.
    """
    from rovertrack.geometry import apply, invert
    from rovertrack.handoff.handoff import stereo_for_target

    assert run.target is not None
    src = run.target.capture
    cache = _CLOUDS.setdefault(run, {})
    key = (src.frame, src.camera)
    if key not in cache:
        X = apply(invert(src.T_world_from_rover_est), run.target.point_world)
        cache[key] = stereo_for_target(run.tr, src, run.target.pixel, X, params)
    cloud, problem = cache[key]
    return cloud, problem


def start_body_tracker(
    run: Runner,
    tracker: TrackerLike,
    cap: Capture,
    method: str,
    *,
    image: NDArray[Any] | None = None,
) -> tuple[TrackResult, bool]:
    """Start a body-camera tracker by the image-based handoff; (the result, whether it started).

    ``image`` is ``cap``'s image when the caller has read it already.
    """
    from rovertrack.geometry import apply, invert
    from rovertrack.handoff.core import image_handoff, move_points
    from rovertrack.handoff.geometric import with_calibration
    from rovertrack.tracking.tracker import search_window

    assert run.target is not None
    t0 = time.perf_counter()
    p = run.params
    pred = run.predict(cap)
    t_pred = 1e3 * (time.perf_counter() - t0)
    hp = _params(run, cap)
    wide = with_calibration(
        pred,
        run.tr.rig,
        cap.camera,
        run.target.point_world,
        cap.T_world_from_rover_est,
        sigma_rad=hp.extrinsic_sigma_rad,
        sigma_m=hp.extrinsic_sigma_m,
    )
    half = search_window(wide, p)
    base: dict[str, Any] = {
        "frame": cap.frame,
        "camera": cap.camera,
        "method": method,
        "predicted_pixel": pred.pixel,
        "search_half_size": half,
    }
    if pred.status != "ok":
        res = TrackResult.create(
            status="lost", reason="not_visible", **base, timings_ms={"predict": t_pred}
        )
        return res, False
    image = run.tr.image(cap) if image is None else image
    t = time.perf_counter()
    cloud, problem = mast_cloud(run, hp)
    t_stereo = 1e3 * (time.perf_counter() - t)
    timings = {"predict": t_pred, "handoff_stereo": t_stereo}
    src = run.target.capture
    if cloud is None or not cloud.ok:
        res = TrackResult.create(
            status="fallback",
            reason=f"{START_REASON}+{problem}",
            pixel=np.asarray(pred.pixel),
            timings_ms=timings,
            **base,
        )
        return _finish(run, tracker, cap, pred, res, image, t0)
    T_now_from_src = invert(cap.T_world_from_rover_est) @ src.T_world_from_rover_est
    X_src, why = cloud.target_point(run.target.pixel)
    if why == "target_disparity_inconsistent":  # it would misplace the synthetic view's target
        res = TrackResult.create(
            status="fallback",
            reason=f"{START_REASON}+{why}",
            pixel=np.asarray(pred.pixel),
            timings_ms=timings,
            **base,
        )
        return _finish(run, tracker, cap, pred, res, image, t0)
    if not np.all(np.isfinite(X_src)):
        X_src = apply(invert(src.T_world_from_rover_est), run.target.point_world)
    pts = move_points(T_now_from_src, cloud.points[cloud.valid])
    ih = image_handoff(
        pts,
        cloud.intensities[cloud.valid],
        run.tr.camera_model(cap, "rover"),
        image,
        apply(T_now_from_src, X_src),
        pred.pixel,
        half,
        body_mask=np.asarray(image) < p.saturation,
        params=hp.match,
    )
    m = ih.match
    timings.update({"handoff_render": ih.timings_ms["render"], "ncc": ih.timings_ms["match"]})
    if m.status == "ok":
        status, pixel, reason = "tracked", np.asarray(m.pixel), START_REASON
    elif m.ok:
        # NCC only (its refinement failed): an unrefined answer, as the tracker's own
        # fallbacks; it neither starts the tracker nor moves the 3D target.
        status, pixel = "fallback", np.asarray(m.pixel)
        reason = f"{START_REASON}+ncc_only:{m.reason}"
    else:
        status, pixel = "fallback", np.asarray(pred.pixel)
        reason = f"{START_REASON}+{m.reason}"
    res = TrackResult.create(
        status=status,  # type: ignore[arg-type]
        reason=reason,
        pixel=pixel,
        warp=m.warp if m.status == "ok" else None,
        ncc_pixel=m.ncc_pixel if m.ok else None,
        ncc_score=m.ncc_score,
        lk_zncc=m.lk_zncc,
        template_half_px=float(hp.match.ncc_template_half_px),
        timings_ms=timings,
        **base,
    )
    return _finish(run, tracker, cap, pred, res, image, t0)


def _finish(
    run: Runner,
    tracker: TrackerLike,
    cap: Capture,
    pred: Any,
    res: TrackResult,
    image: NDArray[Any],
    t0: float,
) -> tuple[TrackResult, bool]:
    res = run.check(res, cap, pred, None, image)
    # Only a verified start (the match succeeded and the 3D check passed) starts the tracker:
    # one started at the bare prediction would report its error as "tracked" ever after.
    started = res.status == "tracked"
    if started:
        from rovertrack.tracking.tracker import Tracker

        if isinstance(tracker, Tracker):
            tracker.start(image, res.pixel, geometry=run.view(cap, image))
        else:
            tracker.start(image, res.pixel)
    timings = dict(res.timings_ms)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    return dataclasses.replace(res, timings_ms=timings), started
