"""Tracking accuracy against ground truth: per-image errors and their summary.

Reads a traverse's truth (``Capture.target_pixel_true`` and ``target_visibility``) and a list of
tracking results (anything with ``frame``, ``camera``, ``status``, ``reason``, ``pixel`` and
``timings_ms``, e.g. :class:`rovertrack.tracking.result.TrackResult`); never re-runs tracking.

A **failure** is an image where the target is visible and the answer is more than
``failure_px`` from the truth, or missing. It is **flagged** when the result says so (status
``fallback`` or ``lost``) and **unflagged** (silent) when the result claims ``tracked``.

Figures in the units an arm cares about come beside the pixels: the answer's offset on the
target's true surface (:func:`~rovertrack.evaluation.surface.image_surface_offset_mm`, from
the truth-side range maps, in :mod:`rovertrack.evaluation.surface`) and
the target in the rover frame against the truth (``target_err_rover_mm`` of
:func:`traverse_metrics`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ShapeError
from rovertrack.evaluation.surface import (
    SurfaceOffset,
    _surface_point,
    image_surface_offset_mm,
    surface_offset,
)
from rovertrack.tracking.result import TRACK_STATUSES

__all__ = [
    "FAILURE_PX",
    "DesignationFloor",
    "SurfaceOffset",
    "capture_poses",
    "designation_floor",
    "image_errors",
    "image_surface_offset_mm",
    "localization_floor",
    "summarize",
    "surface_offset",
    "traverse_metrics",
]

#: An answer farther than this from the true pixel is a failure (the issue's 5 px).
FAILURE_PX = 5.0


def image_errors(traverse: Any, results: Iterable[Any]) -> list[dict[str, Any]]:
    """One row per result: where it was, what it said, and its error against the truth (px)."""
    rows = []
    for r in results:
        cap = traverse.capture(r.frame, r.camera)
        truth = cap.target_pixel_true
        visible = cap.target_visibility == "visible" and truth is not None
        pixel = np.asarray(r.pixel, dtype=np.float64)
        err = (
            float(np.linalg.norm(pixel - truth))
            if visible and np.all(np.isfinite(pixel))
            else math.nan
        )
        rows.append(
            {
                "frame": r.frame,
                "camera": r.camera,
                "stop": cap.stop,
                "stage": cap.stage,
                "status": r.status,
                "reason": r.reason,
                "visible": visible,
                "error_px": err,
                "time_ms": _update_ms(r.timings_ms),
                "check_ms": float(r.timings_ms.get("check_3d", math.nan)),
            }
        )
    return rows


def _update_ms(timings: Mapping[str, float]) -> float:
    """The tracker's own time for an image: the total less the prediction, the 3D check
    and the stereo inputs (the partner image and the rectified pair, which the runner makes
    once for the 3D check and the tracker's relief): the runner's, the same for every method;
    and less the runner's relief correction of rovertrack's answers near the rock (its own
    stage, on the image's dense stereo, after the update: ``"relief_correction"``), and its
    rerun of the chain with the relief measured near the rock (``"relief_rerun"``).
    NaN for a body camera's handoff image (its timings have ``handoff_stereo``): the handoff
    stage (dense stereo, rendering, matching; docs/benchmarks.md has its own table) starts the
    tracker there, no update runs."""
    if "handoff_stereo" in timings:
        return math.nan
    total = float(timings.get("total", math.nan))
    runner = ("predict", "check_3d", "stereo_inputs", "relief_correction", "relief_rerun")
    extra = sum(float(timings.get(k, 0.0)) for k in runner)
    extra = extra if math.isfinite(extra) else 0.0
    return total - extra


def _stats(x: Sequence[float]) -> dict[str, float]:
    a = np.asarray([v for v in x if math.isfinite(v)], dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "median": math.nan, "p95": math.nan, "max": math.nan}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def summarize(rows: Sequence[dict[str, Any]], *, failure_px: float = FAILURE_PX) -> dict[str, Any]:
    """Accuracy and failure counts of :func:`image_errors` rows.

    Returns
    -------
    dict
        ``all`` / ``mast`` / ``body`` error statistics (median, p95, max, px) over the images with
        an answer and a visible target; ``final_mast_error_px``: the last mast image of the
        approach (the handoff stop); ``failures``, ``flagged``, ``unflagged``: counts (see the
        module docstring); ``lost_when_occluded``: images with an occluded target reported
        lost or fallback, out of ``occluded``; ``time_ms``: median time of the tracker's update
        (without the runner's prediction and 3D check); ``check_ms``: median 3D-check time.
    """
    mast = [r for r in rows if r["camera"].startswith("mast")]
    body = [r for r in rows if not r["camera"].startswith("mast")]
    fails = [
        r
        for r in rows
        if r["visible"] and (not math.isfinite(r["error_px"]) or r["error_px"] > failure_px)
    ]
    unflagged = [r for r in fails if r["status"] == "tracked"]
    occluded = [r for r in rows if not r["visible"]]
    final = sorted(
        (r for r in mast if r["stage"] in ("approach", "handoff")), key=lambda r: r["frame"]
    )
    return {
        "images": len(rows),
        "status": {s: sum(r["status"] == s for r in rows) for s in TRACK_STATUSES},
        "all": _stats([r["error_px"] for r in rows if r["status"] != "lost"]),
        "mast": _stats([r["error_px"] for r in mast if r["status"] != "lost"]),
        "body": _stats([r["error_px"] for r in body if r["status"] != "lost"]),
        "final_mast_error_px": final[-1]["error_px"] if final else math.nan,
        "failures": len(fails),
        "flagged": len(fails) - len(unflagged),
        "unflagged": len(unflagged),
        "occluded": len(occluded),
        "lost_when_occluded": sum(r["status"] != "tracked" for r in occluded),
        "time_ms": _stats([r["time_ms"] for r in rows])["median"],
        "check_ms": _stats([r.get("check_ms", math.nan) for r in rows])["median"],
    }


def _frames_to_error_rows(frames: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """:func:`image_errors`-style rows from ``frames.csv`` rows (see rovertrack.pipeline.frames)."""
    out = []
    for f in frames:
        timings = {
            k[len("time_") : -len("_ms")]: float(v)
            for k, v in f.items()
            if k.startswith("time_") and k.endswith("_ms") and math.isfinite(float(v))
        }
        out.append(
            {
                "frame": int(f["frame"]),
                "camera": str(f["camera"]),
                "stop": int(f["stop"]),
                "stage": str(f["stage"]),
                "status": str(f["status"]),
                "reason": str(f["reason"]),
                "visible": f["visibility"] == "visible" and math.isfinite(float(f["u_true"])),
                "error_px": float(f["err_px"]),
                "time_ms": _update_ms(timings),
                "check_ms": float(timings.get("check_3d", math.nan)),
            }
        )
    return out


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def capture_poses(traverse: Any) -> dict[tuple[int, str], tuple[FloatArray, FloatArray | None]]:
    """``{(frame, camera): (T_world_from_rover_est, T_world_from_rover_true or None)}`` of a
    traverse's captures: what :func:`traverse_metrics` needs for ``target_err_rover_mm``."""
    return {
        (int(c.frame), str(c.camera)): (c.T_world_from_rover_est, c.T_world_from_rover_true)
        for c in traverse.captures
    }


def _arm_stop_row(frames: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The last image of the base-placement stage (of the whole run when it has none)."""
    base = [f for f in frames if f["stage"] == "base_placement"]
    pool = base if base else list(frames)
    return max(pool, key=lambda f: int(f["frame"])) if pool else None


def _rover_frame_error_mm(
    frames: Sequence[Mapping[str, Any]],
    point_world: FloatArray | None,
    target_world: Any,
    poses: Mapping[tuple[int, str], tuple[Any, Any]] | None,
) -> tuple[float, int | None]:
    """``target_err_rover_mm`` and the frame it is taken at (see :func:`traverse_metrics`)."""
    last = _arm_stop_row(frames)
    if point_world is None or target_world is None or poses is None or last is None:
        return math.nan, None
    T_est, T_true = poses.get((int(last["frame"]), str(last["camera"])), (None, None))
    if T_est is None or T_true is None:
        return math.nan, int(last["frame"])
    t = np.asarray(target_world, dtype=np.float64).reshape(3)
    belief = np.linalg.solve(np.asarray(T_est, np.float64), np.append(point_world, 1.0))[:3]
    truth = np.linalg.solve(np.asarray(T_true, np.float64), np.append(t, 1.0))[:3]
    return 1e3 * float(np.linalg.norm(belief - truth)), int(last["frame"])


def traverse_metrics(
    frames: Sequence[Mapping[str, Any]],
    *,
    target_world: Any = None,
    poses: Mapping[tuple[int, str], tuple[Any, Any]] | None = None,
    failure_px: float = FAILURE_PX,
) -> dict[str, Any]:
    """The metrics of one run of a traverse, from its ``frames.csv`` rows.

    Parameters
    ----------
    frames : sequence of mapping
        Typed rows of :func:`rovertrack.pipeline.frames.read_frames` (columns ``frame``,
        ``camera``, ``stage``, ``status``, ``reason``, ``err_px``, ``u_true``, ``visibility``,
        ``point_world_{x,y,z}_m`` and the ``time_*_ms`` timings).
    target_world : (3,) array_like of float64, optional
        The true target, metres in the world frame (``Traverse.target_world``).
    poses : mapping, optional
        ``(frame, camera) -> (T_world_from_rover_est, T_world_from_rover_true)``, 4x4 (the
        true one None when unknown): :func:`capture_poses` of the traverse.
    failure_px : float
        See the module docstring.

    Returns
    -------
    dict
        JSON-ready (None for "unknown"): ``frames``; the count of each status (``tracked``,
        ``fallback``, ``lost``, ``missing_image``); ``median_err_px``, ``p95_err_px``,
        ``max_err_px`` over every answered image with a visible target but the designation
        image itself; ``final_err_px`` (the last mast image of the approach, the handoff stop
        included); ``handoff_err_px`` (the first body-camera result that gives a pixel);
        ``median_surface_offset_mm``, ``p95_surface_offset_mm`` (the same images' answers on
        the target's true surface, frames.csv's ``surface_offset_mm``, see
        :func:`image_surface_offset_mm`) and ``final_surface_offset_mm`` (the last mast
        image's); ``target_err_m`` (distance of the last verified 3D target, the point of the
        last ``tracked`` result that has one, to ``target_world``: in the WORLD frame, so it
        holds the rover's pose drift since the designation as well as the tracking error);
        ``target_err_rover_mm`` (the same point where the rover believes it is at its last
        image of base placement, moved into its rover frame with that image's estimated pose
        -- at that stop it is the body stereo's own triangulation -- against the true target
        moved into the rover frame with the true pose: what an arm placed from that stop
        would miss by, odometry drift since the designation left out; the run's last image
        when it has no base placement) and ``target_err_rover_frame`` (that image's frame);
        ``designation`` (status and
        reason of the first row); ``problems`` (one line each: missing images, a failed
        designation); ``summary`` (:func:`summarize` of the same images, timings left out);
        ``timing`` (median update and 3D-check milliseconds).

    Examples
    --------
    >>> row = dict(frame=0, camera="mast_left", stop=0, stage="panorama", status="tracked",
    ...            reason="designated", err_px=0.0, u_true=5.0, visibility="visible",
    ...            point_world_x_m=1.0, point_world_y_m=0.0, point_world_z_m=0.0)
    >>> m = traverse_metrics([row], target_world=[1.0, 0.0, 0.1])
    >>> m["frames"], m["tracked"], round(m["target_err_m"], 3), m["median_err_px"]
    (1, 1, 0.1, None)
    """
    rows = _frames_to_error_rows(frames)
    later = [r for r in rows if r["reason"] != "designated"]
    s = summarize(later, failure_px=failure_px)
    errs = s["all"]
    body = [r for r in rows if not r["camera"].startswith("mast")]
    handoff = next((r for r in body if r["status"] in ("tracked", "fallback")), None)
    if handoff is not None and handoff["reason"] == "designated":
        handoff = None  # designated in a body camera (a rover without a mast): no handoff
    target_err = math.nan
    point: FloatArray | None = None
    for f in reversed(frames):
        p = np.array([float(f[f"point_world_{a}_m"]) for a in "xyz"])
        if f["status"] == "tracked" and np.all(np.isfinite(p)):
            point = p
            break
    if target_world is not None and point is not None:
        t = np.asarray(target_world, dtype=np.float64).reshape(3)
        target_err = float(np.linalg.norm(point - t))
    rover_err, rover_frame = _rover_frame_error_mm(frames, point, target_world, poses)
    offsets = [
        float(f.get("surface_offset_mm", math.nan))
        for f, r in zip(frames, rows, strict=True)
        if r["reason"] != "designated" and r["status"] != "lost"
    ]
    offset_stats = _stats(offsets)
    final_rows = sorted(
        (
            (int(f["frame"]), float(f.get("surface_offset_mm", math.nan)))
            for f, r in zip(frames, rows, strict=True)
            if r["reason"] != "designated"
            and r["camera"].startswith("mast")
            and r["stage"] in ("approach", "handoff")
        ),
    )
    final_offset = final_rows[-1][1] if final_rows else math.nan
    problems = [
        f"frame {r['frame']} {r['camera']}: {r['reason']}"
        for r in rows
        if r["status"] == "missing_image"
    ]
    first = rows[0] if rows else None
    if first is not None and (
        first["status"] == "missing_image" or first["reason"] != "designated"
    ):
        problems.insert(0, f"designation failed: {first['reason']}")
    timing = {"update_ms_median": s.pop("time_ms"), "check_ms_median": s.pop("check_ms")}
    counts = {k: int(sum(r["status"] == k for r in rows)) for k in TRACK_STATUSES}
    return _json_ready(
        {
            "frames": len(rows),
            **counts,
            "median_err_px": errs["median"],
            "p95_err_px": errs["p95"],
            "max_err_px": errs["max"],
            "final_err_px": s["final_mast_error_px"],
            "handoff_err_px": handoff["error_px"] if handoff is not None else math.nan,
            "median_surface_offset_mm": offset_stats["median"],
            "p95_surface_offset_mm": offset_stats["p95"],
            "final_surface_offset_mm": final_offset,
            "target_err_m": target_err,
            "target_err_rover_mm": rover_err,
            "target_err_rover_frame": rover_frame,
            "designation": None
            if first is None
            else {"status": first["status"], "reason": first["reason"]},
            "problems": problems,
            "summary": s,
            "timing": timing,
        }
    )


def _json_ready(x: Any) -> Any:
    """``x`` with NaN and infinities as None and numpy scalars as Python numbers."""
    if isinstance(x, Mapping):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return _finite(x)
    return x


class DesignationFloor(NamedTuple):
    """How precisely a designation image can pin its target down (:func:`designation_floor`)."""

    sigma_px: float  # the bound's RMS error (both axes) of the target's pixel in that image
    end_sigma_px: float  # the same error carried through the true surface into a later image
    end_px_per_px: float  # the largest stretch of that mapping: later-image px per px


def localization_floor(
    image_dn: ArrayLike,
    pixel: ArrayLike,
    half_px: int,
    *,
    gain_e_per_dn: float,
    read_noise_dn: float,
) -> FloatArray:
    """Cramér-Rao bound (2x2 covariance, px^2) of a template's position between two images.

    The template is the ``(2 half_px + 1)^2`` window of ``image_dn`` (raw counts, DN) around
    ``pixel``; it is matched into another image of the same scene with the same sensor noise
    (Poisson shot noise of ``gain_e_per_dn`` electrons per DN and Gaussian read noise), with
    an unknown gain and bias as Lucas-Kanade estimates them. Per pixel ``i`` the noise
    variance is ``x_i / gain + read^2`` in each image, so the difference of the two carries
    twice it, and the Fisher information of (translation, gain, bias) is
    ``sum_i s_i s_i^T / (2 var_i)`` with ``s_i = (du x_i, dv x_i, x_i, 1)``; the bound is the
    translation's block of its inverse. The gradients are central differences of the noisy
    image, whose own noise adds ``var_i / 2`` per axis to their square, taken off again.

    No unbiased estimator that sees only those pixels scatters less: it is a floor on how
    precisely the window can be found again, whatever the tracker (the images' blur, relief and
    interpolation add to it, never take from it). A window without texture (less gradient than its
    noise alone gives) has no floor: infinite variances.

    Raises
    ------
    ShapeError
        For an image that is not 2-D, or a window that does not fit inside it.
    ValueError
        For a non-positive gain, a negative read noise or a half size under 1.
    """
    img = np.asarray(image_dn, dtype=np.float64)
    if img.ndim != 2:
        msg = f"image_dn: expected a 2-D image, got shape {img.shape}"
        raise ShapeError(msg)
    if not (gain_e_per_dn > 0 and read_noise_dn >= 0 and int(half_px) >= 1):
        msg = (
            "expected gain_e_per_dn > 0, read_noise_dn >= 0 and half_px >= 1, got "
            f"{gain_e_per_dn}, {read_noise_dn}, {half_px}"
        )
        raise ValueError(msg)
    h = int(half_px)
    u, v = (round(float(x)) for x in np.asarray(pixel, dtype=np.float64).reshape(2))
    if not (h + 1 <= u < img.shape[1] - h - 1 and h + 1 <= v < img.shape[0] - h - 1):
        msg = f"pixel {pixel!r:.40}: its {2 * h + 1} px window and a 1 px border are not all inside"
        raise ShapeError(msg)
    win = img[v - h - 1 : v + h + 2, u - h - 1 : u + h + 2]
    x = win[1:-1, 1:-1].ravel()
    du = 0.5 * (win[1:-1, 2:] - win[1:-1, :-2]).ravel()
    dv = 0.5 * (win[2:, 1:-1] - win[:-2, 1:-1]).ravel()
    var = np.maximum(x, 0.0) / gain_e_per_dn + read_noise_dn**2
    S = np.stack([du, dv, x, np.ones_like(x)], axis=1)
    w = 1.0 / (2.0 * var)
    F = (S * w[:, None]).T @ S
    F[0, 0] -= float(np.sum(w * var / 2.0))
    F[1, 1] -= float(np.sum(w * var / 2.0))
    try:
        np.linalg.cholesky(F)
    except np.linalg.LinAlgError:
        return np.diag([math.inf, math.inf])
    return np.asarray(np.linalg.inv(F)[:2, :2], dtype=np.float64)


def designation_floor(
    image_dn: ArrayLike,
    model: CameraModel,
    range_map: ArrayLike,
    pixel: ArrayLike,
    later_model: CameraModel,
    *,
    half_px: int,
    gain_e_per_dn: float,
    read_noise_dn: float,
    step_px: float = 0.25,
) -> DesignationFloor:
    """The :func:`localization_floor` of a designation's window, and what it is in a later image.

    The target is only defined by the designation image: an error ``e`` there moves it along
    the true surface (``range_map``, the designation's; ``model`` and ``later_model`` the TRUE
    models, in one frame) and is ``J e`` in the later image, with ``J`` the derivative of
    designation pixel -> surface point -> later pixel (central differences of ``step_px``).
    Seen far away at a grazing angle and at the end from close and head-on, one designation
    pixel can be 20 later pixels: a floor of 0.03 px at the designation is then 0.6 px at the
    end of the approach, for any tracker. NaN fields where the surface is not known there.
    """
    depth = np.asarray(range_map, dtype=np.float64)
    p0 = np.asarray(pixel, dtype=np.float64).reshape(2)
    cov = localization_floor(
        image_dn, p0, half_px, gain_e_per_dn=gain_e_per_dn, read_noise_dn=read_noise_dn
    )
    J = np.empty((2, 2))
    for k in range(2):
        d = np.zeros(2)
        d[k] = step_px
        ends = np.stack(
            [_surface_point(model, depth, p0 + d), _surface_point(model, depth, p0 - d)]
        )
        px = np.asarray(later_model.project(ends), dtype=np.float64)
        J[:, k] = (px[0] - px[1]) / (2.0 * step_px)
    sigma = math.sqrt(float(np.trace(cov)))
    if not np.all(np.isfinite(J)):
        return DesignationFloor(sigma, math.nan, math.nan)
    end = math.sqrt(max(float(np.trace(J @ cov @ J.T)), 0.0))
    return DesignationFloor(sigma, end, float(np.linalg.svd(J, compute_uv=False)[0]))
