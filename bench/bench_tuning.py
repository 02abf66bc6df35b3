"""Benchmark: does tuning pay on held-out traverses, and how fast do trials run in parallel?

(a) Tuning pays: a study (objective p95 over every tracked camera, lost visible images counted
    as 20 px; the shipped default search space; 2 local worker processes) on three simulated
    traverses, then the defaults and the best trial's parameters are both scored on three other
    seeds the study never saw. Default traverses (``--set small512``, made once under
    out/bench/tuning/traverses/): the small preset with 512x512 mast images, a 5 m approach in
    0.5 m steps, seeds 1-3 to tune and 4-6 held out; a trial costs ~2 s there, so a study of
    120 trials takes about 4 minutes with 2 workers, and the defaults (measured on 1024 px
    images) are not at home. ``--set demo`` uses the 1024 px demo-preset seed01-03 / seed04-06 of
    bench/_traverses.py instead (~10 s a trial; the defaults were hand-tuned on such images).
    The study and its outputs (best_params.yaml, trials.csv, report.html) go to
    out/bench/tuning/pays/ (made afresh each run).
(b) Throughput: the same trials (a fixed seed, all random-sampled, so every configuration runs
    the same parameter sets) on the 1024 px seed01 with 1 and 2 local processes and 1 and 2
    dask workers (a LocalCluster on 127.0.0.1 started before the clock: an existing cluster's
    start is not a trial's cost). Trials per minute is trials over the wall time of
    ``run_sweep``, worker start included. The machine's load average is printed with the
    table: it is shared.

Usage::

    .venv/bin/python bench/bench_tuning.py [--trials 120] [--speed-trials 20] [--quick] \\
        [--set small512|demo] [--skip-pays] [--skip-speed] [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import _sections  # noqa: E402
import _traverses  # noqa: E402

SECTION = "tuning"
ROOT = Path("out/bench/tuning")
#: Tuning and held-out traverses of each set.
SETS = {
    "small512": (("s512_01", "s512_02", "s512_03"), ("s512_04", "s512_05", "s512_06")),
    "demo": (("seed01", "seed02", "seed03"), ("seed04", "seed05", "seed06")),
}
SMALL512 = ["scenario.step_m=0.5", "scenario.target_range_m=5.0",
            "rover.mast_width_px=512", "rover.mast_height_px=512"]  # fmt: skip


def ensure(name: str) -> Path:
    """A traverse of either set, simulated if needed (``s512_NN``: seed NN, small preset)."""
    if not name.startswith("s512_"):
        return _traverses.ensure(name)
    import dataclasses

    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import made_with, simulate

    cfg = load_config("small", seed=int(name[5:]), overrides=SMALL512)
    cfg = dataclasses.replace(cfg, name=name)
    path = ROOT / "traverses" / name
    if not made_with(path, cfg):
        simulate(cfg, path, overwrite=True)
    return path


def _config(out: Path, names: tuple[str, ...], *, seed: int, startup: int) -> Any:
    from rovertrack.tuning.space import load_space
    from rovertrack.tuning.study import SweepConfig, storage_url

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return SweepConfig(
        storage=storage_url(out),
        study_name="bench",
        traverses=tuple(str(ensure(n).resolve()) for n in names),
        space=load_space(),
        objective="p95",
        seed=seed,
        startup_trials=startup,
    )


def _score(params: Any, names: tuple[str, ...]) -> dict[str, Any]:
    from rovertrack.datasets import open_traverse
    from rovertrack.tuning.objective import evaluate

    trs = [open_traverse(ensure(n)) for n in names]
    pooled = evaluate(params, trs)
    each = [evaluate(params, [t]).p95_px for t in trs]
    return {"pooled": pooled, "each": each}


def _fmt(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else repr(value)


def pays(n_trials: int, seed: int, which: str) -> tuple[str, dict[str, Any]]:
    """Part (a): tune on the set's first three traverses, score on the other three."""
    from rovertrack.tracking.params import TrackerParams
    from rovertrack.tuning.outputs import provenance, write_best_params, write_trials_csv
    from rovertrack.tuning.report import importances, write_report
    from rovertrack.tuning.study import open_study
    from rovertrack.tuning.sweep import run_sweep

    TUNE, HELD_OUT = SETS[which]
    out = ROOT / "pays"
    config = _config(out, TUNE, seed=seed, startup=10)
    t0 = time.perf_counter()
    summary = run_sweep(config, n_trials, workers=2)
    minutes = (time.perf_counter() - t0) / 60
    study = open_study(config)
    about = provenance()
    tuned = write_best_params(study, config.space, out / "best_params.yaml", about=about)
    write_trials_csv(study, config.space, out / "trials.csv")
    write_report(study, config.space, out / "report.html", about=about, identity=config.identity())
    assert tuned is not None
    defaults_train = next(t.value for t in study.trials if t.user_attrs.get("origin"))
    rows = []
    scores = {}
    for label, params in (("defaults", TrackerParams()), ("tuned", tuned)):
        tr, ho = _score(params, TUNE), _score(params, HELD_OUT)
        scores[label] = (tr, ho)
        rows.append(
            f"| {label} | {tr['pooled'].p95_px:.2f} | {tr['pooled'].median_px:.2f} | "
            f"{tr['pooled'].lost} | **{ho['pooled'].p95_px:.2f}** | {ho['pooled'].median_px:.2f} | "
            f"{ho['pooled'].final_px:.2f} | {ho['pooled'].lost} | "
            f"{' / '.join(f'{v:.2f}' for v in ho['each'])} |"
        )
    imp, _why = importances(study)
    top = ", ".join(f"{k} {v:.2f}" for k, v in list(imp.items())[:4])
    changed = [
        f"{k} {_fmt(getattr(TrackerParams(), k))} -> {_fmt(getattr(tuned, k))}"
        for k in config.space.names
        if getattr(tuned, k) != getattr(TrackerParams(), k)
    ]
    body = "\n".join(
        [
            f"**(a) Tuning pays?** {summary.finished} trials (objective p95, all cameras, lost = "
            f"20 px; default space; TPE, 10 random first, seed {seed}) on {', '.join(TUNE)} "
            f"({'512x512 mast images, small preset' if which == 'small512' else '1024x1024'}) in "
            f"2 local processes, {minutes:.1f} min; best trial {summary.best_number} "
            f"(p95 {summary.best_value:.2f} px on the tuning set; the defaults' trial: "
            f"{defaults_train:.2f} px). Held out: {', '.join(HELD_OUT)}. Errors in px "
            "(penalties included).",
            "",
            "| parameters | tune p95 | tune median | tune lost | **held-out p95** | "
            "held-out median | held-out final | held-out lost | held-out p95 per traverse |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---|",
            *rows,
            "",
            f"Tuned values that differ from the defaults: {'; '.join(changed) or 'none'}. "
            f"Largest importances (fANOVA): {top or '-'}. Study, best_params.yaml and "
            f"report.html: {out}/.",
        ]
    )
    return body, scores


def _trial_rate(config: Any, n: int, k: int, **kw: Any) -> tuple[float, float]:
    """Trials per minute over the whole sweep, and from the k-th finished trial on (steady
    state: worker start and the first trial of each worker left out)."""
    from rovertrack.tuning.sweep import run_sweep

    ends: list[float] = []
    t0 = time.perf_counter()
    summary = run_sweep(config, n, on_trial=lambda _o: ends.append(time.perf_counter()), **kw)
    assert summary.finished == n
    whole = n / ((ends[-1] - t0) / 60)
    steady = (n - k) / ((ends[-1] - ends[k - 1]) / 60)
    return whole, steady


def speed(n_trials: int) -> str:
    """Part (b): trials per minute, 1 and 2 workers, local processes and dask."""
    import dask
    from distributed import LocalCluster

    load0 = os.getloadavg()[0]
    rates: dict[tuple[str, int], tuple[float, float]] = {}
    for k in (1, 2):
        cfg = _config(ROOT / f"speed-local{k}", ("seed01",), seed=7, startup=n_trials + 1)
        rates[("local processes", k)] = _trial_rate(cfg, n_trials, k, workers=k)
        print(f"local {k}: {rates[('local processes', k)]} /min", file=sys.stderr)
    for k in (1, 2):
        # dask's nannies set MALLOC_TRIM_THRESHOLD_=65536 in their workers, which makes glibc
        # mmap and unmap every image-sized array: trials ran ~40 % slower (docs/tuning.md).
        trim = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
        with (
            dask.config.set(trim),
            LocalCluster(
                n_workers=k,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            ) as cluster,
        ):
            cfg = _config(ROOT / f"speed-dask{k}", ("seed01",), seed=7, startup=n_trials + 1)
            rates[("dask", k)] = _trial_rate(cfg, n_trials, k, scheduler=cluster.scheduler_address)
        print(f"dask {k}: {rates[('dask', k)]} /min", file=sys.stderr)
    load1 = os.getloadavg()[0]
    rows = []
    for how in ("local processes", "dask"):
        (w1, s1), (w2, s2) = rates[(how, 1)], rates[(how, 2)]
        rows.append(
            f"| {how} | {w1:.1f} | {w2:.1f} | {w2 / w1:.2f}x | {s1:.1f} | {s2:.1f} | "
            f"{s2 / s1:.2f}x |"
        )
    return "\n".join(
        [
            f"**(b) Trials per minute** ({n_trials} trials on seed01, the same random parameter "
            "sets for every configuration, SQLite storage; wall time of the sweep including "
            "worker start; target 2 workers >= 1.7x one; dask workers without the nannies' "
            f"MALLOC_TRIM_THRESHOLD_, see docs/tuning.md). Load average {load0:.1f} before, "
            f"{load1:.1f} after (2 cores, shared with other work).",
            "",
            "Steady: from the k-th finished trial to the last (k workers), which leaves out "
            "worker start-up and each worker's first trial (imports, opening the traverses).",
            "",
            "| workers | 1 worker (trials/min) | 2 workers | speed-up | steady, 1 worker | "
            "steady, 2 workers | steady speed-up |",
            "|---|---:|---:|---:|---:|---:|---:|",
            *rows,
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--trials", type=int, default=120, help="Trials of the tuning study (a).")
    ap.add_argument("--set", dest="which", choices=sorted(SETS), default="small512")
    ap.add_argument("--speed-trials", type=int, default=20, help="Trials per config (b).")
    ap.add_argument("--quick", action="store_true", help="16 and 6 trials: a smoke run.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-pays", action="store_true")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--output", type=Path, default=Path("docs/benchmarks.md"))
    args = ap.parse_args()
    trials, speed_trials = (16, 6) if args.quick else (args.trials, args.speed_trials)
    cmd = "python bench/bench_tuning.py" + (" --quick" if args.quick else "")
    machine = (
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared), Python "
        f"{platform.python_version()}; OpenCV one thread per trial."
    )
    # Two blocks, so that --skip-pays / --skip-speed rewrite only the part they ran.
    if not args.skip_pays:
        t0 = time.perf_counter()
        body, _ = pays(trials, args.seed, args.which)
        text = f"{machine} Total {time.perf_counter() - t0:.0f} s.\n\n{body}"
        print(text)
        extra = "" if args.which == "small512" else f" --set {args.which}"
        _sections.write_section(
            args.output,
            SECTION,
            text,
            title="Tuning (rovertrack tune)",
            command=cmd + extra + " --skip-speed",
        )
    if not args.skip_speed:
        t0 = time.perf_counter()
        body = speed(speed_trials)
        text = f"{machine} Total {time.perf_counter() - t0:.0f} s.\n\n{body}"
        print(text)
        _sections.write_section(
            args.output,
            SECTION + "-speed",
            text,
            title="Tuning: trials per minute",
            command=cmd + " --skip-pays",
        )


if __name__ == "__main__":
    main()
