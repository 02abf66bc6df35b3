"""Benchmark: wall time to simulate whole traverses (the demo and the small preset).

Each preset is simulated into a temporary folder ``--repeat`` times; the table gives the median
wall time, the images written and the time per image, with Open3D's default threads (all cores)
and with one thread. The stages are whatever :func:`rovertrack.sim.scenario.simulate` does:
terrain generation, scene build, path planning, pointing, rendering and writing PNG / TIFF files.

Usage::

    .venv/bin/python bench/bench_simulate.py [--repeat K] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import _sections

from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate

SECTION = "simulate"


def run(preset: str, threads: int, repeat: int) -> dict[str, float]:
    times, images = [], 0
    for _ in range(repeat):
        cfg = load_config(preset, overrides=[f"render.threads={threads}"])
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = simulate(cfg, Path(tmp) / preset)
            times.append(time.perf_counter() - t0)
            images = summary.captures
    t = statistics.median(times)
    return {"seconds": t, "images": images, "per_image": t / images}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    lines = [
        f"Whole traverses, median of {args.repeat} run(s), wall time. Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}.",
        "",
        "| preset | images | Open3D threads | total, s | per image, s |",
        "|---|---:|---|---:|---:|",
    ]
    for preset in ("demo", "small"):
        for threads, label in ((0, "all cores"), (1, "one")):
            r = run(preset, threads, args.repeat)
            lines.append(
                f"| {preset} | {r['images']:.0f} | {label} | {r['seconds']:.1f} | "
                f"{r['per_image']:.2f} |"
            )
            print(lines[-1], file=sys.stderr)
    lines += [
        "",
        "demo: 1024x1024 mast and hazard images, a 10 m approach in 0.5 m steps; small: 256x256, "
        "a 5 m approach in 1 m steps. Per image includes the terrain and scene build shared by "
        "the traverse (a few seconds) and writing the 16-bit PNG and float32 TIFF range map.",
    ]
    body = "\n".join(lines)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Simulating traverses",
        command=".venv/bin/python bench/bench_simulate.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
