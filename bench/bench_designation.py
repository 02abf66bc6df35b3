"""Benchmark: designation 3D error against range, on the simulator's rendered stereo pairs.

The default field (20 x 20 m, Viking 1 rocks) and the default rover at 1024x1024: at each range
bin, random left-mast pixels whose true range (the rendered range map) falls in the bin are
designated: the mast is pointed with exact pointing so that a random ground or rock point lands
up to 300 px from the image centre, both mast images are rendered with sensor noise, and
:func:`rovertrack.pointing.designate` matches the pixel along the epipolar line and
triangulates it with the models at the true joints (a perfectly calibrated rover). The truth is
the left pixel's ray at its rendered range. Reported: success rate, 3D error, range error, and
the predicted range sigma (0.3 px matching error) for comparison.

Usage::

    .venv/bin/python bench/bench_designation.py [--per-bin N] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import _sections
import numpy as np

from rovertrack.geometry import apply, invert
from rovertrack.pointing import designate, point_camera
from rovertrack.sim.motion import pose_on_ground
from rovertrack.sim.render import RenderConfig, Renderer
from rovertrack.sim.rover import default_rig
from rovertrack.sim.terrain import TerrainConfig, make_terrain

SECTION = "designation_sim"
BINS = ((1.5, 3.0), (3.0, 6.0), (6.0, 10.0), (10.0, 15.0))


def run(per_bin: int, seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    start = np.array([-8.0, 0.0])
    terrain = make_terrain(TerrainConfig(), rng, clear_points_xy=start[None, :])
    renderer = Renderer(terrain, RenderConfig())
    rig = default_rig()
    T_wr = pose_on_ground(terrain.ground_z, start, 0.0)
    left_cam, right_cam = rig.cameras["mast_left"], rig.cameras["mast_right"]
    w, h = left_cam.image_size
    rows = []
    for lo, hi in BINS:
        errs, rerrs, sigmas, ok, tried = [], [], [], 0, 0
        while tried < per_bin:
            # A ground point in the bin, ahead within +-25 deg; aim the mast near it.
            r_aim = rng.uniform(lo, hi)
            bearing = rng.uniform(-0.45, 0.45)
            xy = start + r_aim * np.array([np.cos(bearing), np.sin(bearing)])
            aim = np.array([xy[0], xy[1], float(terrain.ground_z(xy[None, :])[0])])
            offset = rng.uniform(-300, 300, size=2)
            res = point_camera(
                rig,
                "mast_left",
                apply(invert(T_wr), aim),
                pixel=np.array([(w - 1) / 2, (h - 1) / 2]) + offset,
            )
            if res.status != "ok":
                continue
            joints = res.joints()
            T_l = T_wr @ rig.T_from_camera("mast_left", joints=joints)
            T_r = T_wr @ rig.T_from_camera("mast_right", joints=joints)
            left = renderer.render(left_cam, T_l, rng=rng)
            right = renderer.render(right_cam, T_r, rng=rng)
            # Designate a pixel near the aim point whose true range lies in the bin.
            u, v = np.rint(np.array([(w - 1) / 2, (h - 1) / 2]) + offset).astype(int)
            rng_true = float(left.range_m[v, u])
            if not (lo <= rng_true < hi) or not np.isfinite(rng_true):
                continue
            tried += 1
            l_rover = rig.camera_in("mast_left", joints=joints)
            r_rover = rig.camera_in("mast_right", joints=joints)
            o, d = l_rover.unproject(np.array([u, v], dtype=float))
            truth = o + rng_true * d
            scale = float(2**12 - 1)
            des = designate(
                left.image / scale, right.image / scale, l_rover, r_rover, [float(u), float(v)]
            )
            if des.status != "ok":
                continue
            ok += 1
            errs.append(float(np.linalg.norm(des.point_rover - truth)))
            rerrs.append(abs(des.range_m - rng_true))
            sigmas.append(des.range_sigma_m)
        rows.append(
            {
                "lo": lo,
                "hi": hi,
                "n": tried,
                "ok": ok,
                "err_med": statistics.median(errs) if errs else float("nan"),
                "err_p90": float(np.percentile(errs, 90)) if errs else float("nan"),
                "rerr_med": statistics.median(rerrs) if rerrs else float("nan"),
                "sigma_med": statistics.median(sigmas) if sigmas else float("nan"),
            }
        )
        print(rows[-1], file=sys.stderr)
    return rows


def table(rows: list[dict[str, float]], seconds: float) -> str:
    lines = [
        "Designation on the simulator's rendered 1024x1024 mast pairs (default field and rig, "
        "sensor noise on, models at the true joints), 3D error against the rendered truth.",
        "",
        "| true range | targets | matched | 3D error, median | 3D error, p90 | range error, "
        "median | predicted range sigma, median |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['lo']:g}-{r['hi']:g} m | {r['n']:.0f} | {100 * r['ok'] / r['n']:.0f} % | "
            f"{100 * r['err_med']:.1f} cm | {100 * r['err_p90']:.1f} cm | "
            f"{100 * r['rerr_med']:.1f} cm | {100 * r['sigma_med']:.1f} cm |"
        )
    lines += [
        "",
        f"Total {seconds:.0f} s (two renders per target). The predicted sigma is first order for "
        "0.3 px matching error; the range error should mostly stay within it (about 68 % of "
        "targets within 1 sigma if 0.3 px is the true matching error).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-bin", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    body = table(run(args.per_bin, args.seed), time.perf_counter() - t0)
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Designation on simulated traverses",
        command=".venv/bin/python bench/bench_designation.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
