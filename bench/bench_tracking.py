"""Benchmark: every tracking method on the same simulated traverses, against ground truth.

Traverses (bench/_traverses.py, simulated once into out/bench/traverses/): the demo and ten more
seeds with the default drift, and the issue's robustness scenarios (target occluded at one stop,
sun moving 20 deg between stops, 1 m steps, doubled drift); then, for our tracker and its
ablations only, the later tuning traverses (``_traverses.LATER``: six more seeds, the moving
sun on three of them; once called "held out", several defaults were since chosen on them);
and, for our tracker alone, nine more seeds (``_traverses.MORE``). All of these are tuning
traverses (docs/test-families.md); bench/bench_test_family.py measures a test family. Every
method is run by :func:`rovertrack.tracking.run.track_traverse` with the same predictions;
jobs (traverse x method) run in parallel processes, one core each. Errors are against the true
target pixel (:mod:`rovertrack.evaluation.metrics`); a failure is an image whose answer is > 5 px
off (or missing) while the target is visible; "unflagged" failures are those the method called
tracked.

Usage::

    .venv/bin/python bench/bench_tracking.py [--methods a,b] [--jobs 2] [--no-later] \\
        [--no-more] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "tracking"
#: Ablations of our tracker: a name for the table -> parameters changed from the defaults.
VARIANTS: dict[str, dict[str, Any]] = {
    "rovertrack-forward-fine": {"lk_fine_symmetric": False},
    "rovertrack-no-relief": {"lk_relief": False},
    "rovertrack-no-fine": {"lk_fine_half_px": 0, "lk_relief": False},
}
DEFAULT_METHODS = (
    "rovertrack",
    *VARIANTS,
    "ncc_magnify",
    "csrt",
    "kcf",
    "mosse",
    "medianflow",
    "ecc_affine",
)


def _job(args: tuple[str, str]) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.evaluation.metrics import image_errors, summarize
    from rovertrack.tracking.params import TrackerParams
    from rovertrack.tracking.run import track_traverse

    name, method = args
    path = _traverses.ensure(name)
    t0 = time.perf_counter()
    with open_traverse(path) as tr:
        if method in VARIANTS:
            params = TrackerParams().updated(VARIANTS[method], "bench")
            results = track_traverse(tr, method="rovertrack", params=params)
        else:
            results = track_traverse(tr, method=method)
        rows = image_errors(tr, results)
        final = _final_surface(tr, rows, results) if method == "rovertrack" else None
    return {
        "traverse": name,
        "method": method,
        "rows": rows,
        "summary": summarize(rows),
        "seconds": time.perf_counter() - t0,
        "relief_ms": [r.timings_ms["relief"] for r in results if "relief" in r.timings_ms],
        "correction": [
            (
                r.timings_ms["relief_correction"],
                next(n for n in r.reasons if "relief_" in n and "corrected" in n),
            )
            for r in results
            if "relief_correction" in r.timings_ms
        ],
        "rerun": [
            (
                r.timings_ms.get("relief_rerun", math.nan),
                next(n for n in r.reasons if n.startswith("relief_rerun")),
            )
            for r in results
            if any(n.startswith("relief_rerun") for n in r.reasons)
        ],
        "update_ms": [row["time_ms"] for row in rows if math.isfinite(row["time_ms"])],
        "final_surface": final,
    }


def _final_surface(tr: Any, rows: list[dict[str, Any]], results: Any) -> dict[str, float] | None:
    """The last mast image of the approach: error (px), range (m), where the answer lands on
    the true surface (mm from the target), how obliquely the target is seen there and at the
    designation (|cos| of view ray and normal), and the designation's own floor: how precisely
    its fine template can be found again at all (the Cramer-Rao bound, the sensor's noise),
    carried through the true surface into the last image."""
    import numpy as np

    from rovertrack.evaluation.metrics import designation_floor, surface_offset
    from rovertrack.tracking.params import TrackerParams

    pixels = {(r.frame, r.camera): r.pixel for r in results}

    mast = sorted(
        (r for r in rows if r["camera"] == "mast_left" and r["stage"] in ("approach", "handoff")),
        key=lambda r: r["frame"],
    )
    if not mast:
        return None
    out: dict[str, float] = {"error_px": mast[-1]["error_px"]}
    seen: dict[str, Any] = {}
    for key, row in (("first", mast[0]), ("final", mast[-1])):
        cap = tr.capture(row["frame"], row["camera"])
        depth = tr.depth(cap)
        if depth is None:
            return None
        model = tr.camera_model(cap, "world", which="true")
        seen[key] = (cap, model, depth)
        got = surface_offset(model, depth, pixels[row["frame"], row["camera"]], tr.target_world)
        out[f"{key}_cos"] = got.incidence_cos
        if key == "final":
            out["offset_mm"] = 1e3 * got.offset_m
            centre = np.array([[(model.width - 1) / 2, (model.height - 1) / 2]])
            out["range_m"] = float(np.linalg.norm(tr.target_world - model.unproject(centre)[0][0]))
    render = tr.manifest.get("provenance", {}).get("parameters", {}).get("render", {})
    cap0, model0, depth0 = seen["first"]
    if cap0.target_pixel_true is not None and "gain_e_per_dn" in render:
        floor = designation_floor(
            tr.image(cap0, normalize=False),
            model0,
            depth0,
            cap0.target_pixel_true,
            seen["final"][1],
            half_px=TrackerParams().lk_fine_half_px,
            gain_e_per_dn=float(render["gain_e_per_dn"]),
            read_noise_dn=float(render["read_noise_dn"]),
        )
        out |= {"floor_px": floor.end_sigma_px, "stretch": floor.end_px_per_px}
    return out


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pooled(jobs: list[dict[str, Any]]) -> dict[str, Any]:
    from rovertrack.evaluation.metrics import summarize

    rows = [r for j in jobs for r in j["rows"]]
    s = summarize(rows)
    finals = [j["summary"]["final_mast_error_px"] for j in jobs]
    s["final_median"] = statistics.median([f for f in finals if math.isfinite(f)] or [math.nan])
    s["final_max"] = max([f for f in finals if math.isfinite(f)] or [math.nan])
    s["final_under_1"] = sum(1 for f in finals if f < 1.0)
    s["final_n"] = len(finals)
    return s


def _accuracy_cells(s: dict[str, Any]) -> list[str]:
    """answered, mast median, mast p95, final (median / max and count under 1 px), body median."""
    answered = 1.0 - s["status"]["lost"] / max(s["images"], 1)
    return [
        f"{100 * answered:.0f} %",
        _fmt(s["mast"]["median"]),
        _fmt(s["mast"]["p95"]),
        f"{_fmt(s['final_median'])} / {_fmt(s['final_max'])} "
        f"({s['final_under_1']}/{s['final_n']} < 1)",
        _fmt(s["body"]["median"]),
    ]


def _group_table(
    title: str, jobs: list[dict[str, Any]], names: list[str], methods: list[str]
) -> list[str]:
    """The lines of a group of traverses' table (later, more seeds): one row per method."""
    lines = [
        "",
        title,
        "",
        "| method | answered | mast median | mast p95 | final median / max | body median | "
        "failures (> 5 px) | flagged | unflagged | lost |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in methods:
        sel = [j for j in jobs if j["method"] == m and j["traverse"] in names]
        if not sel:
            continue
        s = _pooled(sel)
        cells = [m, *_accuracy_cells(s), str(s["failures"]), str(s["flagged"])]
        cells += [str(s["unflagged"]), str(s["status"]["lost"])]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def table(jobs: list[dict[str, Any]], methods: list[str], seconds: float) -> str:
    lines = [
        f"All methods on the same traverses, one run. Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared; one "
        f"process per job, one thread each), Python {platform.python_version()}. Total "
        f"{seconds:.0f} s.",
        "",
        f"**Demo + 10 seeds, default drift** ({len(_traverses.SEEDS)} traverses, 1024x1024). "
        "Errors in px against the true target pixel; mast = every mast image after the "
        "designation; final = the last mast image of the approach (median / worst over the "
        "traverses, and on how many it is under 1 px); body = hazard cameras from the handoff "
        "on. Errors are over the images a "
        "method answered (tracked or fallback); answered = the share of images not lost (a "
        "method lost early has few, easy answers: read its errors with that column).",
        "",
        "| method | answered | mast median | mast p95 | final median / max | body median | "
        "body p95 | failures (> 5 px) | flagged | unflagged | time per update (ms) | "
        "3D check (ms) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in methods:
        sel = [j for j in jobs if j["method"] == m and j["traverse"] in _traverses.SEEDS]
        if not sel:
            continue
        s = _pooled(sel)
        cells = [m, *_accuracy_cells(s), _fmt(s["body"]["p95"]), str(s["failures"])]
        cells += [str(s["flagged"]), str(s["unflagged"])]
        cells += [_fmt(s["time_ms"], 1), _fmt(s["check_ms"], 0)]
        lines.append("| " + " | ".join(cells) + " |")
    held = [n for n in _traverses.LATER if any(j["traverse"] == n for j in jobs)]
    if held:
        title = (
            f"**Later tuning traverses** ({len(held)}: {', '.join(held)}; the sun ones move it "
            "20 deg between stops; once called held out, several defaults were since chosen "
            "on them), our tracker and its ablations."
        )
        lines += _group_table(title, jobs, held, methods)
    more = [n for n in _traverses.MORE if any(j["traverse"] == n for j in jobs)]
    if more and "rovertrack" in methods:
        title = (
            f"**More seeds** ({len(more)} tuning traverses: {', '.join(more)}; seed22 showed the "
            "relief correction's former 3 px cap refusing a right 4.6 px move (its cap is 10 mm "
            "on the rock since), seed17 and seed25 informed the retry rules), our tracker."
        )
        lines += _group_table(title, jobs, more, ["rovertrack"])
    groups = [("demo + 10 seeds", list(_traverses.SEEDS)), ("later", held), ("more", more)]
    summaries = {j["traverse"]: j["summary"] for j in jobs if j["method"] == "rovertrack"}
    rows = [(g, [n for n in ns if n in summaries]) for g, ns in groups]
    rows = [(g, ns) for g, ns in rows if ns]
    for what, title, value in (
        ("last mast image", "last mast image", lambda s: s["final_mast_error_px"]),
        ("body median", "body cameras' median error", lambda s: s["body"]["median"]),
    ):
        if not rows:
            break
        per = {n: float(value(summaries[n])) for _, ns in rows for n in ns}
        total = sum(len(ns) for _, ns in rows)
        under = sum(1 for v in per.values() if v < 1.0)
        lines += [
            "",
            f"rovertrack's {title} per traverse (px; -: no answer): under 1 px on {under} of "
            f"{total}.",
            "",
            f"| traverses | {what} (px) | under 1 px |",
            "|---|---|---:|",
        ]
        for g, ns in rows:
            listed = ", ".join(f"{n} {_fmt(per[n])}" for n in ns)
            k = sum(1 for n in ns if per[n] < 1.0)
            lines.append(f"| {g} | {listed} | {k} of {len(ns)} |")
    lines += [
        "",
        "**Robustness scenarios** (demo seed): per scenario and method, mast median / p95 error "
        "(px), failures flagged / unflagged, and for the occlusion whether the occluded image was "
        "reported lost or fallback and the next image tracked again.",
        "",
        "| scenario | method | answered | mast median | mast p95 | body median | flagged | "
        "unflagged | occluded images reported | re-acquired after |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name in _traverses.ROBUSTNESS:
        for m in methods:
            sel = [j for j in jobs if j["method"] == m and j["traverse"] == name]
            if not sel:
                continue
            s, rows = sel[0]["summary"], sel[0]["rows"]
            occ = f"{s['lost_when_occluded']}/{s['occluded']}" if s["occluded"] else "-"
            reacq = "-"
            if s["occluded"]:
                mast = sorted(
                    (r for r in rows if r["camera"] == "mast_left"), key=lambda r: r["frame"]
                )
                idx = [i for i, r in enumerate(mast) if not r["visible"]]
                after = mast[idx[-1] + 1] if idx and idx[-1] + 1 < len(mast) else None
                ok = after is not None and after["status"] == "tracked" and after["error_px"] < 5
                reacq = "yes" if ok else "no"
            answered = 1.0 - s["status"]["lost"] / max(s["images"], 1)
            lines.append(
                f"| {name} | {m} | {100 * answered:.0f} % | {_fmt(s['mast']['median'])} | "
                f"{_fmt(s['mast']['p95'])} | "
                f"{_fmt(s['body']['median'])} | {s['flagged']} | {s['unflagged']} | {occ} | "
                f"{reacq} |"
            )
    ours = [j for j in jobs if j["method"] == "rovertrack" and j["traverse"] in _traverses.SEEDS]
    relief = [x for j in ours for x in j["relief_ms"]]
    updates = [x for j in ours for x in j["update_ms"]]
    if relief and updates:
        lines += [
            "",
            f"rovertrack's time per update: median {statistics.median(updates):.1f} ms, mean "
            f"{statistics.fmean(updates):.1f} ms; the relief under a new fine template (at the "
            f"designation and at each re-anchor, {len(relief)} of {len(updates)} updates) takes "
            f"{statistics.median(relief):.0f} ms median of it (the centre's stereo match and the "
            "per-pixel disparities; the pair's rectification is the runner's, which the 3D "
            "check of the same image then finds made).",
        ]
    correction = [c for j in ours for c in j["correction"]]
    if correction:
        notes = Counter(note for _, note in correction)
        said = ", ".join(f"{k} {notes[k]}" for k in sorted(notes))
        lines += [
            "",
            f"The runner's relief correction near the rock (rovertrack.tracking."
            f"relief_correction; mast images closer than relief_correction_max_range_m): "
            f"{len(correction)} images ({said}; within_noise: under 0.3 px, within its own "
            f"scatter), {statistics.median(c for c, _ in correction):.0f} ms "
            "median each (SGBM dense stereo around the answer, the links' offsets), its own "
            "stage after the update: not in the time per update.",
        ]
    rerun = [c for j in ours for c in j["rerun"]]
    if rerun:
        notes = Counter(note for _, note in rerun)
        said = ", ".join(f"{k} {notes[k]}" for k in sorted(notes))
        done = [ms for ms, note in rerun if math.isfinite(ms)]
        took = f", {statistics.median(done):.0f} ms median each" if done else ""
        lines += [
            "",
            "The runner's rerun with the relief measured near the rock (rovertrack.tracking."
            "near_relief; at the first mast image within relief_rerun_range_m, tracked and "
            f"verified): {len(rerun)} of {len(ours)} traverses ({said}){took} (SGBM dense "
            "stereo around the answer, the earlier images read and tracked again), its own "
            "stage: not in the time per update.",
        ]
    surf = [j for j in ours if j.get("final_surface")]
    if surf:
        lines += [
            "",
            "**Where rovertrack's last mast answer lands on the surface** (demo + 10 seeds; "
            "from the simulator's true range maps, rovertrack.evaluation.metrics."
            "surface_offset): its error, the range, the distance on the true surface from the "
            "target to the point seen at the answer, and how obliquely the target's surface is "
            "seen (|cos| of view ray and normal) at the designation and at the end. An offset "
            "d on a surface seen at incidence cos from range r is about f d cos / r px: the "
            "same few millimetres picked up far away at a grazing view grow in pixels as the "
            "camera comes close and looks at the surface head-on. Stretch: how many last-image "
            "pixels one designation pixel is (through the true surface); floor: the "
            "designation's own limit carried there (rovertrack.evaluation.metrics."
            "designation_floor: the Cramer-Rao bound, 1 sigma, of finding the 13x13 fine "
            "template again under the sensor's shot and read noise, with gain and bias "
            "unknown, times that stretch; no tracker does better on average, whatever it "
            "does in between).",
            "",
            "| traverse | final error (px) | range (m) | surface offset (mm) | "
            "incidence at designation | incidence at end | stretch (px per px) | "
            "floor at end (px) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for j in surf:
            f = j["final_surface"]
            lines.append(
                f"| {j['traverse']} | {_fmt(f['error_px'])} | {_fmt(f['range_m'])} | "
                f"{_fmt(f['offset_mm'])} | {_fmt(f['first_cos'])} | {_fmt(f['final_cos'])} | "
                f"{_fmt(f.get('stretch', math.nan), 1)} | {_fmt(f.get('floor_px', math.nan))} |"
            )
    lines += [
        "",
        "Targets (issue 5): mast per-image median < 0.3 px (published: < 1 px frame to frame), "
        "final < 1 px (published: several px), body < 1 px; no unflagged failure; our tracker "
        "under 5 ms per update on one core, faster than CSRT and more accurate than every "
        "baseline. Time per update is the tracker's own (pyramid, NCC, LK, the fine stage and "
        "its relief, or the baseline's update) on one core, image reading excluded, over the "
        "images a method updates on (not the designation, nor the body camera's handoff "
        "image, whose stage has its own table below); the "
        "ablations turn off one part each: the fine stage's backward match (forward-fine), "
        "the relief, the whole fine stage. The prediction (~3 ms) and the "
        "3D check (a stereo match of the answer, rectification included) are the runner's "
        "and the same for every method. "
        "Baselines' answers are not 3D-checked (they have no failure signal) but move their "
        "3D target, as on a rover, so their later predictions follow their own errors.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    parser.add_argument(
        "--traverses", default=",".join([*_traverses.SEEDS, *_traverses.ROBUSTNESS])
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--no-later",
        dest="later",
        action="store_false",
        help="skip the later tuning traverses (our tracker and its ablations only)",
    )
    parser.add_argument(
        "--no-more",
        dest="more",
        action="store_false",
        help="skip the nine more seeds (our tracker only)",
    )
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    names = [n for n in args.traverses.split(",") if n]
    for n in names:  # simulate what is missing first (each simulation uses all cores)
        _traverses.ensure(n)
    t0 = time.perf_counter()
    work = [(n, m) for n in names for m in methods]
    if args.later:
        ours = [m for m in methods if m == "rovertrack" or m in VARIANTS]
        work += [(n, m) for n in _traverses.LATER for m in ours]
        for n in _traverses.LATER:
            _traverses.ensure(n)
    if args.more and "rovertrack" in methods:
        work += [(n, "rovertrack") for n in _traverses.MORE]
        for n in _traverses.MORE:
            _traverses.ensure(n)
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        jobs = list(iterate(pool.map(_job, work), "bench_tracking", "run", total=len(work)))
    for j in jobs:
        print(
            f"{j['traverse']:<12} {j['method']:<12} {j['summary']['mast']} {j['seconds']:.1f} s",
            file=sys.stderr,
        )
    body = table(jobs, methods, time.perf_counter() - t0)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Tracking",
        command=".venv/bin/python bench/bench_tracking.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
