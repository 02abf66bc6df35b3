"""Benchmark: what the fine stage would reach if it knew the relief under its template.

A diagnostic, not a method: the tracker is run on the benchmark traverses (the demo and ten
more seeds, default drift; bench/_traverses.py) with the relief under the fine template taken
from the simulator's range maps (metres along each pixel's ray, the traverse's ``depth``
files) instead of the stereo pair, in four forms:

* ``stereo``: the shipped tracker (the relief from the stereo pair:
  :func:`rovertrack.tracking.relief.patch_points`, a quadratic disparity surface), without
  the runner's relief correction at the last images (``relief_correction_max_range_m=0``:
  every run here is the template chain alone, which the correction tables model);
* ``range map``: every template pixel's own range;
* ``range map, quadratic``: the range map reduced as the stereo relief is (a quadratic in
  disparity over the template, fitted robustly; pixels farther than 1 px of disparity from it
  left out);
* ``quadratic + centre's range``: the same, but the template's centre (the target) keeps its
  own range.

The points are put into the estimated world frame as the stereo ones are (the capture's true
pose undone, its estimated pose applied), so only the relief differs. Everything else (the
prediction, the 3D check, the re-anchor rules) is the shipped tracker's. Each form is run with
the fine template's default half size (6 px) and a larger one (9 px).

Two more tables: the shipped tracker's last mast image with each link's parallax of its
anchor's own relief undone (a first-order model, not built: :func:`_corrected_final`), that
relief known exactly or measured at the end as a tracker could (:func:`_corrected_at_end`);
and the relief the quadratic misses beyond 4 m, true and as the stereo pair measures it.

Usage::

    .venv/bin/python bench/bench_relief.py [--jobs 2] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402
import numpy as np  # noqa: E402

SECTION = "relief"
#: The relief sources (see the module docstring).
SOURCES = ("stereo", "range_map", "range_map_quadratic", "quadratic_centre_range")
LABELS = {
    "stereo": "stereo (shipped, uncorrected)",
    "range_map": "range map",
    "range_map_quadratic": "range map, quadratic",
    "quadratic_centre_range": "quadratic + centre's range",
}
HALF_SIZES = (6, 9)
# Disparity units for the quadratic (focal px x baseline m of the simulated mast pair; only
# the outlier bound depends on it) and that bound, px, as the stereo relief's.
_FB_PX_M = 247.0
_OUTLIER_PX = 1.0
# At the end, points this far (range) from an anchor's quadratic are another surface.
_OTHER_SURFACE_M = 0.05


def _ranges_at(ranges: Any, px: Any) -> Any:
    """A range map at pixels ``px`` (N, 2), bilinear; NaN off the map."""
    import cv2

    px = np.asarray(px, dtype=np.float32).reshape(1, -1, 2)
    got = cv2.remap(
        np.asarray(ranges, dtype=np.float32), px, None, cv2.INTER_LINEAR,
        borderValue=float("nan"),
    )  # fmt: skip
    return np.asarray(got, dtype=np.float64).ravel()


def _range_points(view: Any, pixels: Any, source: str) -> Any:
    """World points (estimated frame) under ``pixels`` from the capture's range map."""

    from rovertrack.geometry import apply, invert

    tr, cap = view.tr, view.cap
    ranges = tr.depth(cap)
    if ranges is None:
        return None
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    model = tr.camera_model(cap, "world", which="true")
    r = _ranges_at(ranges, px)
    if not np.all(np.isfinite(r)):
        return None
    drop = np.zeros(len(px), dtype=bool)
    if source != "range_map":
        q = (px - px[-1]) / 8.0
        Q = np.column_stack([np.ones(len(q)), q, q**2, q[:, 0] * q[:, 1]])
        disparity = _FB_PX_M / r
        keep = np.ones(len(px), dtype=bool)
        for _ in range(3):
            coef, *_ = np.linalg.lstsq(Q[keep], disparity[keep], rcond=None)
            keep = np.abs(disparity - Q @ coef) < _OUTLIER_PX
        centre = r[-1]
        r = _FB_PX_M / (Q @ coef)
        if source == "quadratic_centre_range":
            r[-1] = centre
        drop = ~keep
        drop[-1] = False
    o, d = model.unproject(px)
    points_true = np.asarray(o) + r[:, None] * np.asarray(d)
    T = cap.T_world_from_rover_est @ invert(cap.T_world_from_rover_true)
    out = np.asarray(apply(T, points_true), dtype=np.float64)
    out[drop] = np.nan
    view.io_ms = 0.0
    return out


def _use(source: str) -> None:
    """Make the runner's views give ``source``'s relief (in this worker process only)."""
    from rovertrack.tracking import run_state, view

    if source == "stereo":
        return

    class RangeMapView(view.StereoView):
        def surface(self, pixels: Any) -> Any:
            return _range_points(self, pixels, source)

    run_state.StereoView = RangeMapView  # type: ignore[misc]


def _job(args: tuple[str, str, int]) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.evaluation.metrics import image_errors, summarize
    from rovertrack.tracking import TrackerParams, track_traverse

    name, source, half = args
    _use(source)
    # The chain alone: the runner's relief correction (which this benchmark models) off.
    over = {"lk_fine_half_px": half, "relief_correction_max_range_m": 0.0}
    params = TrackerParams().updated(over, "bench_relief")
    with open_traverse(_traverses.ensure(name)) as tr:
        results = [r for r in track_traverse(tr, params=params) if r.reason != "designated"]
        rows = image_errors(tr, results)
        stereo = source == "stereo"
        corrected = _corrected_final(tr, results, half) if stereo else math.nan
        at_end = _corrected_at_end(tr, results, half) if stereo else []
    s = summarize(rows)
    return {
        "name": name,
        "source": source,
        "half": half,
        "rows": rows,
        "final": s,
        "corrected": corrected,
        "at_end": at_end,
    }


def _centre_relief(tr: Any, cap: Any, pixel: Any, half: int) -> Any:
    """The anchor's own relief from the range map: (the centre's range less that of the
    quadratic fitted over the template, m; its ray's direction; its point; the normal of the
    plane through the template's points), world frame of the true poses."""

    model = tr.camera_model(cap, "world", which="true")
    offs = np.arange(-half, half + 1.0)
    du, dv = np.meshgrid(offs, offs)
    grid = np.stack([du.ravel(), dv.ravel()], -1)
    px = np.vstack([pixel + grid, pixel])
    r = _ranges_at(tr.depth(cap), px)
    if not np.all(np.isfinite(r)):
        return None
    o, d = model.unproject(px)
    d = np.asarray(d) / np.linalg.norm(d, axis=1, keepdims=True)
    P = np.asarray(o) + r[:, None] * d
    q = grid / 8.0
    Q = np.column_stack([np.ones(len(q)), q, q**2, q[:, 0] * q[:, 1]])
    disparity = _FB_PX_M / r[:-1]
    keep = np.ones(len(q), dtype=bool)
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(Q[keep], disparity[keep], rcond=None)
        keep = np.abs(disparity - Q @ coef) < _OUTLIER_PX
    pts = P[:-1][keep]
    normal = np.linalg.svd(pts - pts.mean(axis=0))[2][-1]
    return float(r[-1] - _FB_PX_M / coef[0]), d[-1], P[-1], normal


def _anchors(tr: Any, results: list[Any]) -> tuple[list[tuple[int, Any]], Any] | None:
    """The anchors of the mast stream ((frame, pixel): the designation and each re-anchor
    before the last mast image of the approach) and that image's result; None when it is
    not tracked."""
    des = tr.designation
    mast = [r for r in results if r.camera == des.camera]
    approach = [r for r in mast if tr.capture(r.frame, r.camera).stage in ("approach", "handoff")]
    if not approach or approach[-1].status != "tracked":
        return None
    last = approach[-1]
    anchors = [(des.frame, np.asarray(des.pixel, dtype=np.float64))]
    anchors += [
        (r.frame, np.asarray(r.pixel))
        for r in mast
        if r.frame < last.frame and r.status == "tracked" and "reanchored" in r.reason.split("+")
    ]
    return anchors, last


def _link_offset(delta: float, ua: Any, ub: Any, n: Any) -> Any:
    """The surface offset a link leaves (see :func:`_corrected_final`); 0 near grazing."""
    if min(abs(float(n @ ua)), abs(float(n @ ub))) < 0.3:
        return np.zeros(3)
    return delta * (ub * float(n @ ua) / float(n @ ub) - ua)


def _centre_of(model: Any) -> Any:
    return np.asarray(model.unproject([(model.width - 1) / 2, (model.height - 1) / 2])[0])


def _corrected_at_end(
    tr: Any, results: list[Any], half: int, sigma_px: float = 0.15, draws: int = 5
) -> list[float]:
    """As :func:`_corrected_final`, but each anchor's relief measured at the end, as a
    tracker could: from the last mast image's points within 60 px of its answer (the range
    map with the stereo pair's per-pixel scatter added, ``sigma_px`` of disparity, in the
    estimated world frame), seen from each anchor's estimated camera: the points within its
    template's footprint (+-``half`` of its pixels around the ray to the answer's point), a
    quadratic in disparity fitted to them, the centre's range (the points within half a
    pixel) less the quadratic's. One error per draw of the scatter."""
    got = _anchors(tr, results)
    if got is None:
        return [math.nan] * draws
    anchors, last = got
    return [_at_end_once(tr, anchors, last, half, sigma_px, seed) for seed in range(draws)]


def _at_end_once(
    tr: Any, anchors: list[tuple[int, Any]], last: Any, half: int, sigma_px: float, seed: int
) -> float:
    """One draw of :func:`_corrected_at_end`: the tracker's own model
    (:func:`rovertrack.tracking.relief_correction.link_offset_sum`) on the range map's points."""
    from rovertrack.geometry import apply, invert
    from rovertrack.tracking.relief_correction import link_offset_sum
    from rovertrack.tracking.run_near import focal_towards

    des = tr.designation
    cap = tr.capture(last.frame, des.camera)
    model = tr.camera_model(cap, "world")
    p = np.asarray(last.pixel, dtype=np.float64)
    offs = np.arange(-60.0, 61.0)
    du, dv = np.meshgrid(offs, offs)
    px = p + np.stack([du.ravel(), dv.ravel()], -1)
    r = _ranges_at(tr.depth(cap), px)
    keep = np.isfinite(r)
    px, r = px[keep], r[keep]
    rng = np.random.default_rng(seed)
    r = r + rng.normal(0.0, 1.0, len(r)) * r**2 * sigma_px / _FB_PX_M
    true_model = tr.camera_model(cap, "world", which="true")
    o, d = true_model.unproject(px)
    d = np.asarray(d) / np.linalg.norm(d, axis=1, keepdims=True)
    T = cap.T_world_from_rover_est @ invert(cap.T_world_from_rover_true)
    P = np.asarray(apply(T, np.asarray(o) + r[:, None] * d))
    X = P[np.hypot(*(px - p).T) <= 1.0].mean(axis=0)
    models = [tr.camera_model(tr.capture(f, des.camera), "world") for f, _ in anchors]
    centres = np.array([_centre_of(m) for m in models])
    focal = [focal_towards(m, X) for m in models]
    ends = np.vstack([centres[1:], _centre_of(model)[None]])
    got = link_offset_sum(
        centres, focal, ends, P, X, half_px=half, other_surface_m=_OTHER_SURFACE_M
    )
    shift = np.asarray(model.project(np.stack([X - got.offset, X])))
    return float(np.linalg.norm(p + shift[0] - shift[1] - np.asarray(cap.target_pixel_true)))


def _corrected_final(tr: Any, results: list[Any], half: int) -> float:
    """The last mast image's error (px) once each link's parallax of its anchor's own relief
    is undone, with that relief known exactly (the range maps): a first-order model.

    Link k (anchor k to the next anchor, or to the last image) lands where the point of the
    anchor's smooth surface on the centre's ray goes, ``delta`` short of the target along the
    ray ``u_k``; re-cut there, the next anchor's ray meets the (locally plane, normal ``n``)
    surface ``delta (n.u_k)/(n.u_{k+1}) u_{k+1} - delta u_k`` off. The offsets are summed
    and taken off the last answer's point on the surface. Links seen within 73 deg of
    grazing (``|n.u| < 0.3``) are left as they are (the plane and ``delta`` are ill-defined).
    """

    got = _anchors(tr, results)
    if got is None:
        return math.nan
    anchors, last = got
    des = tr.designation
    ends = [f for f, _ in anchors[1:]] + [last.frame]
    offset = np.zeros(3)
    for (fa, pa), fb in zip(anchors, ends, strict=True):
        relief = _centre_relief(tr, tr.capture(fa, des.camera), pa, half)
        if relief is None:
            continue
        delta, ua, Xa, n = relief
        mb = tr.camera_model(tr.capture(fb, des.camera), "world", which="true")
        Cb = _centre_of(mb)
        offset += _link_offset(delta, ua, (Xa - Cb) / np.linalg.norm(Xa - Cb), n)
    cap = tr.capture(last.frame, des.camera)
    model = tr.camera_model(cap, "world", which="true")
    p = np.asarray(last.pixel, dtype=np.float64)
    r = float(_ranges_at(tr.depth(cap), p[None])[0])
    o, d = model.unproject(p[None])
    X = np.asarray(o)[0] + r * np.asarray(d)[0] / np.linalg.norm(d[0])
    fixed = np.asarray(model.project((X - offset)[None]))[0]
    return float(np.linalg.norm(fixed - np.asarray(cap.target_pixel_true)))


def _residual_job(name: str) -> list[tuple[float, float, float, float]]:
    """Per mast image of ``name`` beyond 4 m: (range m, the true relief off the quadratic,
    the stereo's per-pixel disparities off theirs (px of disparity, RMS over the 13x13
    template at the true pixel), the correlation of the two)."""
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.geometry import apply, invert
    from rovertrack.tracking import TrackerParams, relief
    from rovertrack.tracking.run_state import Runner

    # The stereo relief's per-pixel disparities, before its quadratic (its last pass).
    seen: dict[str, Any] = {}
    fit = relief._fit_disparities

    def spy(*args: Any, **kw: Any) -> Any:
        seen["d"], seen["ok"] = out = fit(*args, **kw)
        return out

    relief._fit_disparities = spy
    h = TrackerParams().lk_fine_half_px
    offs = np.arange(-h, h + 1.0)
    du, dv = np.meshgrid(offs, offs)
    grid = np.stack([du.ravel(), dv.ravel()], -1)
    out = []
    with open_traverse(_traverses.ensure(name)) as tr:
        runner = Runner(tr, TrackerParams(), 0.012, False)
        for cap in (c for c in tr.captures if c.camera == "mast_left"):
            t = np.asarray(cap.target_pixel_true, dtype=np.float64)
            ranges = tr.depth(cap)
            st, _, _ = runner.stereo(cap)
            if st is None or ranges is None or not np.all(np.isfinite(t)):
                continue
            px = np.vstack([t + grid, t])
            model = tr.camera_model(cap, "rover", which="true")
            r = _ranges_at(ranges, px)
            o, d = model.unproject(px)
            z = apply(invert(st.pair.T_frame_from_rect), np.asarray(o) + r[:, None] * d)[:, 2]
            true_disp = st.pair.focal_px * st.pair.baseline_m / z
            if float(r[-1]) < 4.0 or not np.all(np.isfinite(true_disp)):
                continue
            P = relief.patch_points(
                st.pair, tr.image(cap), st.right_image, px, float(true_disp[-1]), search_px=3
            )
            if P is None:
                continue
            keep = np.isfinite(P).all(axis=1) & seen["ok"]
            q = (px - px[-1]) / 8.0
            Q = np.column_stack([np.ones(len(q)), q, q**2, q[:, 0] * q[:, 1]])
            res = []
            for disp in (true_disp, seen["d"]):
                coef, *_ = np.linalg.lstsq(Q[keep], disp[keep], rcond=None)
                res.append((disp - Q @ coef)[keep])
            c = float(np.corrcoef(res[0], res[1])[0, 1])
            out.append((float(r[-1]), float(res[0].std()), float(res[1].std()), c))
    return out


def _turn_deg(name: str) -> float:
    """Angle between the lines of sight to the target of the first and last mast image."""
    from rovertrack.datasets import open_traverse

    with open_traverse(_traverses.ensure(name)) as tr:
        assert tr.designation is not None and tr.target_world is not None
        X = np.asarray(tr.target_world, dtype=np.float64)
        caps = [c for c in tr.captures if c.camera == tr.designation.camera]
        rays = []
        for c in (caps[0], caps[-1]):
            m = tr.camera_model(c, "world", which="true")
            C = np.asarray(m.unproject([(m.width - 1) / 2, (m.height - 1) / 2])[0])
            rays.append((X - C) / np.linalg.norm(X - C))
        return float(np.degrees(np.arccos(np.clip(rays[0] @ rays[1], -1.0, 1.0))))


def _fmt(x: float, digits: int = 2) -> str:
    """A number, or "lost" for NaN (no answer) and infinity (the worst of a lost one)."""
    return f"{x:.{digits}f}" if math.isfinite(x) else "lost"


def _px(x: float) -> str:
    return f"{x:.2f} px" if math.isfinite(x) else "lost"


def bench(jobs: int) -> str:
    from rovertrack.evaluation.metrics import summarize

    names = list(_traverses.SEEDS)
    for n in names:
        _traverses.ensure(n)
    todo = [(n, s, h) for s in SOURCES for h in HALF_SIZES for n in names]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as ex:
        done = list(ex.map(_job, todo))
    wall = time.perf_counter() - t0
    lines = [
        "| relief under the fine template | fine half size | mast median | mast p95 "
        "| last mast image, median | worst | under 1 px | body median | failures | unflagged |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in SOURCES:
        for h in HALF_SIZES:
            runs = [d for d in done if d["source"] == s and d["half"] == h]
            every = summarize([r for d in runs for r in d["rows"]])
            finals = [float(d["final"]["final_mast_error_px"]) for d in runs]
            ok = sum(1 for f in finals if f < 1.0)
            worst = max((f if math.isfinite(f) else math.inf) for f in finals)
            med = statistics.median(f if math.isfinite(f) else math.inf for f in finals)
            lines.append(
                f"| {LABELS[s]} | {h} px | {_fmt(every['mast']['median'])} px "
                f"| {_fmt(every['mast']['p95'])} px | {_fmt(med)} px | {_px(worst)} "
                f"| {ok} of {len(runs)} | {_fmt(every['body']['median'])} px "
                f"| {every['failures']} | {every['unflagged']} |"
            )
    lines += [
        "",
        "Last mast image per traverse (px):",
        "",
        "| relief | half | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for s in SOURCES:
        for h in HALF_SIZES:
            by = {d["name"]: d for d in done if d["source"] == s and d["half"] == h}
            cells = [_fmt(float(by[n]["final"]["final_mast_error_px"])) for n in names]
            lines.append(f"| {LABELS[s]} | {h} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Each link's parallax of its anchor's own relief undone at the end, that relief known "
        "exactly (the range maps; a first-order model, not built: bench_relief._corrected_final), "
        "last mast image (px):",
        "",
        "| fine half size | | " + " | ".join(names) + " | under 1 px |",
        "|---|---|" + "---|" * (len(names) + 1),
    ]
    for h in HALF_SIZES:
        by = {d["name"]: d for d in done if d["source"] == "stereo" and d["half"] == h}
        rows = (
            ("as tracked", None),
            ("corrected, relief known", "corrected"),
            ("corrected, relief measured at the end", "at_end"),
        )
        for label, key in rows:
            if key == "at_end":  # the median over the draws of the scatter
                vals = [float(np.median(by[n][key])) for n in names]
                counts = [
                    sum(1 for n in names if by[n][key][k] < 1.0)
                    for k in range(len(by[names[0]][key]))
                ]
                label += f" (median of {len(counts)} draws; {min(counts)}-{max(counts)} under 1 px)"
            else:
                vals = [
                    float(by[n]["final"]["final_mast_error_px"] if key is None else by[n][key])
                    for n in names
                ]
            ok = sum(1 for v in vals if v < 1.0)
            row = " | ".join(_fmt(v) for v in vals)
            lines.append(f"| {h} px | {label} | {row} | {ok} of {len(names)} |")
    turn = [_turn_deg(n) for n in names]
    lines += [
        "",
        f"The line of sight to the target turns by {min(turn):.0f}-{max(turn):.0f} deg between "
        "the designation and the last mast image (true poses).",
    ]
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as ex:
        resid = dict(zip(names, ex.map(_residual_job, names), strict=True))
    lines += [
        "",
        "The relief the quadratic misses, beyond 4 m (13x13 template at the true pixel of every "
        "mast image; RMS off each one's own quadratic, px of disparity; medians over the images):",
        "",
        "| traverse | images | true (range map) | stereo, per pixel | correlation |",
        "|---|---|---|---|---|",
    ]
    for n in names:
        a = np.array(resid[n]).reshape(-1, 4)
        if len(a) == 0:
            continue
        lines.append(
            f"| {n} | {len(a)} | {np.median(a[:, 1]):.3f} | {np.median(a[:, 2]):.3f} "
            f"| {np.median(a[:, 3]):+.2f} |"
        )
    lines += [
        "",
        "Failures: images > 5 px off (or lost) while the target is visible; unflagged: those "
        'reported as tracked. "lost": the last mast image has no answer (flagged).',
        "",
        f"{len(todo)} runs, {jobs} at a time, {wall:.0f} s.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    body = bench(args.jobs)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="The relief under the fine template (diagnostic, the simulator's range maps)",
        command=".venv/bin/python bench/bench_relief.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
