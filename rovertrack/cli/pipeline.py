"""``rovertrack run``, ``report`` and ``video``: the batch pipeline and what reads its outputs."""

from __future__ import annotations

import os
from pathlib import Path

import click

from rovertrack.cli._options import tracker_options
from rovertrack.cli.pointing import range_options, range_spec

__all__ = ["default_cache_dir", "report", "run", "video"]

EXIT_INTERRUPTED = 130  # the shell's code for SIGINT


def default_cache_dir() -> Path:
    """Where the embedded default traverse is cached: ``$ROVERTRACK_CACHE``, else
    ``$XDG_CACHE_HOME/rovertrack/traverses`` (``~/.cache/rovertrack/traverses``)."""
    env = os.environ.get("ROVERTRACK_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rovertrack" / "traverses"


@click.command("run")
@click.argument(
    "traverses", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path)
)
@click.option(
    "-o",
    "--out",
    "out",
    default=Path("out/run"),
    show_default=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder: one subfolder per traverse, summary.csv, summary.json.",
)
@tracker_options
@click.option(
    "--resume",
    is_flag=True,
    help="Keep the work an earlier run finished (a traverse edited since is run again).",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Local processes running traverses at once.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run each traverse on an existing dask cluster (tcp://host:8786; tls, ws, wss); "
    "the workers write OUT, which must be on a filesystem they share, at the same path.",
)
@click.option(
    "--connect-timeout",
    "connect_timeout_s",
    type=click.FloatRange(min=0.1),
    default=5.0,
    show_default=True,
    help="Seconds to reach the dask scheduler (and a first worker) before failing.",
)
@click.option(
    "--cache-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Cache of the default traverse (default $ROVERTRACK_CACHE or ~/.cache/rovertrack).",
)
@range_options
@click.option("-q", "--quiet", is_flag=True, help="No progress; print only the summary path.")
@click.option(
    "--progress",
    "force_progress",
    is_flag=True,
    help="The progress bar on stderr even when it is not a terminal.",
)
def run(
    traverses: tuple[Path, ...],
    out: Path,
    method: str,
    params_file: Path | None,
    overrides: tuple[str, ...],
    joint_sigma_rad: float,
    resume: bool,
    jobs: int,
    scheduler: str | None,
    connect_timeout_s: float,
    cache_dir: Path | None,
    range_m: float | None,
    range_sigma_m: float | None,
    mesh: Path | None,
    dem: Path | None,
    dem_origin: tuple[float, float, float] | None,
    use_depth: bool,
    quiet: bool,
    force_progress: bool,
) -> None:
    """Run each TRAVERSE end to end: designation, approach tracking in the mast camera,
    handoff, base-placement tracking in the body cameras, metrics.

    Writes OUT/NAME/frames.csv, OUT/NAME/metrics.json, OUT/NAME/overlays/*.png (made in
    OUT/.NAME.partial, streamed as images finish, and swapped in when complete) and
    OUT/summary.csv / summary.json (merged with the traverses already in OUT). Without
    TRAVERSE it runs the embedded default, the demo simulation (simulated once, then cached).
    A designation camera without a stereo partner is designated from one camera (--range-m,
    --mesh, --dem, the manifest's designation.range or the capture's range map); the checks
    that need the partner are skipped and listed in OUT/NAME/metrics.json (checks_skipped).
    Exit codes: 0 ok; 1 completed with problems (a missing image, an image that does not fit
    its camera's bits, a failed designation, a traverse that failed: the others still run);
    2 bad input (what `rovertrack validate` rejects without decoding images, with its message,
    before any work; also an unreachable --scheduler, one without workers, or workers that
    cannot see OUT and the traverses). Progress: a bar on stderr (count, rate, ETA) on a
    terminal or with --progress, one line per traverse elsewhere, nothing with --quiet.

    \b
    Examples:
      rovertrack run out/t1 out/t2 -o out/run --jobs 2 --set ncc_min_score=0.7 --resume
      rovertrack run /shared/t* -o /shared/run --scheduler tcp://10.0.0.5:8786
    """
    from rovertrack.pipeline import default_traverse, format_summary, run_batch
    from rovertrack.progress import Progress, progress_mode
    from rovertrack.tracking.params import load_params
    from rovertrack.tracking.run import make_method

    if quiet and force_progress:
        raise click.UsageError("--quiet and --progress exclude each other")
    if scheduler:
        if jobs > 1:
            msg = "--jobs and --scheduler exclude each other (the cluster's workers run traverses)"
            raise click.UsageError(msg)
        from rovertrack.cluster import scheduler_address

        scheduler = scheduler_address(scheduler)  # a bad address fails before any work
    params = load_params(params_file, overrides)
    make_method(method, params)  # an unknown method fails before any work
    spec = range_spec(range_m, range_sigma_m, mesh, dem, dem_origin, use_depth)
    paths = list(traverses)
    if not paths:
        from rovertrack.cli.sim import expected_stops
        from rovertrack.sim.config import load_config

        mode = progress_mode(quiet=quiet, force=force_progress)
        stops = expected_stops(load_config("demo"))
        with Progress(stops, "simulate", "stop", mode=mode) as bar:
            where = cache_dir or default_cache_dir()
            paths = [default_traverse(where, say=bar.message, on_stop=bar.step)]
    try:
        batch = run_batch(
            paths,
            out,
            jobs=jobs,
            method=method,
            params=params,
            joint_sigma_rad=joint_sigma_rad,
            resume=resume,
            quiet=quiet,
            progress=force_progress,
            range_source=spec,
            scheduler=scheduler or None,
            connect_timeout_s=connect_timeout_s,
        )
    except KeyboardInterrupt:
        click.echo(f"\ninterrupted: finish with rovertrack run ... -o {out} --resume", err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None
    if not quiet:
        click.echo(format_summary(batch.outcomes))
    click.echo(str(batch.summary_csv))
    raise SystemExit(batch.exit_code)


@click.command("report")
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="HTML file to write (default RUN_DIR/report.html).",
)
def report(run_dir: Path, out: Path | None) -> None:
    """Write RUN_DIR/report.html: one self-contained page (plots, tables, overlays) from the
    saved outputs of `rovertrack run`; tracking is never re-run.

    \b
    Example:
      rovertrack report out/run
    """
    from rovertrack.evaluation.report import write_report

    click.echo(str(write_report(run_dir, out)))


@click.command("video")
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="MP4 file to write (H.264, yuv420p).",
)
@click.option("--traverse", "names", multiple=True, help="Only this traverse (repeatable).")
@click.option("--fps", type=click.FloatRange(min=0.1, max=120.0), default=4.0, show_default=True)
def video(run_dir: Path, out: Path, names: tuple[str, ...], fps: float) -> None:
    """Write the overlays of RUN_DIR as an H.264 video, mast and body views side by side,
    one video frame per image (per frames.csv row), from the saved outputs only.

    \b
    Example:
      rovertrack video out/run -o out/run/demo.mp4 --traverse demo --fps 6
    """
    from rovertrack.evaluation.video import write_video

    res = write_video(run_dir, out, traverses=names or None, fps=fps)
    click.echo(f"{res.frames} frames, {res.width}x{res.height}, {res.seconds:.1f} s")
    click.echo(str(res.path))
