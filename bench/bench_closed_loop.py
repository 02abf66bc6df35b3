"""Benchmark: the closed loop (issue 27, item 4) over seeds: placement error, stops, failures.

Each seed runs :func:`rovertrack.sim.closed_loop.approach` (the simulator renders and drives,
rovertrack decides) into ``out/bench/closed_loop/<preset>-<seed>/`` and reads its
``closed_loop.json``: the placement error (the IK tool tip carried by the true pose against
the true target, cm), the stops, the drive, the failure reason and the per-stop compute time
(rovertrack's decisions only: designation, tracking, pointing, dense stereo + map + arcs,
handoff, surface + base placement; one thread). The loop's own defaults (small-image tracker
parameters, the 75 deg surface limit, refusing an unverified handoff, the short base moves)
were chosen looking at small seeds 0-9 and demo seed 200: the default seeds here are small
200-219. The same seeds run again with the issue's baseline (naive pointing,
:func:`rovertrack.pointing.point_camera_naive`, and the geometric handoff alone).

Usage::

    .venv/bin/python bench/bench_closed_loop.py [--preset small] [--seeds 200 201 ...]
        [--n 20] [--jobs 1] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "closed-loop"
ROOT = Path("out/bench/closed_loop")


#: The baseline of the issue: naive pointing and the geometric handoff alone.
BASELINE = {"pointing": "naive", "handoff": "geometric"}


def _job(job: tuple[str, int, bool]) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.sim.closed_loop import LOOP_JSON, approach, loop_params
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scene import SimulationError

    preset, seed, baseline = job
    out = ROOT / f"{preset}-{seed}{'-baseline' if baseline else ''}"
    cfg = load_config(preset, seed=seed)
    try:
        approach(cfg, out, params=loop_params(cfg, BASELINE if baseline else {}), overwrite=True)
    except SimulationError as err:
        return {"seed": seed, "status": "no_scenario", "failure": str(err)}
    doc: dict[str, Any] = json.loads((out / LOOP_JSON).read_text(encoding="utf-8"))
    doc["seed"] = seed
    return doc


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def summary(docs: list[dict[str, Any]]) -> str:
    """One line: placed runs, errors, the failures counted by reason."""
    placed = [d for d in docs if d["status"] == "placed"]
    errs = sorted(d["placement_err_cm"] for d in placed)
    within = lambda cm: sum(1 for e in errs if e <= cm)  # noqa: E731
    median = statistics.median(errs) if errs else None
    fails = Counter((d.get("failure") or "").split(":")[0] for d in docs if d not in placed)
    return (
        f"placed {len(placed)} of {len(docs)}; within 1 cm {within(1.0)}, within 2 cm "
        f"{within(2.0)}, within 3 cm {within(3.0)}; median error "
        f"{_fmt(median)} cm, largest {_fmt(max(errs, default=None))} cm. "
        f"Flagged failures: {', '.join(f'{k} {v}' for k, v in fails.most_common()) or 'none'}."
    )


def table(
    preset: str, docs: list[dict[str, Any]], seconds: float, baseline: list[dict[str, Any]]
) -> str:
    lines = [
        f"Preset `{preset}`, seeds {docs[0]['seed']}-{docs[-1]['seed']} ({len(docs)} runs), "
        "the loop's defaults (`rovertrack approach OUT --preset "
        f"{preset} --seed N`). Error: the arm's tool tip at its IK solution, carried by the "
        "true pose, against the true target. Compute: rovertrack's decisions at a stop, one "
        "thread, the largest of the run.",
        "",
        "| seed | status | failure | error cm | stops | drive m | drive s | compute ms (max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in docs:
        lines.append(
            f"| {d['seed']} | {d['status']} | {d.get('failure') or '-'} | "
            f"{_fmt(d.get('placement_err_cm'))} | {d.get('stops', '-')} | "
            f"{_fmt(d.get('drive_m'))} | {_fmt(d.get('drive_s'), 0)} | "
            f"{_fmt(d.get('compute_ms_max'), 0)} |"
        )
    lines += ["", "rovertrack: " + summary(docs)]
    if baseline:
        lines += ["", "Baseline (naive pointing, geometric handoff): " + summary(baseline)]
    lines += [
        "",
        f"{platform.processor() or platform.machine()}, {seconds:.0f} s in all.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="small")
    ap.add_argument("--seeds", type=int, nargs="+", default=None)
    ap.add_argument("--n", type=int, default=20, help="seeds 200 .. 200 + n - 1 (no --seeds)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-baseline", action="store_true", help="skip the baseline's runs")
    ap.add_argument("--output", type=Path, default=None)
    args = ap.parse_args(argv)
    seeds = args.seeds or list(range(200, 200 + args.n))
    jobs = [(args.preset, s, False) for s in seeds]
    if not args.no_baseline:
        jobs += [(args.preset, s, True) for s in seeds]
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as ex:
            docs = list(iterate(ex.map(_job, jobs), "bench_closed_loop", "seed", total=len(jobs)))
    else:
        docs = [_job(j) for j in iterate(jobs, "bench_closed_loop", "seed")]
    n = len(seeds)
    body = table(args.preset, docs[:n], time.perf_counter() - t0, docs[n:])
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Closed loop (rovertrack approach)",
        command=".venv/bin/python bench/bench_closed_loop.py --preset small --n 20 "
        "--output docs/benchmarks.md",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
