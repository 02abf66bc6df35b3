"""Benchmark: naive vs exact mast pointing error (px) against target range, and solve time.

For each range (1, 2, 5, 10, 20, 30 m from the mast head) random targets (any azimuth within
+-150 deg, 60 deg below to 20 deg above level) are pointed at with the image centre of
``mast_left``: on the default rig (:func:`rovertrack.sim.rover.default_rig`) and on random
geometries (``tests/support/random_mast.py``: axis offsets up to 0.3 m, axes tilted up to
10 deg, camera mounts rotated up to 20 deg, CAHVOR distortion). The error is the distance
between the target's projection through the real model and the requested pixel. Naive pointing
aims the head as if the camera sat on the axes (:func:`point_camera_naive`); exact pointing is
:func:`point_camera`. Targets that exact pointing reports unreachable (behind the joint limits,
inside the cylinder the offset camera cannot see) are counted, and left out of both errors.

Usage::

    .venv/bin/python bench/bench_pointing.py [--targets N] [--rigs K] [--seed S] \
        [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support

import _sections  # the markdown section writer shared by the benchmarks

from rovertrack.calib.rig import Rig
from rovertrack.pointing import point_camera, point_camera_naive
from rovertrack.sim.rover import default_rig
from tests.support.random_mast import random_mast_rig

SECTION = "pointing"
TITLE = "Mast pointing"
RANGES_M = (1.0, 2.0, 5.0, 10.0, 20.0, 30.0)
CAMERA = "mast_left"


@dataclass
class Row:
    """Errors (px) and timings (s) of one rig family at one range."""

    targets: int = 0
    unreachable: int = 0
    naive_px: list[float] = field(default_factory=list)
    exact_px: list[float] = field(default_factory=list)
    exact_s: list[float] = field(default_factory=list)
    naive_s: list[float] = field(default_factory=list)
    unproject_s: list[float] = field(default_factory=list)


def head_position(rig: Rig) -> np.ndarray:
    """The tilt axis' point (rover frame) at zero joint angles: where targets are measured from."""
    tilt = rig.graph.joint(rig.tilt_joint)
    pan = rig.graph.joint(rig.pan_joint)
    T = rig.graph.transform(rig.base_frame, tilt.parent, joints={pan.name: pan.zero_offset})
    return np.asarray(T[:3, :3] @ tilt.origin + T[:3, 3])


def targets(rng: np.random.Generator, rig: Rig, range_m: float, n: int) -> np.ndarray:
    az = rng.uniform(-np.radians(150.0), np.radians(150.0), n)
    el = rng.uniform(-np.radians(60.0), np.radians(20.0), n)
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)], axis=1)
    return head_position(rig) + range_m * d


def measure(rig: Rig, pts: np.ndarray, row: Row) -> None:
    model = rig.cameras[CAMERA]
    centre = np.array([(model.width - 1) / 2.0, (model.height - 1) / 2.0])
    for x in pts:
        row.targets += 1
        t0 = time.perf_counter()
        exact = point_camera(rig, CAMERA, x)
        t1 = time.perf_counter()
        naive = point_camera_naive(rig, CAMERA, x)
        t2 = time.perf_counter()
        model.unproject(centre)
        t3 = time.perf_counter()
        row.exact_s.append(t1 - t0)
        row.naive_s.append(t2 - t1)
        row.unproject_s.append(t3 - t2)
        if exact.status != "ok":
            row.unreachable += 1
            continue
        # Both errors through the rig's own kinematics and the transformed model.
        for res, out in ((exact, row.exact_px), (naive, row.naive_px)):
            if res.status == "ok":
                uv = rig.camera_in(CAMERA, joints=res.joints()).project(x)
                err = float(np.linalg.norm(uv - centre))
                out.append(err if np.isfinite(err) else float("inf"))


def run(n_targets: int, n_rigs: int, seed: int) -> dict[str, dict[float, Row]]:
    rng = np.random.default_rng(seed)
    out: dict[str, dict[float, Row]] = {"default rig": {}, "random geometries": {}}
    rig = default_rig()
    randoms = [random_mast_rig(rng) for _ in range(n_rigs)]
    per_rig = max(1, n_targets // n_rigs)
    for r in RANGES_M:
        row = out["default rig"][r] = Row()
        measure(rig, targets(rng, rig, r, n_targets), row)
        row = out["random geometries"][r] = Row()
        for g in randoms:
            measure(g, targets(rng, g, r, per_rig), row)
    return out


def _rms(x: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x else float("nan")


def _px(x: float) -> str:
    if x != x:
        return "n/a"
    if x < 0.01:
        return f"{x:.0e}"
    return f"{x:.2f}" if x < 10 else f"{x:.1f}"


def table(results: dict[str, dict[float, Row]], n_targets: int, n_rigs: int, seed: int) -> str:
    lines = [
        f"Mast pointing error at the image centre of `{CAMERA}` (px through the real model; "
        f"{n_targets} random targets per range on the default rig, {n_rigs} random geometries "
        f"for the same number; seed {seed}). Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}.",
        "",
        "| rig | range (m) | targets | unreachable | naive median | naive rms | naive max "
        "| exact rms | exact max |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    all_exact: list[float] = []
    times: dict[str, list[float]] = {"exact": [], "naive": [], "unproject": []}
    for family, rows in results.items():
        for r, row in rows.items():
            all_exact += row.exact_px
            times["exact"] += row.exact_s
            times["naive"] += row.naive_s
            times["unproject"] += row.unproject_s
            nv = row.naive_px
            lines.append(
                f"| {family} | {r:g} | {row.targets} | {row.unreachable} "
                f"| {_px(statistics.median(nv) if nv else float('nan'))} | {_px(_rms(nv))} "
                f"| {_px(max(nv, default=float('nan')))} | {_px(_rms(row.exact_px))} "
                f"| {_px(max(row.exact_px, default=float('nan')))} |"
            )

    def us(x: list[float]) -> str:
        return f"{1e6 * statistics.median(x):.0f}"

    lines += [
        "",
        f"Time per call (median, us): exact `point_camera` {us(times['exact'])} (of which the "
        f"camera model's unproject of the pixel {us(times['unproject'])}), naive "
        f"`point_camera_naive` {us(times['naive'])}.",
        "",
        f"Requirement: exact pointing within 1e-3 px wherever a solution exists (worst here: "
        f"{_px(max(all_exact, default=float('nan')))} px). Published hardware figure: "
        "< 1.3 px rms over 50 random targets (Kim, Ansar & Steele 2005); that figure includes "
        "their calibration and encoder errors, which this benchmark does not model (the rig "
        "is known exactly), so it bounds only the solver's share. Naive pointing misses by "
        "about f * offset / range: tens of pixels within a few metres.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, default=200, help="targets per range and family")
    parser.add_argument("--rigs", type=int, default=20, help="random geometries")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    results = run(args.targets, args.rigs, args.seed)
    body = table(results, args.targets, args.rigs, args.seed)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title=TITLE,
        command=".venv/bin/python bench/bench_pointing.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
