"""Benchmark: the tracker's core stages on 1024x1024 images, one core.

A 1024x1024 textured image (scikit-image's gravel, upsampled, with 12-bit-like noise) and a
second one made from it by ``cv2.warpAffine`` with a random affine warp (up to 1 deg rotation,
up to 4 % scale, 1 % shear) and a shift of up to 60 px, with fresh noise. Per trial:
:func:`build_pyramid` (3 levels) of the new image; :func:`ncc_search` at level 2 of a 49x49
(level-0) template over a 400x400 and an 800x800 level-0 window, without and with an image mask
(5 % of the pixels masked at random blocks, so the masked path runs); :func:`make_template`;
:func:`track_affine` from the NCC answer for the tracker's template sizes and levels
(``TrackerParams``: 13x13, 17x17 and 21x21, 2 levels), affine, without and with masks, and
with the steps weighted by Tukey's biweight (``robust=4.685``, ``lk_robust``); then the fine
stage's match (its 13x13 template at level 0, translation only, from the 21x21 answer moved by
0.4 px), by least squares and by the biweight (``lk_fine_robust``). Times are the
median (and p90) over trials of the median of repeated calls, milliseconds; OpenCV and BLAS are
limited to one thread. The accuracy column is the largest template-corner error of the final
warp against the true warp (level-0 px).

Usage::

    .venv/bin/python bench/bench_lk.py [--trials N] [--repeat R] [--seed S] \
        [--output docs/benchmarks.md]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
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

from rovertrack.tracking.lk import make_template, track_affine  # noqa: E402
from rovertrack.tracking.ncc import ncc_search  # noqa: E402
from rovertrack.tracking.params import TrackerParams  # noqa: E402
from rovertrack.tracking.pyramid import build_pyramid, from_level, to_level  # noqa: E402

SIZE = 1024
LEVELS = 3  # of the image pyramid (the coarse NCC's level 2)
_DEFAULTS = TrackerParams()
NCC_LEVEL = _DEFAULTS.ncc_level
NCC_HALF = _DEFAULTS.ncc_template_half_px  # level-0 px
LK_HALVES = _DEFAULTS.lk_template_half_px
LK_LEVELS = _DEFAULTS.lk_levels
FINE_HALF = _DEFAULTS.lk_fine_half_px
BIWEIGHT = 4.685


def machine() -> str:
    return (
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(one used), Python {platform.python_version()}, numpy {np.__version__}, "
        f"OpenCV {cv2.__version__}."
    )


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Median milliseconds of ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times), out


def corner_error(warp: np.ndarray, truth: np.ndarray, half: int) -> float:
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], float)
    d = corners @ (warp[:, :2] - truth[:, :2]).T + (warp[:, 2] - truth[:, 2])
    return float(np.linalg.norm(d, axis=1).max())


def scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """First image, second image, target centre in the first, the true warp of a template."""
    tex = np.asarray(skimage.data.gravel(), dtype=np.float32) / 255.0
    base = cv2.resize(tex, (SIZE, SIZE), interpolation=cv2.INTER_CUBIC)
    c = rng.uniform(300.0, 724.0, 2)
    a = np.deg2rad(rng.uniform(-1.0, 1.0))
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    A = rng.uniform(0.98, 1.04) * R @ np.array([[1.0, rng.uniform(-0.01, 0.01)], [0.0, 1.0]])
    shift = rng.uniform(-60.0, 60.0, 2)
    M = np.column_stack([A, c + shift - A @ c])
    second = cv2.warpAffine(base, M, (SIZE, SIZE), flags=cv2.INTER_CUBIC)
    first = base + np.asarray(rng.normal(0.0, 0.002, base.shape), dtype=np.float32)
    second = second + np.asarray(rng.normal(0.0, 0.002, base.shape), dtype=np.float32)
    truth = np.column_stack([A, A @ c + M[:, 2]])
    return first, second.astype(np.float32), c, truth


def random_mask(rng: np.random.Generator) -> np.ndarray:
    mask = np.ones((SIZE, SIZE), bool)
    for _ in range(50):  # 50 blocks of 32x32: ~5 % of the pixels
        u, v = rng.integers(0, SIZE - 32, 2)
        mask[v : v + 32, u : u + 32] = False
    return mask


def bench(trials: int, repeat: int, seed: int) -> str:
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    rows: dict[str, list[float]] = {}
    errors: dict[str, list[float]] = {}
    iterations: dict[str, list[int]] = {}
    failures: dict[str, int] = {}

    def add(name: str, ms: float) -> None:
        rows.setdefault(name, []).append(ms)

    for _ in range(trials):
        first, second, c, truth = scene(rng)
        mask = random_mask(rng)
        mask[int(truth[1, 2]) - 40 : int(truth[1, 2]) + 40, :] = True  # keep the target clear
        ms, (pyr, _) = timed(partial(build_pyramid, second, LEVELS), repeat)
        add("build_pyramid, 3 levels", ms)
        ms, (_, mpmasks) = timed(partial(build_pyramid, second, LEVELS, mask=mask), repeat)
        add("build_pyramid, 3 levels, with a mask", ms)
        first_pyr, _ = build_pyramid(first, LEVELS)
        ck = to_level(c, NCC_LEVEL)
        hk = NCC_HALF >> NCC_LEVEL
        u, v = np.round(ck).astype(int)
        tpl = first_pyr[NCC_LEVEL][v - hk : v + hk + 1, u - hk : u + hk + 1]
        centre = np.round(ck)  # the template's centre pixel at level 2
        match = None
        for window in (400, 800):
            half = (window / 2 / 2**NCC_LEVEL,) * 2
            for masked in (False, True):
                mk = mpmasks[NCC_LEVEL] if masked else None
                search = partial(ncc_search, pyr[NCC_LEVEL], tpl, centre, half, image_mask=mk)
                ms, m = timed(search, repeat)
                name = f"ncc_search, level 2, {window}x{window} window" + (
                    ", masked" if masked else ""
                )
                add(name, ms)
                if not m.ok:
                    failures[name] = failures.get(name, 0) + 1
                elif window == 400 and not masked:
                    match = m
        if match is None:
            continue
        # the NCC answer: the level-2 template centre, back at level 0, shifted by the offset of
        # the sub-pixel target centre from that pixel
        p0 = from_level(match.pixel, NCC_LEVEL) + (c - from_level(np.round(ck), NCC_LEVEL))
        errors.setdefault("ncc_search, level 2, 400x400 window", []).append(
            float(np.hypot(*(p0 - truth[:, 2])))
        )
        warp0 = np.column_stack([np.eye(2), p0])
        lv = f"{LK_LEVELS} levels"
        last = None
        for h in LK_HALVES:
            n = f"{2 * h + 1}x{2 * h + 1}"
            ms, tmpl = timed(partial(make_template, first, c, h, levels=LK_LEVELS), repeat)
            add(f"make_template, {n}, {lv} (once per template)", ms)
            for variant, kw in (
                ("", {}),
                (", masked", {"masks": mpmasks}),
                (f", biweight {BIWEIGHT}", {"robust": BIWEIGHT}),
            ):
                ms, res = timed(partial(track_affine, tmpl, pyr, warp0, **kw), repeat)
                name = f"track_affine, {n}, {lv}{variant}"
                add(name, ms)
                iterations.setdefault(name, []).append(res.iterations)
                if res.ok:
                    errors.setdefault(name, []).append(corner_error(res.warp, truth, h))
                    if not variant:  # the fine match starts from the plain answer
                        last = res.warp
                else:
                    failures[name] = failures.get(name, 0) + 1
        if last is None or FINE_HALF == 0:
            continue
        n = f"{2 * FINE_HALF + 1}x{2 * FINE_HALF + 1}"
        fine = make_template(first, c, FINE_HALF, levels=1)
        start = np.array(last, dtype=np.float64)
        start[:, 2] += (
            0.4 * np.cos(rng.uniform(0, 2 * np.pi)),
            0.4 * np.sin(rng.uniform(0, 2 * np.pi)),
        )
        for variant, c_rob in (("least squares", 0.0), (f"biweight {BIWEIGHT}", BIWEIGHT)):
            match = partial(track_affine, fine, pyr[:1], start, affine=False, robust=c_rob)
            ms, res = timed(match, repeat)
            name = f"fine match, {n}, level 0, translation, {variant}"
            add(name, ms)
            iterations.setdefault(name, []).append(res.iterations)
            if res.ok:
                # translation only: the error of the template's centre
                errors.setdefault(name, []).append(float(np.hypot(*(res.warp[:, 2] - truth[:, 2]))))
            else:
                failures[name] = failures.get(name, 0) + 1

    lines = [
        f"The tracker's core stages on 1024x1024 images, {trials} random warps, each call "
        f"repeated {repeat} times. ncc_search: a 49x49 level-0 template (13x13 at level 2) "
        f"over the window of candidate centres given (level-0 px). track_affine starts from "
        f"the 400x400 NCC answer with A = I. Errors: ncc_search, the distance of its answer "
        f"from the truth; track_affine, the largest template-corner error (level-0 px). "
        f"{machine()}",
        "",
        "| stage | median (ms) | p90 (ms) | iterations (median) | error median (px) "
        "| error max (px) | failures |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, times in rows.items():
        err = errors.get(name)
        it = iterations.get(name)
        lines.append(
            f"| {name} | {statistics.median(times):.2f} | {np.percentile(times, 90):.2f} "
            f"| {'' if not it else f'{statistics.median(it):.0f}'} "
            f"| {'' if not err else f'{statistics.median(err):.3f}'} "
            f"| {'' if not err else f'{max(err):.3f}'} "
            f"| {failures.get(name, 0)}/{len(times)} |"
        )
    total = (
        statistics.median(rows["build_pyramid, 3 levels"])
        + statistics.median(rows["ncc_search, level 2, 400x400 window"])
        + sum(
            statistics.median(rows[f"track_affine, {2 * h + 1}x{2 * h + 1}, {LK_LEVELS} levels"])
            for h in LK_HALVES
        )
    )
    lines += [
        "",
        f"One update's core without masks (pyramid + 400x400 NCC + the {len(LK_HALVES)} LK "
        f"templates, least squares): {total:.1f} ms; the tracker's update adds the fine stage "
        "(forward and backward), the crop's normalisation and, at a re-anchor, new templates "
        "and their relief (docs/benchmarks.md, Tracking).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="random warps")
    parser.add_argument("--repeat", type=int, default=15, help="calls timed per trial")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    body = bench(args.trials, args.repeat, args.seed)
    _sections.publish(
        body,
        args.output,
        "tracking_core",
        title="Tracking core (NCC, pyramid, affine Lucas-Kanade)",
        command=".venv/bin/python bench/bench_lk.py",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
