"""Benchmark (diagnostic): how much of a traverse's final error belongs to its designated pixel.

The tracking benchmark reads one answer per traverse at the last mast image ("under 1 px on k of
11"), and that answer follows the template chain of one designated pixel. This re-runs our tracker
on the same images (same traverse, same noise draw) with the designation moved by ``--offset``
px (2 by default) in 8 directions: templates that share most of their pixels with the target's
(11 of 13 columns or rows at 2 px). Each run is measured at the last mast image against the true
point of its own designated pixel, found as the simulator finds the target's: the pixel's ray cast
on the simulated field (:class:`rovertrack.sim.scene.Scene`), projected through the true camera
model, visible when nothing lies between (the designated pixel itself reproduces the traverse's
recorded truth, the "truth check" column).

What the nine answers share (the median of their error vectors) is the traverse's: its field, its
poses, its noise. Their spread around it is what the choice of one pixel adds to a figure read off
one answer: the error of a designated pixel two pixels away is as likely as the target's own. One
designation pixel becomes 7-20 pixels of the last image (the tracking benchmark's stretch), so a
template chain that lands 0.05-0.1 designation px off (a millimetre or two on the rock, 9 m away)
is 1-2 px off at the end, and which way depends on the texture and relief under each template.

Usage::

    .venv/bin/python bench/bench_nearby_designations.py [--offset 2] [--jobs 2] \\
        [--group benchmark|later] [--set KEY=VALUE ...] [--output docs/benchmarks.md]

``--group later`` runs the 18 later tuning traverses instead (``_traverses.LATER`` and ``MORE``,
seeds 11-25 and the moving sun; its own section of the docs).

``--set`` changes a tracker parameter (rovertrack.tracking.params.TrackerParams, a YAML value)
for every run: a what-if read on 99 runs rather than on 11.

Mast stream only (the body cameras start from the last mast answer). ~1.5 min on 2 cores (~2.5
with ``--group later``).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402
import numpy as np  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "nearby_designations"
TITLE = "Tracking from designations a few pixels away (diagnostic)"
COMMAND = ".venv/bin/python bench/bench_nearby_designations.py"
#: The traverses of each group, what the table calls them, and the docs section they go to.
GROUPS: dict[str, tuple[list[str], str, str]] = {
    "benchmark": (list(_traverses.SEEDS), "the demo + 10 seeds", SECTION),
    "later": (
        [*_traverses.LATER, *_traverses.MORE],
        "the 18 later tuning traverses (seeds 11-25, the moving sun on seeds 1-3)",
        f"{SECTION}_later",
    ),
}
DIRECTIONS = 8
#: An answer farther than this from the truth (or none while visible) is a failure.
FAILURE_PX = 5.0


def _hit(scene: Any, m0: Any, pixel0: np.ndarray) -> np.ndarray | None:
    """The true surface point under ``pixel0`` of the designation image (true model ``m0``,
    world frame): its ray cast on the simulated field; None when it hits nothing."""
    o, d = m0.unproject(np.asarray(pixel0, dtype=np.float64)[None])
    rng, _, _ = scene.renderer.cast(o, d)
    if not np.isfinite(rng[0]):
        return None
    return np.asarray(o[0] + rng[0] * d[0] / np.linalg.norm(d[0]), dtype=np.float64)


def _seen(scene: Any, X: np.ndarray | None, m: Any) -> tuple[np.ndarray, bool]:
    """Where ``X`` is seen by the true model ``m`` and whether it is visible there (inside the
    image, nothing between: as sim.scene.target_truth decides for the target)."""
    if X is None:
        return np.full(2, np.nan), False
    px = np.asarray(m.project(X[None]), dtype=np.float64)[0]
    w, h = m.image_size
    inside = bool(np.all(np.isfinite(px)) and -0.5 <= px[0] <= w - 0.5 and -0.5 <= px[1] <= h - 0.5)
    centre = np.asarray(m.unproject(np.array([[w / 2, h / 2]]))[0][0])
    return px, inside and bool(scene.renderer.visible(X[None], centre, tol_m=0.01)[0])


def _simulate(name: str) -> str:
    return str(_traverses.ensure(name))


def _job(args: tuple[str, float, Any]) -> dict[str, Any]:
    import dataclasses

    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.sim.scene import Scene
    from rovertrack.tracking.run import track_traverse

    name, offset, params = args
    scene = Scene(_traverses.config(name))
    runs: list[dict[str, Any]] = []
    with open_traverse(_traverses.ensure(name)) as tr:
        des = tr.designation
        assert des is not None, f"{name}: a simulated traverse has a designation"
        last = max(
            (c for c in tr.captures if c.camera == des.camera and c.frame > des.frame),
            key=lambda c: c.frame,
        )
        m0 = tr.camera_model(tr.capture(des.frame, des.camera), "world", "true")
        stream = [(c.frame, c.camera) for c in tr.captures if c.camera == des.camera]
        models = {k: tr.camera_model(tr.capture(*k), "world", "true") for k in stream}
        angles = 2 * math.pi * np.arange(DIRECTIONS) / DIRECTIONS
        shifts = [np.zeros(2)] + [offset * np.array([math.cos(a), math.sin(a)]) for a in angles]
        for shift in shifts:
            pixel0 = np.asarray(des.pixel, dtype=np.float64) + shift
            X = _hit(scene, m0, pixel0)
            tr.designation = dataclasses.replace(des, pixel=pixel0)
            try:
                res = track_traverse(tr, params=params, camera_streams=[des.camera])
            finally:
                tr.designation = des
            flagged = unflagged = 0
            for r in res:
                if r.frame <= des.frame:
                    continue
                truth, seen = _seen(scene, X, models[(r.frame, r.camera)])
                err = float(np.linalg.norm(np.asarray(r.pixel, dtype=np.float64) - truth))
                if seen and not err <= FAILURE_PX:  # NaN: no answer while visible
                    flagged += r.status != "tracked"
                    unflagged += r.status == "tracked"
            answer = next(r for r in res if (r.frame, r.camera) == (last.frame, last.camera))
            truth, seen = _seen(scene, X, models[(last.frame, last.camera)])
            error = np.asarray(answer.pixel, dtype=np.float64) - truth
            runs.append(
                {
                    "shift": shift,
                    "truth": truth,
                    "error": error if seen else np.full(2, np.nan),
                    "status": answer.status,
                    "flagged": flagged,
                    "unflagged": unflagged,
                }
            )
        # The designated pixel's own ray cast against the truth the traverse recorded.
        recorded = np.asarray(last.target_pixel_true, dtype=np.float64)
        check = float(np.linalg.norm(runs[0]["truth"] - recorded))
    return {"traverse": name, "runs": runs, "truth_check_px": check}


def _fmt(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


def table(
    jobs: list[dict[str, Any]],
    offset: float,
    seconds: float,
    changes: list[str] | None = None,
    group: str = "benchmark",
) -> str:
    what = "rovertrack" + (f" ({', '.join(changes)})" if changes else "")
    lines = [
        f"{what} on {GROUPS[group][1]} (the tracking benchmark's traverses and noise), "
        f"each run from the designated pixel and from {DIRECTIONS} pixels {offset:g} px away "
        f"from it (every {360 // DIRECTIONS} deg). Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores. Total "
        f"{seconds:.0f} s.",
        "",
        "Per traverse: the last mast image's error (px) from the target's own designation and, "
        "sorted, from the designations around it, each against the true point of its own pixel "
        "(-: lost, or the point not visible); on how many of the nine it is under 1 px; what the "
        "nine share (the length of the median of their error vectors: itself uncertain by about "
        "a third of the spread, from nine runs) and their spread about it (rms distance). Truth "
        "check: the designated pixel's ray cast on the simulated field against the traverse's "
        "recorded truth (px). Failures: mast images (all of them, not only the last) where an "
        f"answer is over {FAILURE_PX:g} px from its point's truth or missing while the point is "
        "visible, over the nine runs: flagged (fallback or lost) / unflagged (reported tracked).",
        "",
        "| traverse | target (px) | around it, sorted (px) | under 1 px | shared (px) | "
        "spread (px) | failures: flagged / unflagged | truth check (px) |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    norms_all: list[float] = []
    spreads: list[float] = []
    n_unflagged = runs_unflagged = 0
    for j in jobs:
        errs = np.array([r["error"] for r in j["runs"]])
        norms = np.hypot(errs[:, 0], errs[:, 1])
        ok = np.all(np.isfinite(errs), axis=1)
        shared = np.median(errs[ok], axis=0) if ok.any() else np.full(2, np.nan)
        spread = (
            float(np.sqrt(np.mean(np.sum((errs[ok] - shared) ** 2, axis=1))))
            if ok.any()
            else math.nan
        )
        around = sorted(norms[1:], key=lambda x: x if math.isfinite(x) else math.inf)
        under = int(np.sum(norms[ok] < 1.0))
        flagged = sum(int(r["flagged"]) for r in j["runs"])
        unflagged = sum(int(r["unflagged"]) for r in j["runs"])
        n_unflagged += unflagged
        runs_unflagged += sum(1 for r in j["runs"] if r["unflagged"])
        norms_all += [float(x) for x in norms]
        spreads.append(spread)
        lines.append(
            f"| {j['traverse']} | {_fmt(float(norms[0]))} | {', '.join(_fmt(x) for x in around)} "
            f"| {under} of {len(norms)} | {_fmt(float(np.hypot(*shared)))} | {_fmt(spread)} | "
            f"{flagged} / {unflagged} | {j['truth_check_px']:.0e} |"
        )
    finite = [x for x in norms_all if math.isfinite(x)]
    med = statistics.median([x if math.isfinite(x) else math.inf for x in norms_all])
    lines += [
        "",
        f"All {len(jobs)} x {DIRECTIONS + 1} runs: last mast image median {_fmt(med)} px, under "
        f"1 px on {sum(1 for x in finite if x < 1.0)} of {len(norms_all)}; spread about what a "
        f"traverse's runs share: median {_fmt(statistics.median(spreads))} px over the "
        f"traverses; unflagged failures: {n_unflagged} images, in {runs_unflagged} of "
        f"{len(norms_all)} runs.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--offset", type=float, default=2.0, help="px from the designated pixel")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--group", choices=sorted(GROUPS), default="benchmark")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="changes")
    ap.add_argument("--output", type=Path, default=None, help="docs/benchmarks.md to update")
    a = ap.parse_args(argv)
    if not a.offset > 0:
        ap.error(f"--offset: expected a number of pixels > 0, got {a.offset}")
    from rovertrack.errors import ConfigError
    from rovertrack.tracking.params import load_params

    try:
        params = load_params(overrides=a.changes)
    except ConfigError as err:
        ap.error(str(err))
    names, _, section = GROUPS[a.group]
    with ProcessPoolExecutor(a.jobs) as pool:  # simulate what is missing, before timing
        for path in iterate(pool.map(_simulate, names), "simulate", "traverse", total=len(names)):
            print(f"traverse {path}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs, max_tasks_per_child=1) as pool:
        work = pool.map(_job, [(n, a.offset, params) for n in names])
        jobs = list(iterate(work, "bench_nearby_designations", "traverse", total=len(names)))
    body = table(jobs, a.offset, time.perf_counter() - t0, a.changes, a.group)
    title, command = TITLE, COMMAND
    if a.group != "benchmark":
        title, command = f"{TITLE}: later tuning traverses", f"{COMMAND} --group {a.group}"
    _sections.publish(body, a.output, section, title=title, command=command)
    return 0


if __name__ == "__main__":
    sys.exit(main())
