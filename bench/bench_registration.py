"""Benchmark: point-cloud registration at the sizes a 1024x1024 handoff gives.

For each simulated traverse (``bench/_traverses.py``: demo and seeds), the handoff stop's
``mast_left`` and ``hazcam_front_left`` range maps (1024x1024, ~1.0 M and ~0.9 M points) are
unprojected through the true camera models into the rover frame, with range noise of 1 mm
(mast) and 3 mm (hazcam, a CAHVORE fish-eye), and intensities from the images. Cases:

* an injected rigid offset of the hazcam cloud, 2 deg / 5 cm (a good prior) and 15 deg /
  0.3 m (a poor one), about random axes: each method of :func:`register` from the identity
  prior; the error of the recovered transform against the injected one;
* ``voxel_m=0.02`` (the first design's default) beside the default 1 cm;
* the handoff correction: the hazcam extrinsic off by 1 deg / 2 cm (the issue's injected
  calibration error), the body cloud unprojected through that logged model, registered onto
  the mast cloud (``method="auto"``), the corrected model re-projecting the true target: its
  pixel error before and after.

Times are wall-clock medians (and p90) of single calls, milliseconds, Open3D with its default
threads; the stage columns are medians of :attr:`RegistrationResult.timings_ms`.

Usage::

    .venv/bin/python bench/bench_registration.py [--traverses demo,seed01,seed02] \
        [--trials 2] [--seed 0] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import _sections  # the markdown section writer shared by the benchmarks
import _traverses
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rovertrack.calib.base import CameraModel
from rovertrack.datasets import open_traverse
from rovertrack.geometry.se3 import T_from_rotvec_t, apply, invert, relative_error
from rovertrack.registration import (
    corrected_model,
    points_from_range,
    register,
)

STAGES = ("prepare", "global", "refine")
MAST_NOISE_M = 0.001
HAZ_NOISE_M = 0.003


@dataclass
class Clouds:
    name: str
    mast: np.ndarray
    mast_c: np.ndarray
    haz: np.ndarray
    haz_c: np.ndarray
    haz_model: CameraModel
    haz_range: np.ndarray
    target_rover: np.ndarray


def load(name: str, rng: np.random.Generator) -> Clouds:
    tr = open_traverse(_traverses.ensure(name))
    caps = {c.camera: c for c in tr.captures if c.stage == "handoff"}

    def cloud(cam: str, sigma: float) -> tuple[np.ndarray, np.ndarray, CameraModel, np.ndarray]:
        cap = caps[cam]
        model = tr.camera_model(cap, "rover", which="true")
        depth = tr.depth(cap)
        assert depth is not None
        r = depth.astype(np.float64) + sigma * rng.standard_normal(depth.shape)
        p, c = points_from_range(model, r, tr.image(cap))
        assert c is not None
        return p, c, model, r

    mp, mc, _, _ = cloud("mast_left", MAST_NOISE_M)
    hp, hc, hm, hr = cloud("hazcam_front_left", HAZ_NOISE_M)
    assert tr.target_world is not None
    T_wr = caps["hazcam_front_left"].T_world_from_rover_true
    assert T_wr is not None
    return Clouds(name, mp, mc, hp, hc, hm, hr, apply(invert(T_wr), tr.target_world))


def offset(deg: float, metres: float, rng: np.random.Generator) -> np.ndarray:
    axis = rng.standard_normal(3)
    shift = rng.standard_normal(3)
    return T_from_rotvec_t(
        np.radians(deg) * axis / np.linalg.norm(axis), metres * shift / np.linalg.norm(shift)
    )


CASES: list[tuple[str, str, tuple[float, float], dict[str, Any]]] = [
    ("point_to_plane", "point_to_plane", (2.0, 0.05), {}),
    ("point_to_plane, voxel 2 cm", "point_to_plane", (2.0, 0.05), {"voxel_m": 0.02}),
    ("colored", "colored", (2.0, 0.05), {}),
    ("colored, voxel 2 cm", "colored", (2.0, 0.05), {"voxel_m": 0.02}),
    ("auto", "auto", (2.0, 0.05), {}),
    ("fpfh_ransac", "fpfh_ransac", (15.0, 0.3), {}),
    ("auto", "auto", (15.0, 0.3), {}),
]


def p90(x: list[float]) -> float:
    return float(np.percentile(x, 90))


def bench(names: list[str], trials: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    clouds = [load(n, rng) for n in names]
    register(clouds[0].haz, clouds[0].mast)  # warm-up: Open3D's import and first calls
    rows: dict[int, dict[str, list[Any]]] = {k: {} for k in range(len(CASES))}
    handoff: list[dict[str, float]] = []
    sizes: list[tuple[int, int, int, int]] = []
    for c in clouds:
        for _ in range(trials):
            for k, (_label, method, (deg, m), kw) in enumerate(CASES):
                T_true = offset(deg, m, rng)
                src = apply(invert(T_true), c.haz)
                t0 = time.perf_counter()
                r = register(src, c.mast, method=method, source_colors=c.haz_c,  # type: ignore[arg-type]
                             target_colors=c.mast_c, seed=seed, **kw)  # fmt: skip
                ms = 1e3 * (time.perf_counter() - t0)
                a, d = relative_error(r.T_target_from_source, T_true)
                row = rows[k]
                for key, val in (
                    ("ms", ms), ("deg", float(np.degrees(a))), ("mm", 1e3 * float(d)),
                    ("ok", r.status == "ok"), ("used", r.method),
                    *((f"t_{s}", r.timings_ms.get(s, 0.0)) for s in STAGES),
                ):  # fmt: skip
                    row.setdefault(key, []).append(val)
                if k == 0:
                    sizes.append((len(c.haz), len(c.mast), r.n_source, r.n_target))
            # the handoff correction: the hazcam extrinsic off by 1 deg / 2 cm
            T_rp_from_rover = offset(1.0, 0.02, rng)
            logged = c.haz_model.transformed(T_rp_from_rover, frame="rover")
            body, _ = points_from_range(logged, c.haz_range)
            t0 = time.perf_counter()
            r = register(body, c.mast)
            ms = 1e3 * (time.perf_counter() - t0)
            truth = c.haz_model.project(c.target_rover)
            before = float(np.linalg.norm(logged.project(c.target_rover) - truth))
            after = float(
                np.linalg.norm(corrected_model(logged, r).project(c.target_rover) - truth)
            )
            handoff.append({"before": before, "after": after, "ms": ms, "ok": float(r.ok),
                            "fitness": r.fitness, "rmse": 1e3 * r.inlier_rmse_m})  # fmt: skip

    med = statistics.median
    lines = [
        f"Registration of the handoff clouds of {', '.join(names)} ({trials} offsets each), "
        f"1024x1024 range maps with {1e3 * MAST_NOISE_M:.0f} mm (mast) and "
        f"{1e3 * HAZ_NOISE_M:.0f} mm (hazcam) range noise. Before downsampling: hazcam "
        f"{med([s[0] for s in sizes]):,.0f} and mast {med([s[1] for s in sizes]):,.0f} points "
        f"(median); after cropping and 1 cm voxels: {med([s[2] for s in sizes]):,.0f} and "
        f"{med([s[3] for s in sizes]):,.0f}. Wall time of one `register` call, ms. "
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared), Python "
        f"{platform.python_version()}, numpy {np.__version__}.",
        "",
        "| case | offset | method that answered | ok | median ms | p90 ms | prepare | global "
        "| refine | rotation error median / max, deg | translation error median / max, mm |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, (label, _method, (deg, m), _kw) in enumerate(CASES):
        row = rows[k]
        used = sorted(set(row["used"]))
        lines.append(
            f"| {label} | {deg:g} deg / {100 * m:g} cm | {', '.join(used)} "
            f"| {sum(row['ok'])}/{len(row['ok'])} | {med(row['ms']):.0f} | {p90(row['ms']):.0f} "
            f"| {med(row['t_prepare']):.0f} | {med(row['t_global']):.0f} "
            f"| {med(row['t_refine']):.0f} "
            f"| {med(row['deg']):.3f} / {max(row['deg']):.3f} "
            f"| {med(row['mm']):.2f} / {max(row['mm']):.2f} |"
        )
    lines += [
        "",
        "Handoff correction: the hazcam extrinsic off by 1 deg / 2 cm, the body cloud "
        'registered onto the mast cloud (`method="auto"`), target pixel error in the '
        "1024x1024 fish-eye image:",
        "",
        "| runs | ok | target error before, px (median) | after, px (median / max) "
        "| median ms | fitness (median) | inlier RMSE, mm (median) |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {len(handoff)} | {int(sum(h['ok'] for h in handoff))} "
        f"| {med([h['before'] for h in handoff]):.1f} "
        f"| {med([h['after'] for h in handoff]):.2f} / {max(h['after'] for h in handoff):.2f} "
        f"| {med([h['ms'] for h in handoff]):.0f} "
        f"| {med([h['fitness'] for h in handoff]):.3f} "
        f"| {med([h['rmse'] for h in handoff]):.1f} |",
        "",
        "Target: the whole handoff under 2 s with registration (issue 6), i.e. registration "
        "within about 1.5 s beside stereo, reprojection and matching (0.5 s); recovery of a "
        "2 deg / 5 cm offset to < 0.1 deg / 5 mm. The 2 cm rows show why the default voxel "
        "is 1 cm: voxel centroids bias the optimum by a few hundredths of a degree. "
        "The poor-prior rows are global (FPFH + RANSAC on 4 cm voxels, then point-to-plane ICP); "
        "`auto` runs the global search only when the prior looks poor.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--traverses", default="demo,seed01,seed02")
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--output", type=Path, default=Path("docs/benchmarks.md"))
    args = ap.parse_args()
    body = bench(args.traverses.split(","), args.trials, args.seed)
    print(body)
    if str(args.output) != "-":
        _sections.write_section(
            args.output, "registration", body, title="Point-cloud registration",
            command=".venv/bin/python bench/bench_registration.py",
        )  # fmt: skip


if __name__ == "__main__":
    main()
