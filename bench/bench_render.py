"""Benchmark: simulator render time per 1024x1024 image on one core, stage by stage.

Builds the default field (:class:`rovertrack.sim.terrain.TerrainConfig`: 20 x 20 m at 2 cm,
Viking 1 rock abundance, far field to 3x the size), then renders the default rig's
``mast_left`` (CAHVOR) and ``hazcam_front_left`` (CAHVORE fish-eye) at 1024x1024 from the
field's centre. One core: Open3D's scene is built and cast with ``nthreads=1``
(``RenderConfig(threads=1)``), OpenCV runs one thread and BLAS is limited to one thread (set
before numpy is imported). Each stage is the median over the repeats (the machine is shared
and noisy); the pixel rays are unprojected on a camera's first render only (reported apart).

Target (issue 4): under 1 s per 1024x1024 image on one core.

Usage::

    .venv/bin/python bench/bench_render.py [--repeat K] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import _sections  # noqa: E402  (bench/_sections.py: the section writer of bench_camera_models)
import numpy as np  # noqa: E402

from rovertrack.geometry import make_T  # noqa: E402
from rovertrack.sim.render import RenderConfig, Renderer  # noqa: E402
from rovertrack.sim.rover import default_rig  # noqa: E402
from rovertrack.sim.terrain import TerrainConfig, make_terrain  # noqa: E402

SECTION = "render"
STAGES = (
    ("rays", "ray setup"),
    ("cast", "ray cast"),
    ("shadows", "shadows"),
    ("shading", "texture + shading"),
    ("noise", "noise"),
)
CAMERAS: tuple[tuple[str, str, dict[str, float]], ...] = (
    ("mast_left", "CAHVOR", {"pan": 0.3, "tilt": -0.35}),
    ("hazcam_front_left", "CAHVORE", {}),
)


def _median_s(fn: Any, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(repeat: int) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    cfg = TerrainConfig()
    terrain_s = _median_s(
        lambda: make_terrain(cfg, np.random.default_rng(0), clear_points_xy=[0.0, 0.0]),
        max(1, repeat // 2),
    )
    terrain = make_terrain(cfg, np.random.default_rng(0), clear_points_xy=[0.0, 0.0])
    render_cfg = RenderConfig(threads=1)
    build_s = _median_s(lambda: Renderer(terrain, render_cfg), max(1, repeat // 2))
    renderer = Renderer(terrain, render_cfg)
    rig = default_rig()
    T_world_from_rover = make_T(np.eye(3), [0.0, 0.0, float(terrain.ground_z([0.0, 0.0]))])
    rows = []
    for name, kind, joints in CAMERAS:
        cam = rig.cameras[name]
        T = T_world_from_rover @ rig.T_from_camera(name, "rover", joints)
        first: dict[str, float] = {}
        out = renderer.render(cam, T, rng=np.random.default_rng(0), timings=first)
        samples: dict[str, list[float]] = {key: [] for key, _ in STAGES}
        samples["total"] = []
        for k in range(repeat):
            timings: dict[str, float] = {}
            t0 = time.perf_counter()
            renderer.render(cam, T, rng=np.random.default_rng(k), timings=timings)
            samples["total"].append(time.perf_counter() - t0)
            for key, _ in STAGES:
                samples[key].append(timings[key])
        row: dict[str, Any] = {
            "camera": f"{name} ({kind})",
            "size": f"{cam.width}x{cam.height}",
            "hit": float(np.mean(out.material >= 0)),
            "unproject_s": first["rays"],
        }
        row.update({key: statistics.median(v) for key, v in samples.items()})
        row["min_total"] = min(samples["total"])
        rows.append(row)
    return {
        "terrain_s": terrain_s,
        "build_s": build_s,
        "triangles": len(terrain.triangles),
        "rocks": len(terrain.rocks),
        "rows": rows,
        "repeat": repeat,
    }


def table(res: dict[str, Any]) -> str:
    def ms(x: float) -> str:
        return f"{1000.0 * x:.0f}"

    lines = [
        f"Rendering on one core (Open3D RaycastingScene with nthreads=1, OpenCV and BLAS one "
        f"thread), median of {res['repeat']} renders, ms. Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}, numpy {np.__version__}.",
        "",
        "| camera | size | pixels hit | "
        + " | ".join(label for _, label in STAGES)
        + " | total | fastest total | first render: unproject rays |",
        "|---|---|---:|" + "---:|" * len(STAGES) + "---:|---:|---:|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['camera']} | {r['size']} | {100 * r['hit']:.0f} % | "
            + " | ".join(ms(r[key]) for key, _ in STAGES)
            + f" | {ms(r['total'])} | {ms(r['min_total'])} | {ms(r['unproject_s'])} |"
        )
    lines += [
        "",
        f"Scene: default 20 x 20 m field at 2 cm with a far field to 60 x 60 m, "
        f"{res['rocks']:,} rocks, {res['triangles']:,} triangles. Terrain generation "
        f"{res['terrain_s']:.2f} s; scene build (BVH, texture pyramids, one thread) "
        f"{res['build_s']:.2f} s.",
        "",
        "Target: under 1 s per 1024x1024 image on one core. The pixel rays of a camera model "
        "are unprojected once (first render) and cached; the stages are the world transform of "
        "the rays, the primary cast with normals, the shadow rays, the albedo (trilinear mip "
        "sampling of four photo layers, blend noise, triplanar rocks) with Lambertian shading and "
        "sky, and Poisson + read noise with 12-bit quantisation.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    body = table(run(args.repeat))
    _sections.publish(
        body,
        args.output,
        SECTION,
        title="Rendering",
        command=".venv/bin/python bench/bench_render.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
