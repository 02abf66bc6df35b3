"""``rovertrack simulate``: write a simulated Mars-Yard traverse with ground truth."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["simulate"]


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
def simulate(
    out: Path | None,
    preset: str,
    seed: int | None,
    config_file: Path | None,
    overrides: tuple[str, ...],
    overwrite: bool,
    list_keys: bool,
    quiet: bool,
) -> None:
    """Simulate a single-command approach to a target ~10 m away and write it to OUT.

    The same preset, parameters and seed write byte-identical traverses.

    \b
    Example:
      rovertrack simulate out/seed7 --preset small --seed 7 --set scenario.step_m=0.7
    """
    from rovertrack.sim.config import key_ranges, load_config, to_dict

    cfg = load_config(preset, config_file=config_file, overrides=overrides, seed=seed)
    if list_keys:
        _print_tree(to_dict(cfg), key_ranges())
        return
    if out is None:
        raise click.UsageError("missing argument OUT (the traverse folder to write)")
    from rovertrack.sim.scenario import simulate as run

    summary = run(cfg, out, overwrite=overwrite, progress=None if quiet else click.echo)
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
