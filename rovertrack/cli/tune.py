"""``rovertrack tune``: tune tracker parameters against traverses with ground truth."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import click

__all__ = ["tune"]

EXIT_INTERRUPTED = 130


@click.command("tune")
@click.argument("traverses", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for study.db, best_params.yaml, trials.csv and report.html.",
)
@click.option(
    "--trials",
    "n_trials",
    required=True,
    type=click.IntRange(min=1),
    help="Finished trials the study should hold in total (a rerun continues the study).",
)
@click.option(
    "--space",
    "space_file",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    help="Search-space YAML file (default: the shipped default_space.yaml).",
)
@click.option(
    "--objective",
    type=click.Choice(["median", "p95", "final"]),
    default="p95",
    show_default=True,
    help="Error statistic to minimise (px; lost visible images count as --penalty-px).",
)
@click.option(
    "--penalty-px",
    type=click.FloatRange(min=0.0, min_open=True),
    default=20.0,
    show_default=True,
    help="Error a lost image with a visible target counts as.",
)
@click.option(
    "--cameras",
    type=click.Choice(["all", "mast"]),
    default="all",
    show_default=True,
    help="Score every tracked camera or the mast cameras only.",
)
@click.option(
    "--storage", metavar="URL", help="SQLAlchemy URL of the study (default: sqlite OUT/study.db)."
)
@click.option("--study", "study_name", default="rovertrack-tune", show_default=True)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Local processes running trials at once.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the trials on an existing dask cluster (tcp://host:8786; tls, ws, wss) instead.",
)
@click.option(
    "--connect-timeout",
    "connect_timeout_s",
    type=click.FloatRange(min=0.1),
    default=5.0,
    show_default=True,
    help="Seconds to reach the dask scheduler and hear its answer before failing.",
)
@click.option("--seed", type=int, help="Seed of the sampler (TPE).")
@click.option(
    "--startup-trials",
    type=click.IntRange(min=0),
    default=10,
    show_default=True,
    help="Random trials before TPE models the results.",
)
@click.option("-q", "--quiet", is_flag=True, help="Print only the path of best_params.yaml.")
@click.option(
    "--progress",
    "force_progress",
    is_flag=True,
    help="The progress bar on stderr even when it is not a terminal.",
)
def tune(
    traverses: tuple[Path, ...],
    out: Path,
    n_trials: int,
    space_file: Path | None,
    objective: str,
    penalty_px: float,
    cameras: str,
    storage: str | None,
    study_name: str,
    workers: int,
    scheduler: str | None,
    connect_timeout_s: float,
    seed: int | None,
    startup_trials: int,
    quiet: bool,
    force_progress: bool,
) -> None:
    """Tune the tracker's parameters on TRAVERSE(s) with ground truth (optuna TPE).

    Each trial tracks every traverse and scores the errors against the true target pixel
    (docs/tuning.md). The study lives in OUT/study.db (or --storage), so rerunning the same
    command continues it up to --trials finished trials. Writes OUT/best_params.yaml (use it
    as `rovertrack track --params`), OUT/trials.csv and OUT/report.html. Exits 2 on bad input
    (search space, traverse, unreachable scheduler or storage), 130 when interrupted: Ctrl-C
    lets the running trials finish, keeps every finished trial and writes the outputs (a
    second Ctrl-C aborts at once). Progress on stderr: a bar over the trials (count, rate, ETA,
    the best value) on a terminal or with --progress, a line per trial elsewhere, nothing with
    --quiet; stdout gets the results only.

    \b
    Example:
      rovertrack tune out/t1 out/t2 -o out/tune --trials 50 --objective p95 --workers 2
    """
    if quiet and force_progress:
        raise click.UsageError("--quiet and --progress exclude each other")
    if scheduler and workers > 1:
        msg = "--workers and --scheduler exclude each other (the cluster's workers run trials)"
        raise click.UsageError(msg)
    if scheduler:
        from rovertrack.cluster import scheduler_address

        scheduler = scheduler_address(scheduler)  # a bad address fails before any work
    from rovertrack.fileio import ensure_dir
    from rovertrack.progress import Progress, progress_mode
    from rovertrack.tuning._deps import import_optuna
    from rovertrack.tuning.space import load_space
    from rovertrack.tuning.study import SweepConfig, storage_url
    from rovertrack.tuning.sweep import TrialOutcome, run_sweep

    space = load_space(space_file)
    paths = tuple(str(p.resolve()) for p in traverses)
    _check_traverses(paths)
    optuna = import_optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    ensure_dir(out, probe=True)  # OutputError (exit 2): a read-only OUT or a file in the way
    config = SweepConfig(
        storage=storage_url(out, storage),
        study_name=study_name,
        traverses=paths,
        space=space,
        objective=objective,
        penalty_px=penalty_px,
        cameras=cameras,
        seed=seed,
        startup_trials=startup_trials,
    )
    best = [float("inf"), -1]
    bar = Progress(None, "tune", "trial", mode=progress_mode(quiet=quiet, force=force_progress))

    def started(before: int, to_run: int) -> None:
        bar.grow(to_run)
        if before:
            bar.message(f"the study holds {before} finished trials; running {to_run} more")
        bar.start()

    def progress(o: TrialOutcome) -> None:
        if o.state == "COMPLETE" and o.value < best[0]:
            best[:] = [o.value, o.number]
        what = f"{objective} {o.value:.3f} px" if o.state == "COMPLETE" else o.note
        bar.step(f"trial {o.number} {o.state.lower()}: {what} (best {best[0]:.3f} px)")

    stop = threading.Event()

    def on_sigint(_signum: int, _frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt  # a second Ctrl-C: abort now (running trials fail)
        stop.set()
        msg = "interrupt: finishing the running trials (Ctrl-C again to abort)"
        if bar.mode == "off":
            click.echo(msg, err=True)
        else:
            bar.message(msg)

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        with bar:
            summary = run_sweep(
                config,
                n_trials,
                workers=workers,
                scheduler=scheduler,
                connect_timeout_s=connect_timeout_s,
                on_trial=progress,
                stop=stop.is_set,
                on_start=started,
            )
    finally:
        signal.signal(signal.SIGINT, previous)
    interrupted = stop.is_set()
    best_path = _write_outputs(config, out)
    if not quiet and not interrupted:
        click.echo(
            f"{summary.finished} trials finished ({summary.ran} run now); best: trial "
            f"{summary.best_number}, {objective} {summary.best_value:.3f} px"
        )
    if best_path is not None:
        click.echo(str(best_path))
    if interrupted:
        click.echo("interrupted: finished trials are kept; rerun to continue", err=True)
        raise SystemExit(EXIT_INTERRUPTED)


def _check_traverses(paths: tuple[str, ...]) -> None:
    """Fail early (exit 2) on a traverse that cannot be read or has nothing to tune on."""
    from rovertrack.datasets import open_traverse
    from rovertrack.errors import DatasetError

    for p in paths:
        with open_traverse(p) as tr:
            if tr.designation is None:
                msg = f"{p}: the traverse has no designation to track"
                raise DatasetError(msg)
            if not any(c.target_pixel_true is not None for c in tr.captures):
                msg = f"{p}: the traverse has no ground truth (target_pixel_true) to tune on"
                raise DatasetError(msg)


def _write_outputs(config: object, out: Path) -> Path | None:
    from rovertrack.tuning.outputs import (
        BEST_NAME,
        TRIALS_NAME,
        provenance,
        write_best_params,
        write_trials_csv,
    )
    from rovertrack.tuning.report import REPORT_NAME, write_report
    from rovertrack.tuning.study import SweepConfig, open_study

    assert isinstance(config, SweepConfig)
    study = open_study(config)
    about = provenance(["rovertrack", *sys.argv[1:]])
    write_trials_csv(study, config.space, out / TRIALS_NAME)
    write_report(study, config.space, out / REPORT_NAME, about=about, identity=config.identity())
    params = write_best_params(study, config.space, out / BEST_NAME, about=about)
    return None if params is None else out / BEST_NAME
