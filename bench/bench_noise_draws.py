"""Benchmark: rovertrack on the tracking benchmark's traverses under other draws of sensor noise.

Each traverse of the demo + 10 seeds (bench/_traverses.py) is simulated again with the same
field, poses, pointing and truth and only the image noise redrawn (the simulator's
``noise_draw``; draw 0 is the benchmark's own traverse), and our tracker is run on every draw.
What one traverse's error owes to its scene (the rock's relief, how obliquely its face is seen)
stays from draw to draw; what it owes to the noise changes. A figure read off one draw per
traverse (the tracking benchmark's "final error under 1 px on k of 11") is one sample of that
spread.

``--group later`` runs the 18 later tuning traverses instead (``_traverses.LATER`` and ``MORE``:
seeds 11-25 and the moving sun; its own section). All of these are tuning traverses
(docs/test-families.md).

Usage::

    .venv/bin/python bench/bench_noise_draws.py [--group benchmark|later] [--draws 5] \\
        [--jobs 2] [--set KEY=VALUE ...] [--output docs/benchmarks.md]

``--set`` changes a tracker parameter (rovertrack.tracking.params.TrackerParams, a YAML value)
for every run, as in bench/bench_nearby_designations.py.

The first run simulates (draws - 1) x 11 traverses (~40 s each, two at a time; 18 for
``--group later``); later runs reuse them.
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
from typing import Any, NamedTuple

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "noise_draws"


class Group(NamedTuple):
    """A group of traverses the benchmark runs, and where its table goes."""

    names: list[str]
    section: str
    title: str
    which: str  # the traverses, in the table's first line
    draw0: str  # what their draw 0 is


GROUPS = {
    "benchmark": Group(
        list(_traverses.SEEDS),
        SECTION,
        "Tracking under other draws of the sensor noise",
        "the demo + 10 seeds",
        "the tracking benchmark's traverses",
    ),
    "later": Group(
        [*_traverses.LATER, *_traverses.MORE],
        "noise_draws_later",
        "Tracking under other draws of the sensor noise: later tuning traverses",
        "the 18 later tuning traverses (seeds 11-25, the moving sun on seeds 1-3)",
        "the tracking benchmark's later and more-seeds traverses",
    ),
}


def _simulate(args: tuple[str, int]) -> str:
    name, draw = args
    return str(_traverses.ensure(name, noise_draw=draw))


def _job(args: tuple[str, int, Any]) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.evaluation.metrics import image_errors, summarize
    from rovertrack.tracking.run import track_traverse

    name, draw, params = args
    with open_traverse(_traverses.ensure(name, noise_draw=draw)) as tr:
        rows = image_errors(tr, track_traverse(tr, method="rovertrack", params=params))
    return {"traverse": name, "draw": draw, "rows": rows, "summary": summarize(rows)}


def _fmt(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


def _median(xs: list[float]) -> float:
    """Median, with a missing answer (NaN: lost) counted as larger than any error."""
    return statistics.median([x if math.isfinite(x) else math.inf for x in xs]) if xs else math.nan


def table(
    jobs: list[dict[str, Any]],
    draws: int,
    seconds: float,
    group: str = "benchmark",
    changes: list[str] | None = None,
) -> str:
    from rovertrack.evaluation.metrics import summarize

    g = GROUPS[group]
    by = {(j["traverse"], j["draw"]): j for j in jobs}
    names = [n for n in g.names if all((n, d) in by for d in range(draws))]
    what = "rovertrack" + (f" ({', '.join(changes)})" if changes else "")
    lines = [
        f"{what} on {g.which}, each under {draws} draws of the sensor noise "
        f"(draw 0: {g.draw0}; draws 1-{draws - 1}: the same field, "
        "poses, pointing and truth, other shot and read noise). Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores. Total "
        f"{seconds:.0f} s (tracking only).",
        "",
        "Per traverse: the last mast image's error (px) on each draw, its median over the draws, "
        "on how many draws it is under 1 px; the body cameras' median error, median over the "
        "draws; failures (> 5 px or no answer while visible) over all draws, and how many of "
        "them were reported tracked (unflagged).",
        "",
        "| traverse | last mast image, draws 0.. (px) | median | under 1 px | body median | "
        "failures | unflagged |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    finals_all: list[float] = []
    per_median: list[float] = []
    for n in names:
        sel = [by[(n, d)] for d in range(draws)]
        finals = [float(j["summary"]["final_mast_error_px"]) for j in sel]
        body = [float(j["summary"]["body"]["median"]) for j in sel]
        fails = sum(int(j["summary"]["failures"]) for j in sel)
        unflagged = sum(int(j["summary"]["unflagged"]) for j in sel)
        under = sum(1 for f in finals if f < 1.0)
        finals_all += finals
        per_median.append(_median(finals))
        lines.append(
            f"| {n} | {', '.join(_fmt(f) for f in finals)} | {_fmt(_median(finals))} | "
            f"{under} of {draws} | {_fmt(_median(body))} | {fails} | {unflagged} |"
        )
    pooled = summarize([r for j in jobs if j["traverse"] in names for r in j["rows"]])
    under_all = sum(1 for f in finals_all if f < 1.0)
    under_med = sum(1 for m in per_median if m < 1.0)
    lines += [
        "",
        f"All {len(names)} x {draws} runs: mast per-image median "
        f"{_fmt(pooled['mast']['median'])} px (p95 {_fmt(pooled['mast']['p95'])}); last mast "
        f"image median {_fmt(_median(finals_all))} px, under 1 px on {under_all} of "
        f"{len(finals_all)} runs; its median over the draws is under 1 px on {under_med} of "
        f"{len(names)} traverses; body median {_fmt(pooled['body']['median'])} px; failures "
        f"{pooled['failures']}, unflagged {pooled['unflagged']}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--group", choices=sorted(GROUPS), default="benchmark")
    parser.add_argument("--draws", type=int, default=5, help="noise draws per traverse (>= 1)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="changes")
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.draws < 1:
        parser.error(f"--draws: expected an integer >= 1, got {args.draws}")
    from rovertrack.errors import ConfigError
    from rovertrack.tracking.params import load_params

    try:
        params = load_params(overrides=args.changes)
    except ConfigError as err:
        parser.error(str(err))
    g = GROUPS[args.group]
    work = [(n, d) for d in range(args.draws) for n in g.names]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:  # simulate what is missing
        for path in iterate(pool.map(_simulate, work), "simulate", "traverse", total=len(work)):
            print(f"traverse {path}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs, max_tasks_per_child=1) as pool:
        runs = pool.map(_job, [(n, d, params) for n, d in work])
        jobs = list(iterate(runs, "bench_noise_draws", "run", total=len(work)))
    for j in jobs:
        s = j["summary"]
        print(
            f"{j['traverse']:<8} draw {j['draw']} final {_fmt(s['final_mast_error_px'])} px, "
            f"failures {s['failures']} (unflagged {s['unflagged']})",
            file=sys.stderr,
        )
    body = table(jobs, args.draws, time.perf_counter() - t0, args.group, args.changes)
    command = ".venv/bin/python bench/bench_noise_draws.py"
    if args.group != "benchmark":
        command += f" --group {args.group} --draws {args.draws}"
    _sections.publish(body, args.output, g.section, title=g.title, command=command)
    return 0


if __name__ == "__main__":
    sys.exit(main())
