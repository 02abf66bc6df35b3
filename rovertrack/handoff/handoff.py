"""The handoff at one stop of a traverse: :func:`handoff` -> :class:`HandoffResult`.

What the rover knows at the handoff stop: the mast stereo pair looking at the target, the
target's pixel in the left mast image (the tracker's answer there; standalone, the caller
passes it, or the simulator's true pixel is used and the result says so in ``notes``), the
logged kinematics and the logged body camera models. From these:

* ``"geometric"``: the target's 3D point (stereo at the mast pixel,
  :func:`~rovertrack.pointing.designate`) projected into the body camera
  (:func:`~rovertrack.handoff.geometric.geometric_handoff`);
* ``"image"``: the mast dense stereo cloud rendered into the body camera and matched
  (:func:`~rovertrack.handoff.core.image_handoff`), searched around the geometric prior
  within its covariance (target, pose and extrinsic uncertainty);
* ``"registration"``: the body pair's stereo cloud registered to the mast cloud
  (:mod:`rovertrack.registration`); the corrected body model re-projects the target;
* ``"combined"``: the registration's corrected model renders the synthetic image and centres a
  smaller window; when that does not match (or the registration is not ``"ok"``, or its
  correction moves the target out of the prior's window), the image handoff with the logged
  model and the prior's window is tried (``notes`` say which one answered).

Failures of normal operation are results (``status == "failed"`` with a reason): no mast image
or no stereo partner at the stop, no body image, the target not locatable in 3D, an empty
overlap between the views, all-invalid disparities, a target disparity its neighbourhood does
not share (``target_disparity_inconsistent``), a failed match.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ConfigError, DatasetError
from rovertrack.handoff.core import image_handoff, move_points, registration_model
from rovertrack.handoff.geometric import (
    geometric_handoff,
    search_half_size,
)
from rovertrack.handoff.result import (
    METHODS,
    HandoffParams,
    HandoffResult,
    scaled_params,
)
from rovertrack.handoff.stereo import StereoCloud, dense_stereo

if TYPE_CHECKING:
    from rovertrack.datasets import Capture, Traverse

__all__ = [
    "METHODS",
    "HandoffParams",
    "HandoffResult",
    "handoff",
    "scaled_params",
    "stereo_for_target",
]


# ------------------------------------------------------------------------------ helpers
def _partner(tr: Traverse, camera: str) -> str | None:
    for left, right in tr.rig.stereo_pairs.values():
        if left == camera:
            return right
    return None


def _mast_left(tr: Traverse) -> str:
    des = tr.designation
    if des is not None and des.camera in tr.rig.mast_cameras:
        return des.camera
    for left, _ in tr.rig.stereo_pairs.values():
        if left in tr.rig.mast_cameras:
            return left
    msg = f"{tr.path}: the rig has no mast stereo pair (pairs: {dict(tr.rig.stereo_pairs)})"
    raise DatasetError(msg)


def _body_left(tr: Traverse) -> str:
    for left, _ in tr.rig.stereo_pairs.values():
        if left in tr.rig.body_cameras:
            return left
    if tr.rig.body_cameras:
        return tr.rig.body_cameras[0]
    msg = f"{tr.path}: the rig has no body camera"
    raise DatasetError(msg)


def _at_stop(tr: Traverse, stop: int, camera: str) -> Capture | None:
    caps = [c for c in tr.captures if c.stop == stop and c.camera == camera]
    return caps[-1] if camera in tr.rig.mast_cameras and caps else (caps[0] if caps else None)


def _error(pixel: FloatArray, truth: FloatArray | None) -> float:
    if truth is None or not np.all(np.isfinite(pixel)):
        return math.nan
    return float(np.hypot(*(np.asarray(pixel) - np.asarray(truth))))


def stereo_for_target(
    tr: Traverse,
    left: Capture,
    pixel: FloatArray,
    target_rover: FloatArray,
    params: HandoffParams,
    *,
    images: tuple[Any, Any] | None = None,
) -> tuple[StereoCloud | None, str]:
    """Dense stereo of a left capture and its partner around ``pixel``; (cloud, problem).

    The depth interval is ``params.depth_interval`` times the target's distance from the left
    camera. ``images``: the pair's images when the caller has read them. Returns
    ``(None, "no_stereo_partner")`` when the pair's right image is missing.
    """
    right_name = _partner(tr, left.camera)
    if right_name is None:
        return None, "no_stereo_partner"
    try:
        right = tr.capture(left.frame, right_name)
        img_l, img_r = (tr.image(left), tr.image(right)) if images is None else images
    except DatasetError:
        return None, "no_stereo_partner"
    model_l, model_r = tr.camera_model(left, "rover"), tr.camera_model(right, "rover")
    sp = params.stereo
    if params.depth_interval is not None:
        W, H = model_l.image_size
        o, _ = model_l.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
        z = float(np.linalg.norm(np.asarray(target_rover) - np.asarray(o)))
        lo, hi = params.depth_interval
        sp = dataclasses.replace(sp, min_depth_m=lo * z, max_depth_m=hi * z)
    cloud = dense_stereo(
        img_l, img_r, model_l, model_r, params=sp, centre=pixel, saturation=params.saturation
    )
    return cloud, "" if cloud.ok else cloud.reason


# ------------------------------------------------------------------------------ the handoff
def handoff(
    traverse: Traverse,
    stop: int,
    *,
    camera: str | None = None,
    method: str = "image",
    params: HandoffParams | None = None,
    mast_pixel: FloatArray | None = None,
) -> HandoffResult:
    """Hand the target over from the mast to a body camera at ``stop``.

    Parameters
    ----------
    traverse : Traverse
    stop : int
        The stop whose mast pair and body image are used (the traverse's handoff stop).
    camera : str, optional
        The body camera (default: the left camera of the first body stereo pair).
    method : {"image", "geometric", "registration", "combined"}
    params : HandoffParams, optional
        Default: :func:`scaled_params` for the traverse's image sizes.
    mast_pixel : (2,) array_like, optional
        The target in the left mast image at that stop (the tracker's answer); default the
        simulator's true pixel (``notes`` says ``mast_pixel=truth``).

    Returns
    -------
    HandoffResult

    Raises
    ------
    ConfigError
        For an unknown method or camera.
    DatasetError
        For a stop without captures, a rig without mast or body cameras, or no mast pixel
        (none given and no truth).
    """
    t_all = time.perf_counter()
    if method not in METHODS:
        msg = f"method: expected one of {', '.join(METHODS)}, got {method!r}"
        raise ConfigError(msg)
    tr = traverse
    if not any(c.stop == stop for c in tr.captures):
        stops = sorted({c.stop for c in tr.captures})
        msg = f"{tr.path}: no captures at stop {stop}; stops are {stops[0]}..{stops[-1]}"
        raise DatasetError(msg)
    cam = _body_left(tr) if camera is None else camera
    if cam not in tr.rig.body_cameras:
        msg = f"camera: expected a body camera out of {list(tr.rig.body_cameras)}, got {cam!r}"
        raise ConfigError(msg)
    mast_name = _mast_left(tr)
    body_cap = _at_stop(tr, stop, cam)
    mast_cap = _at_stop(tr, stop, mast_name)
    base: dict[str, Any] = {
        "method": method,
        "camera": cam,
        "frame": -1 if body_cap is None else body_cap.frame,
        "stop": stop,
    }

    def failed(reason: str, **kw: Any) -> HandoffResult:
        kw.setdefault("timings_ms", {})["total"] = 1e3 * (time.perf_counter() - t_all)
        return HandoffResult(status="failed", reason=reason, pixel=np.full(2, np.nan), **base, **kw)

    if mast_cap is None:
        return failed("no_mast_image_at_stop")
    if body_cap is None:
        return failed("no_body_image_at_stop")
    if params is None:
        p = scaled_params(tr.image_size(mast_cap)[0], tr.image_size(body_cap)[0])
    else:
        p = params
    notes = ""
    if mast_pixel is None:
        if mast_cap.target_pixel_true is None:
            msg = f"{tr.path}: stop {stop}: no mast pixel given and no true pixel to use"
            raise DatasetError(msg)
        mast_pixel, notes = np.asarray(mast_cap.target_pixel_true), "mast_pixel=truth"
    px_mast = np.asarray(mast_pixel, dtype=np.float64)
    truth = body_cap.target_pixel_true
    timings: dict[str, float] = {}

    # The 3D target: stereo at the mast pixel (what the tracker's 3D check measured there).
    from rovertrack.geometry import apply, invert
    from rovertrack.pointing import designate

    right_name = _partner(tr, mast_name)
    try:
        if right_name is None:
            raise DatasetError(right_name)
        right_cap = tr.capture(mast_cap.frame, right_name)
        img_r = tr.image(right_cap)
    except DatasetError:
        return failed("no_stereo_partner", notes=notes, timings_ms=timings)
    img_l = tr.image(mast_cap)
    ml, mr = tr.camera_model(mast_cap, "rover"), tr.camera_model(right_cap, "rover")
    t0 = time.perf_counter()
    d = designate(img_l, img_r, ml, mr, px_mast, T_world_from_rover=mast_cap.T_world_from_rover_est)
    timings["designate"] = 1e3 * (time.perf_counter() - t0)
    if not d.ok:
        return failed(f"mast_designation_failed:{d.reason}", notes=notes, timings_ms=timings)
    T_body_from_mast = invert(body_cap.T_world_from_rover_est) @ mast_cap.T_world_from_rover_est
    X_body = apply(T_body_from_mast, np.asarray(d.point_rover))
    prior = geometric_handoff(
        tr.rig,
        cam,
        d.point_world,
        body_cap.T_world_from_rover_est,
        target_cov=d.cov_world,
        extrinsic_sigma_rad=p.extrinsic_sigma_rad,
        extrinsic_sigma_m=p.extrinsic_sigma_m,
    )
    half = search_half_size(
        prior, n_sigma=p.n_sigma, min_px=p.min_search_half_px, max_px=p.max_search_half_px
    )
    extra: dict[str, Any] = {
        "prior_pixel": np.asarray(prior.pixel),
        "search_half_px": half,
        "prior_error_px": _error(np.asarray(prior.pixel), truth),
        "notes": notes,
        "timings_ms": timings,
    }
    if not prior.ok:
        return failed(f"target_not_in_body_camera:{prior.status}", **extra)
    if method == "geometric":
        timings["total"] = 1e3 * (time.perf_counter() - t_all)
        px = np.asarray(prior.pixel)
        return HandoffResult(status="ok", reason="", pixel=px, error_px=_error(px, truth),
                             **base, **extra)  # fmt: skip

    t0 = time.perf_counter()
    cloud, problem = stereo_for_target(
        tr, mast_cap, px_mast, np.asarray(d.point_rover), p, images=(img_l, img_r)
    )
    timings["stereo"] = 1e3 * (time.perf_counter() - t0)
    if cloud is None or not cloud.ok:
        return failed(problem, **extra)
    # The target as the cloud places it (consistent with its texture in the synthetic view);
    # a disparity its neighbourhood does not share would place it off its texture.
    X_cloud, why = cloud.target_point(px_mast)
    if why == "target_disparity_inconsistent":
        return failed(why, **extra)
    if np.all(np.isfinite(X_cloud)):
        X_body = apply(T_body_from_mast, X_cloud)
    pts = move_points(T_body_from_mast, cloud.points[cloud.valid])
    inten = cloud.intensities[cloud.valid]
    body_model = tr.camera_model(body_cap, "rover")
    body_img = tr.image(body_cap)

    reg: Any = None
    logged_model = body_model
    corrected = None
    if method in ("registration", "combined"):
        t0 = time.perf_counter()
        corrected, reg = _register(tr, body_cap, body_model, X_body, prior.pixel, pts, inten, p)
        timings["registration"] = 1e3 * (time.perf_counter() - t0)
        extra["registration"] = reg
        why = reg if isinstance(reg, str) else f"registration_{reg.status}:{reg.reason}"
        if corrected is not None:
            # A correction must agree with the prior: its projection inside the prior's window.
            c_px = np.asarray(corrected.project(X_body))
            d = np.abs(c_px - np.asarray(prior.pixel))
            if not (np.all(np.isfinite(d)) and d[0] <= half[0] and d[1] <= half[1]):
                corrected, why = None, "registration_outside_prior"
        if method == "registration":
            if corrected is None:
                return failed(why, **extra)
            px = np.asarray(corrected.project(X_body))
            timings["total"] = 1e3 * (time.perf_counter() - t_all)
            return HandoffResult(status="ok", reason="", pixel=px, score=float(reg.fitness),
                                 error_px=_error(px, truth), **base, **extra)  # fmt: skip
        if corrected is None:
            extra["notes"] = "+".join(
                x for x in (notes, f"combined_without_registration:{why}") if x
            )

    attempts = []  # (model, window centre, window half size): registration first, if any
    if corrected is not None:
        c = (p.combined_search_half_px, p.combined_search_half_px)
        attempts.append((corrected, np.asarray(corrected.project(X_body)), c))
    attempts.append((logged_model, np.asarray(prior.pixel), half))
    mask = body_img < p.saturation
    for k, (model, centre, window) in enumerate(attempts):
        ih = image_handoff(
            pts, inten, model, body_img, X_body, centre, window, body_mask=mask, params=p.match
        )
        for key, ms in ih.timings_ms.items():
            timings[key] = timings.get(key, 0.0) + ms
        extra["synthetic"] = ih.rendering
        extra["synthetic_pixel"] = ih.synthetic_pixel
        extra["search_half_px"] = window
        m = ih.match
        if m.ok:
            if len(attempts) == 2 and k == 1:  # the registration's window did not match
                extra["notes"] = "+".join(x for x in (notes, "combined_match_at_prior") if x)
            reason = "" if m.status == "ok" else f"ncc_only:{m.reason}"
            timings["total"] = 1e3 * (time.perf_counter() - t_all)
            return HandoffResult(status="ok", reason=reason, pixel=np.asarray(m.pixel),
                                 score=m.score, error_px=_error(np.asarray(m.pixel), truth),
                                 **base, **extra)  # fmt: skip
    timings["total"] = 1e3 * (time.perf_counter() - t_all)
    return failed(f"match:{m.reason}" if m.reason != "empty_overlap" else "empty_overlap", **extra)


def _register(
    tr: Traverse,
    body_cap: Capture,
    body_model: Any,
    X_body: FloatArray,
    prior_pixel: FloatArray,
    mast_points: FloatArray,
    mast_intensities: Any,
    p: HandoffParams,
) -> tuple[Any, Any]:
    """The body pair's cloud (around the prior) registered to the mast cloud."""
    cloud, problem = stereo_for_target(tr, body_cap, np.asarray(prior_pixel), X_body, p)
    if cloud is None or not cloud.ok:
        return None, f"body_stereo_failed:{problem}"
    return registration_model(
        cloud.points[cloud.valid],
        mast_points,
        body_model,
        body_colors=cloud.intensities[cloud.valid],
        mast_colors=mast_intensities,
        method=p.registration_method,
        voxel_m=p.registration_voxel_m,
    )
