"""Benchmark: ``rovertrack run`` over N traverses, 1 vs 2 local processes, 1 vs 2 dask workers.

The traverses are the ``small`` preset (256 px, 8 tracked images) with seeds 1..N, simulated
once into ``out/bench/traverses/batch`` and reused. Each configuration runs all of them with
:func:`rovertrack.pipeline.run_batch` into a fresh output folder, in one benchmark run:
``--jobs 1`` (this process), ``--jobs 2`` (spawned processes), and ``--scheduler`` on a dask
``LocalCluster`` (processes, one thread each) of 1 and 2 workers, started before the clock
(an existing cluster is the use case). Each is timed as the command a user types, a fresh
``rovertrack run`` process (so every configuration pays its processes' imports once, in
parallel where there are two; dask's time includes connecting and the workers' check of the
output folder). Every process is single-threaded (BLAS, OpenMP, OpenCV), so the speedup is
what more processes give; the table says whether every configuration wrote the same
``frames.csv`` (timings aside). The goal of issue 28: 2 workers and ``--jobs 2`` at least
1.8x one, with 20 traverses on a machine with two free cores.

Usage::

    .venv/bin/python bench/bench_batch.py [--n 20] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import os

for _var in (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENCV_FOR_THREADS_NUM",
):
    os.environ.setdefault(_var, "1")  # inherited by the spawned processes and dask workers

import argparse  # noqa: E402
import csv  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from contextlib import contextmanager, nullcontext  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import _sections  # noqa: E402
import _traverses  # noqa: E402

from rovertrack.progress import iterate  # noqa: E402

SECTION = "batch"
ROOT = _traverses.ROOT / "batch"
OUT = Path("out/bench/batch")
#: (label, local processes, dask workers or 0)
CONFIGS = [("local --jobs 1", 1, 0), ("local --jobs 2", 2, 0),
           ("dask, 1 worker", 1, 1), ("dask, 2 workers", 1, 2)]  # fmt: skip


def traverses(n: int) -> list[Path]:
    """The small preset with seeds 1..n, simulated where missing (or made otherwise)."""
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import made_with, simulate

    paths = []
    for k in iterate(range(1, n + 1), "simulate", "traverse"):
        cfg = load_config("small", seed=k)
        path = ROOT / f"small-seed{k:02d}"
        if not made_with(path, cfg):
            simulate(cfg, path, overwrite=True)
        paths.append(path)
    return paths


@contextmanager
def cluster(workers: int) -> Iterator[str]:
    """A dask LocalCluster on loopback: ``workers`` processes of one thread; its address."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
    ) as c:
        yield c.scheduler_address


def frames_without_timings(path: Path) -> list[dict[str, str]]:
    from rovertrack.results.frames import timing_columns

    drop = set(timing_columns())
    with path.open(newline="", encoding="utf-8") as fh:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(fh)]


def run(paths: list[Path], label: str, jobs: int, workers: int) -> dict[str, Any]:
    """One configuration, as the command a user types (a fresh ``rovertrack run`` process):
    wall time, statuses and the frames it wrote."""
    out = OUT / label.replace(" ", "_").replace(",", "").replace("--", "")
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "rovertrack.cli.main", "run", *map(str, paths), "-o", str(out)]
    if not sys.stderr.isatty():
        cmd.append("-q")  # the run's bar on a terminal, nothing in a log
    with cluster(workers) if workers else nullcontext("") as address:
        cmd += ["--scheduler", address] if address else ["--jobs", str(jobs)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
        wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        msg = f"{label}: rovertrack run exited {proc.returncode}"
        raise SystemExit(msg)
    with (out / "summary.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    frames = {r["traverse"]: frames_without_timings(out / r["traverse"] / "frames.csv")
              for r in rows if r["status"] != "failed"}  # fmt: skip
    return {"label": label, "jobs": jobs, "workers": workers, "wall_s": wall,
            "statuses": [r["status"] for r in rows], "frames": frames}  # fmt: skip


def table(results: list[dict[str, Any]], n: int) -> str:
    n_ok = [sum(s != "failed" for s in r["statuses"]) for r in results]
    same = all(r["frames"] == results[0]["frames"] for r in results)
    lines = [
        f"{n} traverses of the `small` preset (seeds 1-{n}, 8 tracked images each); "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; every process single-threaded.",
        "",
        "| configuration | processes | wall s | traverses/s | speedup | 1 traverse s "
        "| speedup after the first | completed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, ok in zip(results, n_ok, strict=True):
        ref = results[2] if r["workers"] else results[0]
        speed = ref["wall_s"] / r["wall_s"]
        more = r["wall_s"] - r["one_s"]
        after = (ref["wall_s"] - ref["one_s"]) / more if more > 0 and n > 1 else float("nan")
        procs = r["workers"] or r["jobs"]
        lines.append(
            f"| {r['label']} | {procs} | {r['wall_s']:.1f} | {n / r['wall_s']:.3f} | "
            f"{speed:.2f}x | {r['one_s']:.1f} | {after:.2f}x | {ok}/{n} |"
        )
    lines += [
        "",
        "Speedup: against `--jobs 1` for the local runs, against 1 worker for dask, on the "
        "command's wall time. `1 traverse s`: the same command on the first traverse alone "
        "(start-up, imports, connecting, one traverse); `speedup after the first`: the same "
        "ratio on the time the other traverses add (wall minus that). Every configuration "
        f"wrote the same frames.csv (timings aside): {'yes' if same else 'NO'}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--n", type=int, default=20, help="traverses (default 20)")
    ap.add_argument("--output", type=Path, default=None, help="write the section into this file")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n: expected at least 1 traverse")
    paths = traverses(args.n)
    results = []
    for label, jobs, workers in CONFIGS:
        one = run(paths[:1], label, jobs, workers)  # the fixed cost: start-up and one traverse
        results.append({**run(paths, label, jobs, workers), "one_s": one["wall_s"]})
    body = table(results, args.n)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Batch runs: local processes and dask workers",
        command="python bench/bench_batch.py --n 20 --output docs/benchmarks.md",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
