"""``rovertrack simulate``: write a simulated Mars-Yard traverse with ground truth."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click

__all__ = ["expected_stops", "simulate"]


def expected_stops(cfg: Any) -> int:
    """The stops a simulation of ``cfg`` will likely make (the progress bar's total).

    The panorama stop, the approach along the straight line from the start to the standoff
    point in steps of ``scenario.step_m`` (a path around rocks can take a stop or two more:
    the bar's total then grows), and the base-placement moves.
    """
    sc = cfg.scenario
    approach = max(math.ceil((sc.target_range_m - sc.standoff_m) / sc.step_m - 1e-9), 1)
    return 1 + approach + int(sc.base_placement_moves)


@click.command("simulate")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path), required=False)
@click.option(
    "--preset",
    default="demo",
    show_default=True,
    help="demo (1024 px, 10 m), small, or field (a world drawn per seed).",
)
@click.option("--seed", type=int, default=None, help="Random seed (replaces the config's).")
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    help="YAML file with parameters to change (any subset of the keys).",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Change one parameter, e.g. --set scenario.step_m=0.7 (repeatable).",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing traverse in OUT.")
@click.option("--list-keys", is_flag=True, help="Print every parameter with its value and exit.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the summary line.")
@click.option(
    "--progress",
    "force_progress",
    is_flag=True,
    help="The progress bar on stderr even when it is not a terminal.",
)
def simulate(
    out: Path | None,
    preset: str,
    seed: int | None,
    config_file: Path | None,
    overrides: tuple[str, ...],
    overwrite: bool,
    list_keys: bool,
    quiet: bool,
    force_progress: bool,
) -> None:
    """Simulate a single-command approach to a target ~10 m away and write it to OUT.

    The same preset, parameters and seed write byte-identical traverses. Progress on stderr:
    a bar over the stops (count, rate, ETA) on a terminal or with --progress, one line per
    stop elsewhere, nothing with --quiet; stdout gets the summary line only.

    \b
    Example:
      rovertrack simulate out/seed7 --preset small --seed 7 --set scenario.step_m=0.7
    """
    from rovertrack.sim.config import key_ranges, load_config, to_dict

    if quiet and force_progress:
        raise click.UsageError("--quiet and --progress exclude each other")
    cfg = load_config(preset, config_file=config_file, overrides=overrides, seed=seed)
    if list_keys:
        _print_tree(to_dict(cfg), key_ranges())
        return
    if out is None:
        raise click.UsageError("missing argument OUT (the traverse folder to write)")
    from rovertrack.progress import Progress, progress_mode
    from rovertrack.sim.scenario import simulate as run

    mode = progress_mode(quiet=quiet, force=force_progress)
    with Progress(expected_stops(cfg), "simulate", "stop", mode=mode) as bar:
        bar.start()
        summary = run(cfg, out, overwrite=overwrite, progress=bar.step)
    click.echo(
        f"{summary.path}: {summary.captures} images over {summary.stops} stops in "
        f"{summary.seconds:.1f} s; check it with: rovertrack validate {summary.path}"
    )


def _print_tree(d: dict[str, object], ranges: dict[str, str], prefix: str = "") -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _print_tree(v, ranges, f"{prefix}{k}.")
        else:
            expected = ranges.get(f"{prefix}{k}")
            click.echo(f"{prefix}{k} = {v}" + (f"    # {expected}" if expected else ""))
