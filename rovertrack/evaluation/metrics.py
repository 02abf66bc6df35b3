"""Tracking accuracy against ground truth: per-image errors and their summary.

Reads a traverse's truth (``Capture.target_pixel_true`` and ``target_visibility``) and a list of
tracking results (anything with ``frame``, ``camera``, ``status``, ``reason``, ``pixel`` and
``timings_ms``, e.g. :class:`rovertrack.tracking.result.TrackResult`); never re-runs tracking.

A **failure** is an image where the target is visible and the answer is more than
``failure_px`` from the truth, or missing. It is **flagged** when the result says so (status
``fallback`` or ``lost``) and **unflagged** (silent) when the result claims ``tracked``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from rovertrack.tracking.result import TRACK_STATUSES

__all__ = ["FAILURE_PX", "image_errors", "summarize"]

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
    """The tracker's own time for an image: the total less the prediction and the 3D check
    (which the runner adds; they are the same for every method)."""
    total = float(timings.get("total", math.nan))
    extra = sum(float(timings.get(k, 0.0)) for k in ("predict", "check_3d"))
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
