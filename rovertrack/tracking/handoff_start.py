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

Without mast stereo (the 3D target's mast camera has no partner: a one-camera designation) the
start is the geometric handoff's (:func:`geometric_start`, reason ``"handoff_geometric"``): the
3D target is re-located from the last tracked image of that camera with its range map
(:func:`relocated_target`); that range map is rendered and matched in place of the mast stereo
(reason ``"handoff_image_range_map"``, :func:`range_map_points`), else the target's bare
projection starts the tracker, checked in 3D by the body pair (:func:`geometric_start`).
"""

from __future__ import annotations

import dataclasses
import time
import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.result import TrackResult

if TYPE_CHECKING:
    from rovertrack.datasets import Capture
    from rovertrack.handoff.handoff import HandoffParams
    from rovertrack.handoff.stereo import StereoCloud
    from rovertrack.tracking.run_state import Runner
    from rovertrack.tracking.tracker import TrackerLike

__all__ = [
    "GEOMETRIC_REASON",
    "RANGE_MAP_REASON",
    "START_REASON",
    "geometric_start",
    "mast_cloud",
    "range_map_points",
    "relocated_target",
    "start_body_tracker",
]

#: Reason of a body tracker's start (first note of the result's reason).
START_REASON = "handoff_image"
#: Reasons of a start without mast stereo: the mast range map rendered, the bare projection.
RANGE_MAP_REASON = "handoff_image_range_map"
GEOMETRIC_REASON = "handoff_geometric"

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
    from rovertrack.handoff.core import move_points
    from rovertrack.handoff.geometric import with_calibration
    from rovertrack.tracking.run_state import partner
    from rovertrack.tracking.tracker import search_window

    assert run.target is not None
    if partner(run.tr, run.target.capture.camera) is None:
        return geometric_start(run, tracker, cap, method, image=image)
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
    res = _render_and_match(
        run, cap, pred, image, pts, cloud.intensities[cloud.valid], apply(T_now_from_src, X_src),
        half, hp, base, timings, START_REASON,
    )  # fmt: skip
    return _finish(run, tracker, cap, pred, res, image, t0)


def _render_and_match(
    run: Runner,
    cap: Capture,
    pred: Any,
    image: NDArray[Any],
    points: NDArray[Any],
    intensities: NDArray[Any],
    target_now: NDArray[Any],
    half: tuple[float, float],
    hp: HandoffParams,
    base: dict[str, Any],
    timings: dict[str, float],
    prefix: str,
) -> TrackResult:
    """The image handoff's match of a source cloud (in ``cap``'s rover frame) into ``cap``:
    ``"tracked"`` with reason ``prefix`` for a refined match, else a ``"fallback"`` (the NCC
    pixel, ``prefix+ncc_only:WHY``; the prediction, ``prefix+WHY``). Not yet 3D-checked."""
    from rovertrack.handoff.core import image_handoff

    ih = image_handoff(
        points,
        intensities,
        run.tr.camera_model(cap, "rover"),
        image,
        target_now,
        pred.pixel,
        half,
        body_mask=np.asarray(image) < run.params.saturation,
        params=hp.match,
    )
    m = ih.match
    timings.update({"handoff_render": ih.timings_ms["render"], "ncc": ih.timings_ms["match"]})
    if m.status == "ok":
        status, pixel, reason = "tracked", np.asarray(m.pixel), prefix
    elif m.ok:
        # NCC only (its refinement failed): an unrefined answer, as the tracker's own
        # fallbacks; it neither starts the tracker nor moves the 3D target.
        status, pixel = "fallback", np.asarray(m.pixel)
        reason = f"{prefix}+ncc_only:{m.reason}"
    else:
        status, pixel = "fallback", np.asarray(pred.pixel)
        reason = f"{prefix}+{m.reason}"
    return TrackResult.create(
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


def relocated_target(run: Runner) -> str:
    """Move the 3D target to the last tracked answer of its partnerless camera, in 3D.

    A one-camera run's 3D target stays where it was designated (its camera has no 3D check);
    at the handoff it is located again from the last ``"tracked"`` image of that camera
    (``run.last_tracked``) with that capture's range map
    (:func:`~rovertrack.pointing.one_camera.designate_one_camera`, with the joints'
    uncertainty), much closer to the rock than the designation. That answer is unverified: a
    wrong track moves the target with it. Returns the note for the start's reason:
    ``"target_from_range_map"``; ``""`` when there is no later answer; when it stays for
    another reason ``"target_not_relocated:WHY"`` (``no_range_map``, the range map's failure
    at the pixel, ``unreadable:<the problem, naming the file>``).
    """
    from rovertrack.datasets.schema import RangeSpec
    from rovertrack.errors import DatasetError
    from rovertrack.pointing.one_camera import DEFAULT_DEPTH_SIGMA_M
    from rovertrack.tracking.run_designation import designate
    from rovertrack.tracking.run_state import Target

    assert run.target is not None
    src = run.target.capture
    last = run.last_tracked.get(src.camera)
    if last is None or last[0].frame <= src.frame:
        return ""
    cap, pixel = last
    if cap.depth is None:
        return "target_not_relocated:no_range_map"
    try:
        image = run.tr.image(cap)
        d = designate(run, cap, pixel, image, RangeSpec("depth", DEFAULT_DEPTH_SIGMA_M))
    except DatasetError as err:
        return f"target_not_relocated:unreadable:{err}"
    if d is None or not d.ok:
        return f"target_not_relocated:{'none' if d is None else d.reason}"
    run.target = Target(
        np.asarray(d.point_world, dtype=np.float64),
        np.asarray(d.cov_world, dtype=np.float64),
        cap.pose_cov_est,
        cap,
        np.asarray(pixel, dtype=np.float64),
    )
    return "target_from_range_map"


def range_map_points(
    run: Runner, params: HandoffParams
) -> tuple[FloatArray, FloatArray] | str | None:
    """The source cloud of the image handoff from the range map of the 3D target's capture.

    Every pixel within ``params.stereo.roi_half_px`` of ``run.target.pixel`` placed along its
    ray (the capture's model in the rover frame) at its range; returns the points (N, 3),
    metres in that capture's rover frame, and the image's intensities (N,); None when the
    capture has no range map; the problem (``"no_range"``, ``"unreadable:<the problem, naming
    the file>"``) when its range map cannot be rendered.
    """
    from rovertrack.errors import DatasetError

    assert run.target is not None
    src = run.target.capture
    if src.depth is None:
        return None
    try:
        D = run.tr.depth(src)
        image = np.asarray(run.tr.image(src), dtype=np.float64)
    except DatasetError as err:
        return f"unreadable:{err}"
    if D is None:
        return None
    model = run.tr.camera_model(src, "rover")
    h, w = D.shape
    half = params.stereo.roi_half_px or max(h, w)
    u, v = (round(float(x)) for x in run.target.pixel)
    vv, uu = np.mgrid[
        max(v - half, 0) : min(v + half + 1, h), max(u - half, 0) : min(u + half + 1, w)
    ]
    r = np.asarray(D, dtype=np.float64)[vv, uu].ravel()
    o, d = model.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64))
    pts = np.asarray(o) + r[:, None] * np.asarray(d)
    ok = np.isfinite(r) & (r > 0) & np.all(np.isfinite(pts), axis=1)
    if not ok.any():
        return "no_range"
    return pts[ok], image[vv, uu].ravel()[ok]


def geometric_start(
    run: Runner,
    tracker: TrackerLike,
    cap: Capture,
    method: str,
    *,
    image: NDArray[Any] | None = None,
) -> tuple[TrackResult, bool]:
    """Start a body-camera tracker without mast stereo: rendered from a range map, else the
    geometric handoff.

    The 3D target is re-located first (:func:`relocated_target`) and predicted in ``cap``
    (search window widened by the extrinsic's uncertainty, as the image handoff's). When its
    capture has a range map, that map is rendered into ``cap`` and matched as the mast stereo
    would be (:func:`range_map_points`; reason ``"handoff_image_range_map"``); a match that
    is refined and passes the 3D check starts the tracker. Otherwise the tracker's first
    template is cut at the projection itself (reason ``"handoff_geometric"``, with
    ``range_map_handoff_failed:WHY`` when the rendering was tried), checked in 3D with the
    body pair first (:meth:`Runner.check`: a failure is a ``"fallback"``, tried again at the
    next image; a pass moves the 3D target to the body pair's point). That pixel carries the
    projection's error (the mast head's pointing, the range map's, the body extrinsic's:
    10-45 px on the small simulated traverse), and so does every later answer.

    Returns
    -------
    (TrackResult, bool)
        The start's result and whether the tracker started.
    """
    from rovertrack.geometry import apply, invert
    from rovertrack.handoff.geometric import with_calibration
    from rovertrack.tracking.run_state import join_notes
    from rovertrack.tracking.tracker import search_window

    assert run.target is not None
    t0 = time.perf_counter()
    note = relocated_target(run)
    pred = run.predict(cap)
    hp = _params(run, cap)
    wide = with_calibration(
        pred, run.tr.rig, cap.camera, run.target.point_world, cap.T_world_from_rover_est,
        sigma_rad=hp.extrinsic_sigma_rad, sigma_m=hp.extrinsic_sigma_m,
    )  # fmt: skip
    timings = {"predict": 1e3 * (time.perf_counter() - t0)}
    half = search_window(wide, run.params)
    base: dict[str, Any] = {
        "frame": cap.frame,
        "camera": cap.camera,
        "method": method,
        "predicted_pixel": pred.pixel,
        "predicted_cov": pred.cov_px,
        "search_half_size": half,
    }
    if pred.status != "ok":
        res = TrackResult.create(status="lost", reason="not_visible", timings_ms=timings, **base)
        return res, False
    image = run.tr.image(cap) if image is None else image
    failed = ""
    t = time.perf_counter()
    got = range_map_points(run, hp)
    timings["handoff_range_map"] = 1e3 * (time.perf_counter() - t)
    if isinstance(got, str):
        failed = f"range_map_handoff_failed:{got}"
    elif got is not None:
        src = run.target.capture
        T_now_from_src = invert(cap.T_world_from_rover_est) @ src.T_world_from_rover_est
        X_now = apply(invert(cap.T_world_from_rover_est), run.target.point_world)
        res = _render_and_match(
            run, cap, pred, image, apply(T_now_from_src, got[0]), got[1], X_now, half, hp,
            base, dict(timings), RANGE_MAP_REASON,
        )  # fmt: skip
        res = dataclasses.replace(res, reason=join_notes(res.reason, note))
        out, started = _finish(run, tracker, cap, pred, res, image, t0)
        if started:
            return out, True
        why = out.reason.removeprefix(RANGE_MAP_REASON).lstrip("+").split("+")[0]
        failed = f"range_map_handoff_failed:{why or out.status}"
        timings = {k: v for k, v in out.timings_ms.items() if k != "total"}
    pixel = np.asarray(pred.pixel, dtype=np.float64)
    res = TrackResult.create(
        status="tracked",
        reason=join_notes(GEOMETRIC_REASON, note, failed),
        pixel=pixel,
        warp=np.hstack([np.eye(2), pixel[:, None]]),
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
