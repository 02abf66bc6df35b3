"""The start of a body-camera tracker at the handoff (a stand-in until issue 6).

Until the real handoff (dense stereo reprojection, issue 6), a left hazard camera's tracker is
started from the geometric projection of the current 3D target, refined by NCC against a
template synthesised from the last verified mast image (:func:`handoff_template`). The start is
reported with reason ``"handoff_projection"``. Only a start whose NCC matched and whose 3D check
passed (status ``"tracked"``) starts the tracker; otherwise the bare projection is reported as
``"fallback"`` (``"handoff_projection+ncc_<reason>"``) and the start is tried again on the next
image: a tracker started at an unverified pixel would report that pixel's error as "tracked"
in every later image (on the benchmark's seed 5 a 100 px projection error did).
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.result import TrackResult

if TYPE_CHECKING:
    from rovertrack.datasets import Capture
    from rovertrack.tracking.run import _Runner
    from rovertrack.tracking.tracker import TrackerLike

__all__ = ["handoff_template", "start_body_tracker"]


def handoff_template(
    run: _Runner, cap: Capture, centre: FloatArray, half: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """A template of the last verified mast view resampled into ``cap``'s camera.

    Hazard pixel rays are cut with the plane through the 3D target facing the mast camera;
    the points are looked up (bilinear) in the mast image. Mask: the ray meets the plane in
    front of both cameras and lands on unsaturated pixels of the mast image.
    """
    import cv2

    from rovertrack.geometry import apply, invert

    assert run.target is not None
    tr, src = run.tr, run.target.capture
    T_now_from_src = invert(cap.T_world_from_rover_est) @ src.T_world_from_rover_est
    mast = tr.camera_model(src, "rover").transformed(T_now_from_src, frame="rover")
    body = tr.camera_model(cap, "rover")
    X = apply(invert(cap.T_world_from_rover_est), run.target.point_world)
    c_mast, _ = mast.unproject([(mast.width - 1) / 2.0, (mast.height - 1) / 2.0])
    normal = (np.asarray(c_mast) - X) / np.linalg.norm(np.asarray(c_mast) - X)
    offs = np.arange(-half, half + 1, dtype=np.float64)
    du, dv = np.meshgrid(offs, offs)
    grid = np.stack([centre[0] + du, centre[1] + dv], axis=-1)
    o, d = body.unproject(grid)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = ((X - o) @ normal) / (d @ normal)
        P = o + lam[..., None] * d
        uv = mast.project(P.reshape(-1, 3)).reshape(*lam.shape, 2)
    image = tr.image(src)
    mx, my = uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)
    tpl = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    valid = (image < run.params.saturation).astype(np.float32)
    vmap = cv2.remap(
        valid, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
    )
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(lam) & (lam > 0) & np.all(np.isfinite(uv), axis=-1)
        ok &= vmap >= 1.0 - 1e-4
    return np.asarray(tpl, dtype=np.float32), np.asarray(ok, dtype=np.bool_)


def start_body_tracker(
    run: _Runner,
    tracker: TrackerLike,
    cap: Capture,
    method: str,
    *,
    image: NDArray[Any] | None = None,
) -> tuple[TrackResult, bool]:
    """Start a body-camera tracker; (the result, whether it started).

    ``image`` is ``cap``'s image when the caller has read it already.
    """
    from rovertrack.tracking.ncc import ncc_search
    from rovertrack.tracking.tracker import search_window

    t0 = time.perf_counter()
    p = run.params
    pred = run.predict(cap)
    t_pred = 1e3 * (time.perf_counter() - t0)
    half = search_window(pred, p)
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
    tpl, tmask = handoff_template(run, cap, pred.pixel, p.ncc_template_half_px)
    match = ncc_search(
        image,
        tpl,
        pred.pixel,
        half,
        image_mask=image < p.saturation,
        template_mask=tmask,
        min_score=p.ncc_min_score,
        ambiguity_margin=p.ncc_ambiguity_margin,
    )
    t_ncc = 1e3 * (time.perf_counter() - t)
    if match.status == "ok":
        status, reason, pixel = "tracked", "handoff_projection", np.asarray(match.pixel)
    else:
        status, reason = "fallback", f"handoff_projection+ncc_{match.reason}"
        pixel = np.asarray(pred.pixel)
    res = TrackResult.create(
        status=status,  # type: ignore[arg-type]
        reason=reason,
        pixel=pixel,
        ncc_pixel=match.pixel if match.status == "ok" else None,
        ncc_score=match.score,
        timings_ms={"predict": t_pred, "ncc": t_ncc},
        **base,
    )
    res = run.check(res, cap, pred, None, image)
    # Only a verified start (NCC matched and the 3D check passed) starts the tracker: one
    # started at the bare projection would report its error as "tracked" ever after.
    started = res.status == "tracked"
    if started:
        tracker.start(image, res.pixel)
    timings = dict(res.timings_ms)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    return dataclasses.replace(res, timings_ms=timings), started
