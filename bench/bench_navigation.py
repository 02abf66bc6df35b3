"""Benchmark: navigation maps and arcs (issue 27, item 3) on simulated traverses.

At every stop of each traverse (``bench/_traverses``, 1024x1024, simulated once into
``out/bench/traverses/``, reused if there), for each stereo pair imaged there (the front
hazard pair at the handoff and base-placement stops, the mast pair at every stop but those):
the dense stereo cloud (:func:`rovertrack.navigation.cloud.stereo_cloud`, whole image), the
map (:func:`~rovertrack.navigation.build_grid_map`) in the estimated pose's map frame and the
arc choice towards the designated goal (1 m short of the target, located by stereo), timed on
one thread. Against the truth: the same cloud mapped with the true pose against the map of the
rendered range maps (:func:`~rovertrack.navigation.cloud.true_cloud`): per cell known in both,
the height error and whether the cell's state (traversable / obstacle) is the same, and the
obstacle cells of the truth the stereo map also calls obstacles (recall) and the reverse
(precision). Medians over stops.

Usage::

    .venv/bin/python bench/bench_navigation.py [--traverses demo seed01] [--jobs 1]
        [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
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

SECTION = "navigation"


def _path(name: str) -> Path:
    path = _traverses.ROOT / name
    return path if (path / "traverse.yaml").exists() else _traverses.ensure(name)


def _job(name: str) -> list[dict[str, Any]]:
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from rovertrack.calib.stereo import RectificationCache
    from rovertrack.datasets import open_traverse
    from rovertrack.geometry import apply, invert
    from rovertrack.navigation import OBSTACLE, UNKNOWN, build_grid_map, choose_arc, map_frame
    from rovertrack.navigation.cloud import stereo_cloud, stop_pairs, true_cloud
    from rovertrack.navigation.run import designated_target

    rows = []
    cache = RectificationCache(size=8)
    with open_traverse(_path(name)) as tr:
        target = designated_target(tr)
        for stop in sorted({c.stop for c in tr.captures}):
            for pair, _, _ in stop_pairs(tr, stop):
                cloud = stereo_cloud(tr, stop, pairs=(pair,), cache=cache)
                if not cloud.ok:
                    continue
                T_est, T_true = cloud.T_world_from_rover_est, cloud.T_world_from_rover_true
                T_wm = map_frame(T_est)
                t0 = time.perf_counter()
                grid = build_grid_map(
                    cloud.points_rover,
                    T_map_from_points=invert(T_wm) @ T_est,
                    range_sigma_m=cloud.range_sigma_m,
                )
                t1 = time.perf_counter()
                t_map = apply(invert(T_wm), target)[:2]
                d = float(np.hypot(*t_map))
                goal = t_map * max(1.0 - 1.0 / d, 0.0) if d > 0 else t_map
                choice = choose_arc(grid, goal)
                t2 = time.perf_counter()
                row: dict[str, Any] = {
                    "traverse": name,
                    "stop": stop,
                    "pair": pair,
                    "points": grid.n_points,
                    "stereo_ms": cloud.stereo_ms,
                    "map_ms": 1e3 * (t1 - t0),
                    "arcs_ms": 1e3 * (t2 - t1),
                    "status": choice.status,
                    "height_err_m": math.nan,
                    "state_agree": math.nan,
                    "recall": math.nan,
                    "precision": math.nan,
                }
                truth = true_cloud(tr, stop, pairs=(pair,))
                if truth.ok and T_true is not None:
                    T_m = invert(map_frame(T_true)) @ T_true
                    gs = build_grid_map(
                        cloud.points_rover, T_map_from_points=T_m, range_sigma_m=cloud.range_sigma_m
                    )
                    gt = build_grid_map(truth.points_rover, T_map_from_points=T_m)
                    both = np.isfinite(gs.height_m) & np.isfinite(gt.height_m)
                    if both.any():
                        row["height_err_m"] = float(
                            np.median(np.abs(gs.height_m[both] - gt.height_m[both]))
                        )
                    known = (gs.state != UNKNOWN) & (gt.state != UNKNOWN)
                    if known.any():
                        row["state_agree"] = float(np.mean(gs.state[known] == gt.state[known]))
                    obs_t, obs_s = known & (gt.state == OBSTACLE), known & (gs.state == OBSTACLE)
                    if obs_t.any():
                        row["recall"] = float(np.mean(gs.state[obs_t] == OBSTACLE))
                    if obs_s.any():
                        row["precision"] = float(np.mean(gt.state[obs_s] == OBSTACLE))
                rows.append(row)
    return rows


def _median(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def _pct(values: list[float], q: float) -> float:
    import numpy as np

    v = [x for x in values if math.isfinite(x)]
    return float(np.percentile(v, q)) if v else math.nan


def _fmt(x: float, digits: int = 1) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def table(rows: list[dict[str, Any]], seconds: float) -> str:
    names = sorted({r["traverse"] for r in rows})
    lines = [
        f"Traverses {', '.join(names)} (1024x1024 images, demo scenario); one map per stop and "
        "stereo pair, the whole left image matched (SGBM), the cloud subsampled to at most "
        "300 000 points; 0.1 m cells over 5 m x 5 m (x from -1 to 4 m), a 0.5 m footprint "
        "disc, 33 arcs (11 curvatures in [-1, 1] /m x 0.5, 1.0, 1.5 m). One thread. "
        "Map + arcs is what the issue's per-stop budget (2 s) spends on navigation besides the "
        "dense stereo.",
        "",
        "| pair | maps | points (median) | stereo ms (median) | map ms (median / p95) | "
        "arcs ms (median / p95) | map + arcs ms (median / max) |",
        "|---|---|---|---|---|---|---|",
    ]
    for pair in sorted({r["pair"] for r in rows}):
        rs = [r for r in rows if r["pair"] == pair]
        both = [r["map_ms"] + r["arcs_ms"] for r in rs]
        maps, arcs = [r["map_ms"] for r in rs], [r["arcs_ms"] for r in rs]
        lines.append(
            f"| {pair} | {len(rs)} | {_median([r['points'] for r in rs]):.0f} | "
            f"{_fmt(_median([r['stereo_ms'] for r in rs]), 0)} | "
            f"{_fmt(_median(maps))} / {_fmt(_pct(maps, 95))} | "
            f"{_fmt(_median(arcs))} / {_fmt(_pct(arcs, 95))} | "
            f"{_fmt(_median(both))} / {_fmt(max(both))} |"
        )
    lines += [
        "",
        "Stereo map against the map of the rendered range maps (both with the true pose), per "
        "stop: median |height error| over the cells known in both; the share of those cells "
        "whose state (traversable / obstacle) is the same; truth obstacles found (recall) and "
        "stereo obstacles that are true ones (precision). Medians over the stops.",
        "",
        "| pair | maps | height error mm | same state | obstacle recall | obstacle precision |",
        "|---|---|---|---|---|---|",
    ]
    for pair in sorted({r["pair"] for r in rows}):
        rs = [r for r in rows if r["pair"] == pair]
        lines.append(
            f"| {pair} | {len(rs)} | {_fmt(1e3 * _median([r['height_err_m'] for r in rs]))} | "
            f"{_fmt(_median([r['state_agree'] for r in rs]), 3)} | "
            f"{_fmt(_median([r['recall'] for r in rs]), 2)} | "
            f"{_fmt(_median([r['precision'] for r in rs]), 2)} |"
        )
    lines += ["", f"{platform.processor() or platform.machine()}, {seconds:.0f} s in all."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--traverses", nargs="+", default=["demo"])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--output", type=Path, default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as ex:
            parts = ex.map(_job, args.traverses)
            for part in iterate(parts, "bench_navigation", "traverse", total=len(args.traverses)):
                rows += part
    else:
        for name in iterate(args.traverses, "bench_navigation", "traverse"):
            rows += _job(name)
    body = table(rows, time.perf_counter() - t0)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Navigation (traversability map and arcs)",
        command=".venv/bin/python bench/bench_navigation.py --output docs/benchmarks.md",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
