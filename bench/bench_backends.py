"""Benchmark: targets per second of one tracking update over K targets, numpy vs torch backends.

A 1024x1024 textured image (scikit-image's gravel, upsampled, 12-bit-like noise) and a second
one made from it by ``cv2.warpAffine`` with a random affine warp (up to 1 deg rotation, 4 %
scale, 1 % shear, 30 px shift) and fresh noise; K targets (1, 8, 64, 256) on a jittered grid.
The templates are cut once on the first image (not timed): per target a 29x29 crop of level 2
(the coarse template's source) and the tracker's three affine templates (13x13, 17x17, 21x21,
2 levels; ``TrackerParams``). One update, timed, is what the tracker does per image for every
target: the second image's pyramid (3 levels), the coarse templates resampled through the
predicted warp (``warp_templates``), the NCC search at level 2 in a window of +-40 px (level 0)
around a prediction 3 px off the truth, and affine Lucas-Kanade of each template size from the
NCC answer. Times are medians over ``--repeat`` updates (wall clock and process CPU time) after
one warm-up; ``x numpy`` is the throughput ratio to the numpy backend at the same K. Accuracy:
the median corner error of the 21x21 warp against the true warp, and the largest difference
of a backend's warps from numpy's (level-0 px). OpenCV, BLAS and torch use ``--threads``
threads (default 1: a shared machine's cores are not free).

Usage::

    .venv/bin/python bench/bench_backends.py [--targets 1 8 64 256] [--repeat R] \
        [--threads N] [--seed S] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import os
import sys

_THREADS = "1"
for _i, _arg in enumerate(sys.argv):
    if _arg == "--threads" and _i + 1 < len(sys.argv):
        _THREADS = sys.argv[_i + 1]
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, _THREADS)

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import _sections  # noqa: E402  # the markdown section writer shared by the benchmarks
import cv2  # noqa: E402
import numpy as np  # noqa: E402
import skimage.data  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rovertrack.tracking.backends import get_backend  # noqa: E402
from rovertrack.tracking.lk import AffineTemplate, make_template  # noqa: E402
from rovertrack.tracking.params import TrackerParams  # noqa: E402
from rovertrack.tracking.pyramid import build_pyramid, from_level, to_level  # noqa: E402

SIZE = 1024
LEVELS = 3
_P = TrackerParams()
NCC_LEVEL = _P.ncc_level
NCC_HALF = max(2, round(_P.ncc_template_half_px / 2**NCC_LEVEL))  # level-2 px
SOURCE_HALF = NCC_HALF + 8  # the coarse template's source crop, level-2 px
LK_HALVES = _P.lk_template_half_px
WINDOW_HALF = 40.0  # level-0 px
PREDICTION_SIGMA = 3.0  # level-0 px


def scene(rng: np.random.Generator, k: int) -> dict[str, Any]:
    """Both images, K target centres in the first, the true warp of the second."""
    tex = np.asarray(skimage.data.gravel(), dtype=np.float32) / 255.0
    base = cv2.resize(tex, (SIZE, SIZE), interpolation=cv2.INTER_CUBIC)
    c0 = np.array([SIZE / 2, SIZE / 2])
    a = np.deg2rad(rng.uniform(-1.0, 1.0))
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    A = rng.uniform(0.98, 1.04) * R @ np.array([[1.0, rng.uniform(-0.01, 0.01)], [0.0, 1.0]])
    M = np.column_stack([A, c0 + rng.uniform(-30.0, 30.0, 2) - A @ c0])
    second = cv2.warpAffine(base, M, (SIZE, SIZE), flags=cv2.INTER_CUBIC)
    noise = 0.002
    first = base + np.asarray(rng.normal(0.0, noise, base.shape), dtype=np.float32)
    second = second + np.asarray(rng.normal(0.0, noise, base.shape), dtype=np.float32)
    n = int(np.ceil(np.sqrt(k)))
    lo, hi = 110.0, SIZE - 110.0
    step = (hi - lo) / max(n - 1, 1)
    grid = np.array([(lo + i * step, lo + j * step) for j in range(n) for i in range(n)])[:k]
    pts = grid + rng.uniform(-0.3, 0.3, grid.shape) * (step if n > 1 else 0.0)
    pts = np.clip(pts, lo, hi)
    return {"first": first, "second": second.astype(np.float32), "points": pts, "M": M}


def prepare(s: dict[str, Any]) -> dict[str, Any]:
    """What is cut once per target on the first image (untimed)."""
    first, pts = s["first"], s["points"]
    lv = build_pyramid(first, LEVELS)[0][NCC_LEVEL]
    ck = to_level(pts, NCC_LEVEL)
    base = np.rint(ck).astype(int)
    h = SOURCE_HALF
    sources = [lv[v - h : v + h + 1, u - h : u + h + 1] for u, v in base]
    # Template pixel x -> source pixel: the target's sub-pixel centre at the template's centre.
    centre_in_source = ck - base + h
    maps = np.stack([np.hstack([np.eye(2), (c - NCC_HALF)[:, None]]) for c in centre_in_source])
    lk = [[make_template(first, p, hh, levels=_P.lk_levels) for p in pts] for hh in LK_HALVES]
    A, t = s["M"][:, :2], s["M"][:, 2]
    truth = [np.column_stack([A, A @ p + t]) for p in pts]
    rng = np.random.default_rng(len(pts))
    pred = np.array([w[:, 2] for w in truth]) + rng.normal(0.0, PREDICTION_SIGMA, pts.shape)
    return {"sources": sources, "maps": maps, "lk": lk, "truth": truth, "pred": pred}


def update(
    backend: Any,
    s: dict[str, Any],
    prep: dict[str, Any],
    stages: dict[str, list[float]] | None = None,
) -> list[list[Any]]:
    """One update for every target: pyramid, template warps, NCC, LK per template size
    (``stages``: each stage's process CPU seconds are appended to it)."""
    clock = [time.process_time()]

    def lap(name: str) -> None:
        now = time.process_time()
        if stages is not None:
            stages.setdefault(name, []).append(now - clock[0])
        clock[0] = now

    pyr = backend.pyramid(s["second"], LEVELS)
    lap("pyramid")
    valid = [np.ones(src.shape, bool) for src in prep["sources"]]
    n = 2 * NCC_HALF + 1
    tpl, tmask = backend.warp_templates(prep["sources"], valid, prep["maps"], n)
    lap("template warps")
    half = (WINDOW_HALF / 2**NCC_LEVEL,) * 2
    matches = backend.ncc_search(
        pyr, NCC_LEVEL, tpl, to_level(prep["pred"], NCC_LEVEL), half, template_masks=tmask
    )
    lap("NCC")
    ok = [i for i, m in enumerate(matches) if m.ok]
    w0 = np.stack(
        [np.hstack([np.eye(2), from_level(matches[i].pixel, NCC_LEVEL)[:, None]]) for i in ok]
    )
    sets: list[list[AffineTemplate]] = [[tpls[i] for i in ok] for tpls in prep["lk"]]
    out = backend.track_affine_sets(sets, pyr, w0, max_iterations=_P.lk_max_iterations)
    lap(f"LK ({len(LK_HALVES)} sizes)")
    return [ok, *out]


def corner_error(warp: np.ndarray, truth: np.ndarray, half: int) -> float:
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], float)
    d = corners @ (warp[:, :2] - truth[:, :2]).T + (warp[:, 2] - truth[:, 2])
    return float(np.linalg.norm(d, axis=1).max())


def timed(fns: list[Callable[[], Any]], repeat: int) -> list[tuple[float, float, Any]]:
    """Per function: median wall and CPU milliseconds of ``repeat`` calls after one warm-up,
    and a result. The functions take turns (A B A B ...), so that a shared machine's changing
    load falls on all of them alike."""
    outs = [fn() for fn in fns]
    wall: list[list[float]] = [[] for _ in fns]
    cpu: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[i].append(time.perf_counter() - t0)
            cpu[i].append(time.process_time() - c0)
    return [
        (1e3 * statistics.median(w), 1e3 * statistics.median(c), o)
        for w, c, o in zip(wall, cpu, outs, strict=True)
    ]


def backends(threads: int) -> list[tuple[str, Any]]:
    """(device name, backend): numpy, torch on the CPU, torch on CUDA where there is one."""
    import torch

    torch.set_num_threads(threads)
    cpu = platform.processor() or platform.machine()
    out: list[tuple[str, Any]] = [
        (f"CPU ({cpu}), {threads} thread(s)", get_backend("numpy")),
        (f"CPU ({cpu}), {threads} thread(s)", get_backend("torch", device="cpu")),
    ]
    if torch.cuda.is_available():
        name = torch.cuda.get_device_name(0)
        out.append((f"CUDA ({name})", get_backend("torch", device="cuda")))
    return out


def bench(targets: list[int], repeat: int, threads: int, seed: int) -> str:
    import torch

    cv2.setNumThreads(threads)
    rows: list[str] = []
    stage_rows: list[str] = []
    stage_names: list[str] = []
    for k in targets:
        s = scene(np.random.default_rng(seed), k)
        prep = prepare(s)
        nan = float("nan")
        pairs = backends(threads)

        def run(b: Any, s: dict[str, Any] = s, prep: dict[str, Any] = prep) -> Any:
            out = update(b, s, prep)
            if b.name == "torch" and b.device.type == "cuda":
                torch.cuda.synchronize()
            return out

        results = timed([partial(run, b) for _, b in pairs], repeat)
        (_, _, ref) = results[0]
        base_rate, base_cpu = k / (results[0][0] / 1e3), k / (results[0][1] / 1e3)
        for (device, b), (wall, cpu, out) in zip(pairs, results, strict=True):
            ok, lk = out[0], out[1:]
            rate, cpu_rate = k / (wall / 1e3), k / (cpu / 1e3)
            big = lk[-1]
            errs = [
                corner_error(r.warp, prep["truth"][i], LK_HALVES[-1])
                for i, r in zip(ok, big, strict=True)
                if r.ok
            ]
            diff = nan
            if ref[0] == ok:
                diff = max(
                    (
                        corner_error(g.warp, r.warp, h)
                        for h, gs, rs in zip(LK_HALVES, lk, ref[1:], strict=True)
                        for g, r in zip(gs, rs, strict=True)
                    ),
                    default=0.0,
                )
            name = b.name if b.name == "numpy" else f"torch {str(b.dtype)[6:]}"
            err = statistics.median(errs) if errs else nan
            rows.append(
                f"| {k} | {name} | {device} | {wall:.1f} | {rate:,.0f} | {rate / base_rate:.2f} "
                f"| {cpu:.1f} | {cpu_rate / base_cpu:.2f} | {len(ok)}/{k} "
                f"| {sum(r.ok for r in big)} | {err:.3f} | {diff:.4f} |"
            )
            print(rows[-1], file=sys.stderr)
        # Where the time goes: each stage's median CPU time, the backends taking turns.
        stages: list[dict[str, list[float]]] = [{} for _ in pairs]
        for _ in range(repeat):
            for (_, b), st in zip(pairs, stages, strict=True):
                update(b, s, prep, st)
        for (_, b), st in zip(pairs, stages, strict=True):
            name = b.name if b.name == "numpy" else f"torch {str(b.dtype)[6:]}"
            cells = " | ".join(f"{1e3 * statistics.median(v):.1f}" for v in st.values())
            stage_rows.append(f"| {k} | {name} | {cells} |")
            stage_names = list(st)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    head = (
        f"One update = pyramid + template warps + NCC + affine LK ({len(LK_HALVES)} template "
        f"sizes) for every target of a {SIZE}x{SIZE} image; median of {repeat} updates. "
        f"torch {torch.__version__}, numpy {np.__version__}, OpenCV {cv2.__version__}, "
        f"{os.cpu_count()} cores, load average {load:.1f} when it ended.\n\n"
        "| targets | backend | device | ms / update | targets / s | x numpy | CPU ms "
        "| x numpy (CPU) | NCC ok | LK ok | LK error, median (px) | max diff. from numpy (px) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    stages_head = (
        "\n\nCPU milliseconds per stage of one update (medians):\n\n"
        f"| targets | backend | {' | '.join(stage_names)} |\n"
        f"|---|---|{'---|' * len(stage_names)}\n"
    )
    return head + "\n".join(rows) + stages_head + "\n".join(stage_rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--repeat", type=int, default=7, help="updates timed per K and backend")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads (OpenCV, torch)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    body = bench(args.targets, args.repeat, args.threads, args.seed)
    _sections.publish(
        body,
        args.output,
        "backends",
        title="Many targets in one image: numpy and torch backends",
        command=".venv/bin/python bench/bench_backends.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
