"""Benchmark: the handoff (issue 6) on the demo + 10 seeds with an injected calibration error.

Each traverse of ``bench/_traverses.SEEDS`` (1024x1024 images, simulated once into
``out/bench/traverses/``, only read here) is viewed through
:func:`rovertrack.handoff.calib_error.with_body_extrinsic_error`: the logged mast-to-body
extrinsic (both front hazard cameras, rigidly) is off by 1 deg about a random axis and 2 cm
in a random direction (two draws per traverse, seeded); the images were rendered with the true
one, and the simulator already hides the mast pointing error in the logged joint angles. At
the handoff stop the target's mast pixel is the simulator's true pixel (this isolates the
handoff: run by the tracker, the handoff starts from the tracker's mast pixel and passes its
error on, e.g. 3.4 px in the mast -> 3.0 px in the hazard camera on seed05); every method is
then run on the front left hazard camera and its answer compared with the true target pixel.

Time per handoff: dense stereo of the mast pair (rectification of the region of interest
included), rendering and matching, measured in the handoff itself; image reading and the 3D
target (a stereo match the tracker has already made) are not counted. Jobs run in parallel
processes, one thread each, on a shared machine: medians.

Usage::

    .venv/bin/python bench/bench_handoff.py [--jobs 2] [--draws 2] [--output docs/benchmarks.md]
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
from multiprocessing import get_context
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "handoff"
METHODS = ("geometric", "image", "registration", "combined")
ANGLE_DEG, SHIFT_M = 1.0, 0.02


def _path(name: str) -> Path:
    path = _traverses.ROOT / name
    return path if (path / "traverse.yaml").exists() else _traverses.ensure(name)


def _job(args: tuple[str, int, int]) -> list[dict[str, Any]]:
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.handoff.calib_error import with_body_extrinsic_error
    from rovertrack.handoff.handoff import handoff

    name, index, draw = args
    rows = []
    with open_traverse(_path(name)) as tr0:
        stop = next(c.stop for c in tr0.captures if c.stage == "handoff")
        tr = with_body_extrinsic_error(
            tr0, angle_deg=ANGLE_DEG, translation_m=SHIFT_M, seed=1000 * index + draw
        )
        for method in METHODS:
            t0 = time.perf_counter()
            r = handoff(tr, stop, method=method)
            wall = 1e3 * (time.perf_counter() - t0)
            t = r.timings_ms
            rows.append(
                {
                    "traverse": name,
                    "draw": draw,
                    "method": method,
                    "status": r.status,
                    "reason": r.reason,
                    "error_px": r.error_px,
                    "prior_error_px": r.prior_error_px,
                    "core_ms": t.get("stereo", 0.0) + t.get("render", 0.0) + t.get("match", 0.0),
                    "stereo_ms": t.get("stereo", math.nan),
                    "render_ms": t.get("render", math.nan),
                    "match_ms": t.get("match", math.nan),
                    "registration_ms": t.get("registration", math.nan),
                    "wall_ms": wall,
                }
            )
    return rows


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(values: list[float], q: float) -> float:
    import numpy as np

    v = [x for x in values if math.isfinite(x)]
    return float(np.percentile(v, q)) if v else math.nan


def _median(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def table(rows: list[dict[str, Any]], seconds: float, draws: int) -> str:
    n_tr = len({r["traverse"] for r in rows})
    lines = [
        f"Front left hazard camera at the handoff stop of the demo + 10 seeds ({n_tr} traverses "
        f"x {draws} draws of the injected error = {n_tr * draws} handoffs per method, "
        f"1024x1024): the logged mast-to-body extrinsic off by {ANGLE_DEG:g} deg (random axis) "
        f"and {100 * SHIFT_M:g} cm (random direction); mast pointing error hidden in the "
        "logged joints (simulator). The mast pixel is the true one (this isolates the handoff; "
        "in a tracking run the tracker's mast error at that stop is passed on). Errors in px "
        "against the true target pixel, over the handoffs that gave a "
        "pixel; a failed handoff is counted in 'failed' (a result with a reason), not in the "
        f"errors. Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} "
        f"cores (shared; one process per job, one thread each), Python "
        f"{platform.python_version()}. Total {seconds:.0f} s.",
        "",
        "| method | failed | median | p95 | max | time per handoff (ms): stereo + render + "
        "match | registration (ms) | whole call (ms) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in METHODS:
        sel = [r for r in rows if r["method"] == m]
        ok = [r for r in sel if r["status"] == "ok"]
        errs = [r["error_px"] for r in ok]
        core = [r["core_ms"] for r in sel if r["core_ms"] > 0]
        lines.append(
            f"| {m} | {len(sel) - len(ok)} / {len(sel)} | {_fmt(_median(errs))} | "
            f"{_fmt(_pct(errs, 95))} | {_fmt(max(errs) if errs else math.nan)} | "
            f"{_fmt(_median(core), 0) if core else '-'} | "
            f"{_fmt(_median([r['registration_ms'] for r in sel]), 0)} | "
            f"{_fmt(_median([r['wall_ms'] for r in sel]), 0)} |"
        )
    img = [r for r in rows if r["method"] == "image"]
    lines += [
        "",
        "Stages of the image handoff (median ms): stereo "
        f"{_fmt(_median([r['stereo_ms'] for r in img]), 0)} (rectification tables of the "
        "region of interest, SGBM 3-way, points), render "
        f"{_fmt(_median([r['render_ms'] for r in img]), 0)}, match "
        f"{_fmt(_median([r['match_ms'] for r in img]), 0)}. The whole call also reads the "
        "images and triangulates the target.",
    ]
    fails = sorted({f"{r['method']}: {r['reason']}" for r in rows if r["status"] != "ok"})
    if fails:
        lines += ["", "Failure reasons: " + "; ".join(fails) + "."]
    lines += [
        "",
        "Targets (issue 6): image and combined < 1 px median over the seeds (geometric beside "
        "them); under 0.5 s per handoff for stereo + reprojection + matching, under 2 s with "
        "registration. Published: 'a few pixels' (the paper), < 4 px Navcam -> Hazcam (Kim, "
        "Ansar, Steele 2005).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--traverses", default=",".join(_traverses.SEEDS))
    parser.add_argument("--draws", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    names = [n for n in args.traverses.split(",") if n]
    for n in names:
        _path(n)
    t0 = time.perf_counter()
    work = [(n, i, d) for i, n in enumerate(names) for d in range(args.draws)]
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        done = iterate(pool.map(_job, work), "bench_handoff", "job", total=len(work))
        rows = [r for job in done for r in job]
    for r in rows:
        print(
            f"{r['traverse']:<8} {r['draw']} {r['method']:<12} {r['status']:<6} "
            f"err {_fmt(r['error_px'])} prior {_fmt(r['prior_error_px'])} "
            f"core {r['core_ms']:.0f} ms {r['reason']}",
            file=sys.stderr,
        )
    body = table(rows, time.perf_counter() - t0, args.draws)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Handoff",
        command=".venv/bin/python bench/bench_handoff.py --output docs/benchmarks.md",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
