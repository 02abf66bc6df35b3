"""Benchmark: rovertrack, CSRT and ncc_magnify on a test family no default was chosen on.

A test family (bench/_traverses.py ``test_family``; docs/test-families.md has the record and
the rule) is drawn from the simulator's ``field`` preset with seeds far from the tuning ones.
Every traverse is simulated once into the bench cache, then each method is run on it by the
runner a user gets (:func:`rovertrack.pipeline.traverse_run.run_traverse`: frames.csv with the
surface offsets, metrics.json, overlays) with the same predictions, jobs in spawned processes
(one thread each). ``--with-tuning`` runs the same methods on the tuning set's demo + 10 seeds
and prints their figures beside the family's: a headline never comes without its tuning figure.
Never tune anything on a test family: once it has chosen something it is tuning.

Usage::

    .venv/bin/python bench/bench_test_family.py [--test-offset K] [--n 20] [--size 1024] \\
        [--methods rovertrack,csrt,ncc_magnify] [--jobs 2] [--with-tuning] \\
        [--plot docs/test_family_error_vs_range.png] [--overlay docs/test_family_overlay.jpg] \\
        [--resume] [--from-results RESULTS_JSON] [--output docs/benchmarks.md]

Results go to ``out/bench/test_family/<family>/``: one run folder per method and traverse, and
``results.json`` (what bench/plot_test_family.py draws; ``--from-results`` renders the tables,
picture and overlay from it again without running anything).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402
import numpy as np  # noqa: E402

SECTION = "test_family"
OUT = Path("out/bench/test_family")
METHODS = ("rovertrack", "csrt", "ncc_magnify")
STAGES = ("predict", "pyramid", "ncc", "lk", "relief", "stereo_inputs", "check_3d")
FAILURE_PX = 5.0
_ROW_KEYS = ("frame", "camera", "stop", "stage", "status", "reason", "err_px", "visibility")


def _simulate(name: str) -> tuple[str, str]:
    """Simulate ``name`` if needed: ``(path, "")``, or ``("", why)`` when the simulator raised
    (a family member lost, reported in the tables, not the end of the run)."""
    try:
        return str(_traverses.ensure(name)), ""
    except Exception as err:
        return "", f"{type(err).__name__}: {err}".splitlines()[0]


def _centre(model: Any) -> np.ndarray:
    o, _ = model.unproject([(model.width - 1) / 2.0, (model.height - 1) / 2.0])
    return np.asarray(o, dtype=np.float64).reshape(3)


def _job(args: tuple[str, str, str, bool]) -> dict[str, Any]:
    """Run ``method`` on traverse ``name`` into the family's folder; the rows the tables and
    the picture need, each with the true range from its camera to the target (m)."""
    import cv2

    cv2.setNumThreads(1)
    from rovertrack.datasets import open_traverse
    from rovertrack.pipeline.traverse_run import run_traverse
    from rovertrack.results.frames import read_frames

    name, method, family, resume = args
    path = _traverses.ensure(name)
    out = OUT / family / method / name
    t0 = time.perf_counter()
    cfg = _traverses.config(name)
    scene = {
        "seed": cfg.seed,
        "designation": getattr(cfg.scenario, "designation_kind", ""),
        "sun_elevation_deg": math.degrees(cfg.render.sun_elevation_rad),
        "haze": float(getattr(cfg.render, "haze", 0.0)),
    }
    keep = ("final_err_px", "final_surface_offset_mm", "target_err_rover_mm", "target_err_m")
    try:
        outcome = run_traverse(path, out, name=name, method=method, resume=resume, command=sys.argv)
    except Exception as err:  # a crash is a result of the bench, counted, not its end
        return {
            "traverse": name,
            "method": method,
            "status": "failed",
            "error": f"{type(err).__name__}: {err}".splitlines()[0],
            "metrics": dict.fromkeys(keep),
            "rows": [],
            "scene": scene,
            "seconds": time.perf_counter() - t0,
        }
    seconds = time.perf_counter() - t0
    frames = read_frames(out / "frames.csv")
    rows = []
    with open_traverse(path) as tr:
        target = np.asarray(tr.target_world, dtype=np.float64)
        for f in frames:
            cap = tr.capture(int(f["frame"]), str(f["camera"]))
            centre = _centre(tr.camera_model(cap, "world", which="true"))
            row = {k: f[k] for k in _ROW_KEYS}
            row["offset_mm"] = float(f.get("surface_offset_mm", math.nan))
            row["range_m"] = float(np.linalg.norm(target - centre))
            row["overlay"] = str(out / str(f["overlay"]))
            row |= {s: float(f.get(f"time_{s}_ms", math.nan)) for s in (*STAGES, "total")}
            rows.append(row)
    metrics = outcome.metrics or {}
    return {
        "traverse": name,
        "method": method,
        "status": outcome.status,
        "error": "",
        "metrics": {k: metrics.get(k) for k in keep},
        "rows": rows,
        "scene": scene,
        "seconds": seconds,
    }


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


def _q(values: list[float], q: float) -> float:
    """Percentile ``q`` of ``values`` (NaN when empty). A NaN is an image or traverse without
    an answer and counts as infinite; then the percentile is the next value up (numpy's
    ``higher``), not an interpolation towards infinity."""
    if not values:
        return math.nan
    a = np.array([v if math.isfinite(v) else math.inf for v in values], dtype=np.float64)
    if np.all(np.isfinite(a)):
        return float(np.percentile(a, q))
    return float(np.percentile(a, q, method="higher"))


def _fmt(x: float, digits: int = 2) -> str:
    if math.isnan(x):
        return "-"
    return "inf" if math.isinf(x) else f"{x:.{digits}f}"


def _reasons(rows: list[dict[str, Any]], status: str) -> str:
    c = Counter(str(r["reason"]) or "(none)" for r in rows if r["status"] == status)
    if not c:
        return "0"
    top = ", ".join(f"{k} {v}" for k, v in c.most_common(4))
    more = sum(c.values()) - sum(v for _, v in c.most_common(4))
    return f"{sum(c.values())} ({top}{f', other {more}' if more else ''})"


def _unflagged(r: dict[str, Any]) -> bool:
    """A visible target, an answer more than 5 px off (or none), and the status ``tracked``."""
    good = math.isfinite(r["err_px"]) and r["err_px"] <= FAILURE_PX
    return r["visibility"] == "visible" and r["status"] == "tracked" and not good


def figures(jobs: list[dict[str, Any]]) -> dict[str, Any]:
    """The family figures of one method's jobs (one per traverse), as plain numbers/strings."""
    finals_px = [_num(j["metrics"]["final_err_px"]) for j in jobs]
    finals_mm = [_num(j["metrics"]["final_surface_offset_mm"]) for j in jobs]
    rover_mm = [_num(j["metrics"]["target_err_rover_mm"]) for j in jobs]
    rows = [r for j in jobs for r in j["rows"] if r["reason"] != "designated"]
    answered = [r for r in rows if r["status"] != "lost" and math.isfinite(r["err_px"])]
    mast = [r["err_px"] for r in answered if r["camera"].startswith("mast")]
    body_vis = [
        r for r in rows if not r["camera"].startswith("mast") and r["visibility"] == "visible"
    ]
    body = [r["err_px"] for r in answered if not r["camera"].startswith("mast")]
    unflagged = [r for r in rows if _unflagged(r)]
    reacquired, losses = 0, 0
    for j in jobs:
        m = sorted(
            (r for r in j["rows"] if r["camera"].startswith("mast")), key=lambda r: r["frame"]
        )
        bad = [
            i for i, r in enumerate(m) if r["visibility"] == "visible" and r["status"] != "tracked"
        ]
        if bad:
            losses += 1
            after = m[bad[0] + 1 :]
            reacquired += any(
                r["status"] == "tracked" and math.isfinite(r["err_px"]) and r["err_px"] < FAILURE_PX
                for r in after
            )
    times = {s: [r[s] for r in rows if math.isfinite(r[s])] for s in (*STAGES, "total")}
    failed = [j for j in jobs if j.get("status") == "failed"]
    return {
        "traverses": len(jobs),
        "failed": f"{len(failed)}"
        + (f" ({failed[0]['traverse']}: {failed[0]['error']})" if failed else ""),
        "final_mm": (_q(finals_mm, 50), _q(finals_mm, 95)),
        "final_px": (_q(finals_px, 50), _q(finals_px, 95)),
        "final_under_1": sum(1 for f in finals_px if f < 1.0),
        "rover_mm": (_q(rover_mm, 50), _q(rover_mm, 95)),
        "mast_px": (_q(mast, 50), _q(mast, 95)),
        "body_tracked": sum(r["status"] == "tracked" for r in body_vis) / max(len(body_vis), 1),
        "body_visible": len(body_vis),
        "body_px": (_q(body, 50), _q(body, 95)),
        "unflagged": len(unflagged),
        "unflagged_traverses": sum(
            1 for j in jobs if any(_unflagged(r) for r in j["rows"] if r["reason"] != "designated")
        ),
        "lost": _reasons(rows, "lost"),
        "fallback": _reasons(rows, "fallback"),
        "losses": losses,
        "reacquired": reacquired,
        "time_total": (
            _q(times["total"], 50),
            float(np.mean(times["total"])) if times["total"] else math.nan,
        ),
        "time_stages": {s: _q(times[s], 50) for s in STAGES},
    }


GOALS = {
    "final_mm": "median < 1, p95 < 3",
    "final_px": "median < 1, p95 < 3",
    "mast_px": "median < 0.3",
    "body": ">= 95 %, median < 1",
    "unflagged": "0",
    "time": "median <= 20",
}


def _cells(f: dict[str, Any]) -> dict[str, str]:
    """One column of the per-method table."""
    st = ", ".join(f"{s} {_fmt(v, 1)}" for s, v in f["time_stages"].items())
    return {
        "last mast image on the surface (mm): median / p95": "{} / {}".format(
            *map(_fmt, f["final_mm"])
        ),
        "last mast image (px): median / p95": "{} / {} ({} of {} < 1 px)".format(
            *map(_fmt, f["final_px"]), f["final_under_1"], f["traverses"]
        ),
        "target in the rover frame at the arm stop (mm): median / p95": "{} / {}".format(
            *map(lambda x: _fmt(x, 1), f["rover_mm"])
        ),
        "mast images (px): median / p95": "{} / {}".format(*map(_fmt, f["mast_px"])),
        "body cameras: tracked share of visible images, median (px)": (
            f"{100 * f['body_tracked']:.0f} % of {f['body_visible']}, {_fmt(f['body_px'][0])}"
        ),
        "images > 5 px reported tracked (unflagged)": (
            f"{f['unflagged']} (on {f['unflagged_traverses']} of {f['traverses']} traverses)"
        ),
        "lost (reasons)": f["lost"],
        "fallback (reasons)": f["fallback"],
        "traverses with a mast image lost or fallback / re-acquired after (tracked < 5 px)": (
            f"{f['losses']} / {f['reacquired']}"
        ),
        "time per image, all stages (ms): median / mean": "{} / {}".format(
            *map(lambda x: _fmt(x, 1), f["time_total"])
        ),
        "per stage (ms, medians where it ran)": st,
        "runs that raised (counted as no answer)": f["failed"],
    }


_GOAL_OF = {
    "last mast image on the surface (mm): median / p95": GOALS["final_mm"],
    "last mast image (px): median / p95": GOALS["final_px"],
    "mast images (px): median / p95": GOALS["mast_px"],
    "body cameras: tracked share of visible images, median (px)": GOALS["body"],
    "images > 5 px reported tracked (unflagged)": GOALS["unflagged"],
    "time per image, all stages (ms): median / mean": GOALS["time"],
}


def table(
    family: list[dict[str, Any]],
    tuning: list[dict[str, Any]],
    *,
    label: str,
    headline: bool,
    methods: list[str],
    seconds: float,
    load: tuple[float, float] = (math.nan, math.nan),
    unmade: dict[str, str] | None = None,
) -> str:
    """The markdown of the benchmark: the header, one table per method, one per traverse."""
    names = sorted({j["traverse"] for j in family})
    lines = [
        f"Test family **{label}** ({len(names)} traverses: {names[0]} .. {names[-1]}), "
        f"simulator preset `{_traverses.TEST_PRESET}`; "
        + (
            "a headline family (at least 20 traverses at 1024 px)."
            if headline and len(names) >= 20
            else "**not a headline figure** ("
            + ("other image size" if not headline else f"only {len(names)} traverses, under 20")
            + ")."
        ),
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(shared; load average {load[0]:.1f} at the start, {load[1]:.1f} at the end), one "
        "process per job, one thread each; "
        f"Python {platform.python_version()}. Total {seconds:.0f} s. Every method is run by "
        "`rovertrack run`'s runner on the same predictions; errors against the truth, the "
        "designation image left out. Last mast image: the approach's last (the handoff stop); "
        "a traverse without an answer there counts as infinite. Surface offset: where the "
        "answer's ray meets the true surface, from the target (frames.csv `surface_offset_mm`). "
        "Rover frame: the last verified 3D target against the truth at the last "
        "base-placement image (metrics.json `target_err_rover_mm`). Time: the runner's "
        "`time_total_ms` (every stage, the 3D check, relief correction and rerun included) over "
        "every image; each stage's median is over the images it ran on (a baseline's own update "
        "may be timed under `ncc`).",
    ]
    if unmade:
        said = "; ".join(f"{n}: {why}" for n, why in sorted(unmade.items()))
        lines.append(
            f"**Not simulated** (the simulator raised; left out of the figures, the family's "
            f"count is of those made): {said}."
        )
    if tuning:
        lines.append(
            f"Beside it, tuning traverses ({', '.join(sorted({j['traverse'] for j in tuning}))}: "
            "`demo` preset, 1024 px; the tracking benchmark's demo + 10 seeds when all are "
            "there), same methods, same run: the defaults were chosen on them."
        )
    for m in methods:
        fam = [j for j in family if j["method"] == m]
        if not fam:
            continue
        cells = _cells(figures(fam))
        tun = _cells(figures([j for j in tuning if j["method"] == m])) if tuning else None
        head = "| figure | test family | " + ("tuning (demo + 10) | " if tun else "") + "goal |"
        lines += ["", f"**{m}**", "", head, "|---|---|" + ("---|" if tun else "") + "---|"]
        for k, v in cells.items():
            row = (
                [k, v]
                + ([tun[k]] if tun else [])
                + [_GOAL_OF.get(k, "") if m == "rovertrack" else ""]
            )
            lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Per traverse (last mast image px / mm on the surface; body cameras' median px, - when "
        "none answered; the scene the seed drew):",
        "",
        "| traverse | seed | designation | sun elevation (deg) | haze | "
        + " | ".join(f"{m} last px / mm | {m} body px" for m in methods)
        + " |",
        "|---|---:|---|---:|---:|" + "---:|---:|" * len(methods),
    ]
    by = {(j["traverse"], j["method"]): j for j in family}
    for n in names:
        any_job = next(j for j in family if j["traverse"] == n)
        sc = any_job["scene"]
        row_cells: list[str] = [
            n,
            str(sc["seed"]),
            sc["designation"],
            f"{sc['sun_elevation_deg']:.0f}",
            f"{sc['haze']:.2f}",
        ]
        for m in methods:
            j = by.get((n, m))
            if j is None:
                row_cells += ["", ""]
                continue
            body = [
                r["err_px"]
                for r in j["rows"]
                if not r["camera"].startswith("mast")
                and r["status"] != "lost"
                and math.isfinite(r["err_px"])
            ]
            row_cells += [
                f"{_fmt(_num(j['metrics']['final_err_px']))} / "
                f"{_fmt(_num(j['metrics']['final_surface_offset_mm']))}",
                _fmt(float(np.median(body))) if body else "-",
            ]
        lines.append("| " + " | ".join(row_cells) + " |")
    return "\n".join(lines)


def _overlay(family: list[dict[str, Any]], dest: Path) -> str:
    """Copy rovertrack's last mast image overlay of the traverse with the median last-image
    error (not the best one) to ``dest`` (JPEG or PNG by its suffix); its description."""
    import cv2

    from rovertrack.fileio import atomic_write_bytes

    ours = [j for j in family if j["method"] == "rovertrack"]
    if not ours:
        return ""
    ranked = sorted(
        ours,
        key=lambda j: (
            math.inf if j["metrics"]["final_err_px"] is None else j["metrics"]["final_err_px"]
        ),
    )
    pick = ranked[(len(ranked) - 1) // 2]
    mast = [
        r
        for r in pick["rows"]
        if r["camera"].startswith("mast") and r["stage"] in ("approach", "handoff")
    ]
    if not mast:
        return f"{dest}: not written ({pick['traverse']} has no mast answer to show)"
    row = max(mast, key=lambda r: r["frame"])
    image = cv2.imread(row["overlay"], cv2.IMREAD_COLOR)
    if image is None:
        return ""
    ok, buf = cv2.imencode(dest.suffix or ".png", image, [cv2.IMWRITE_JPEG_QUALITY, 88])
    if not ok:
        return ""
    atomic_write_bytes(dest, buf.tobytes())
    return (
        f"{dest}: rovertrack's last mast image of {pick['traverse']} (frame {row['frame']}, the "
        f"median traverse by last-image error, {_fmt(row['err_px'])} px)"
    )


def _load() -> float:
    """The 1-minute load average (NaN where the platform has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan


def _command(argv: list[str] | None) -> str:
    given = argv if argv is not None else sys.argv[1:]
    return " ".join([".venv/bin/python bench/bench_test_family.py", *given])


def _publish(doc: dict[str, Any], args: argparse.Namespace, argv: list[str] | None) -> None:
    """The tables (printed, and into ``--output``), the picture and the overlay of a run."""
    body = table(
        doc["family"],
        doc["tuning"],
        label=doc["label"],
        headline=doc["headline"],
        methods=doc["methods"],
        seconds=float(doc.get("seconds", math.nan)),
        load=tuple(doc.get("load", (math.nan, math.nan))),
        unmade=doc.get("unmade", {}),
    )
    notes = []
    if args.plot is not None:
        from plot_test_family import plot

        plot(doc, args.plot)
        notes.append(f"picture: {args.plot}")
    if args.overlay is not None:
        notes.append(_overlay(doc["family"], args.overlay))
    command = str(doc.get("command") or _command(argv))
    _sections.publish(
        body, args.output, SECTION, title="Test family (never tuned on)", command=command
    )
    print("\n".join(n for n in notes if n), file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--test-offset", type=int, default=_traverses.newest_offset())
    parser.add_argument("--n", type=int, default=20, help="traverses of the family (20)")
    parser.add_argument("--size", type=int, default=1024, help="image size, px (1024)")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--with-tuning", action="store_true", help="the tuning demo + 10 beside")
    parser.add_argument("--tuning", default=",".join(_traverses.SEEDS), help=argparse.SUPPRESS)
    parser.add_argument("--plot", type=Path, default=None, help="write the error-vs-range PNG")
    parser.add_argument("--overlay", type=Path, default=None, help="copy one overlay here")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep runs already done with the same inputs and parameters (to redo the tables; "
        "not for figures after a code change: the run key does not see the code)",
    )
    parser.add_argument(
        "--from-results",
        type=Path,
        default=None,
        help="draw the tables, picture and overlay of a run's results.json again, run nothing",
    )
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.from_results is not None:
        try:
            doc = json.loads(args.from_results.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            parser.error(f"--from-results {args.from_results}: {err}")
        _publish(doc, args, argv)
        return 0
    if args.test_offset not in _traverses.TEST_FAMILIES:
        parser.error(
            f"--test-offset {args.test_offset}: not a drawn family (drawn: "
            f"{sorted(_traverses.TEST_FAMILIES)}); record a new one in bench/_traverses.py "
            "TEST_FAMILIES and docs/test-families.md first"
        )
    methods = [m for m in args.methods.split(",") if m]
    names = _traverses.test_family(args.test_offset, args.n, size=args.size)
    tuning = [n for n in args.tuning.split(",") if n] if args.with_tuning else []
    headline = args.size == 1024  # and at least 20 traverses made (see table)
    label = f"t{args.test_offset}" + ("" if args.size == 1024 else f"-{args.size}px")
    t0, load0 = time.perf_counter(), _load()
    ctx = get_context("spawn")  # forked workers inherit the parent's threads and locks
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
        unmade: dict[str, str] = {}
        for n, (p, why) in zip(names + tuning, pool.map(_simulate, [*names, *tuning]), strict=True):
            print("traverse", n, p or f"not simulated: {why}", file=sys.stderr, flush=True)
            if why:
                unmade[n] = why
        names = [n for n in names if n not in unmade]
        tuning = [n for n in tuning if n not in unmade]
        work = [(n, m, label, args.resume) for n in names for m in methods]
        work += [(n, m, "tuning", args.resume) for n in tuning for m in methods]
        jobs = []
        for j in pool.map(_job, work):
            final = _fmt(_num(j["metrics"]["final_err_px"]))
            print(
                f"{j['traverse']:<14} {j['method']:<12} final {final} px {j['seconds']:.0f} s",
                file=sys.stderr,
                flush=True,
            )
            jobs.append(j)
    family = [j for j in jobs if j["traverse"] in names]
    tuned = [j for j in jobs if j["traverse"] in tuning]
    from rovertrack.fileio import atomic_write_text

    doc = {
        "label": label,
        "headline": headline,
        "n": args.n,
        "size": args.size,
        "methods": methods,
        "seconds": time.perf_counter() - t0,
        "load": (load0, _load()),
        "unmade": unmade,
        "command": _command(argv),
        "family": family,
        "tuning": tuned,
    }
    results = OUT / label / "results.json"
    atomic_write_text(results, json.dumps(doc) + "\n")
    print(f"results: {results}", file=sys.stderr)
    _publish(doc, args, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
