"""``rovertrack approach``: the closed loop in the simulator, from designation to the arm."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["approach"]


@click.command("approach")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--preset",
    default="demo",
    show_default=True,
    help="demo (1024 px, 10 m), small, or field (a world drawn per seed).",
)
@click.option("--seed", type=int, default=None, help="Random seed (replaces the preset's).")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Change a simulator parameter (scenario.step_m=0.7) or an onboard one "
    "(loop.max_missed=3; loop keys: rovertrack.sim.onboard.LoopParams). Repeatable.",
)
@click.option("--overwrite", is_flag=True, help="Replace an earlier approach in OUT.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the summary line.")
def approach(
    out: Path,
    preset: str,
    seed: int | None,
    overrides: tuple[str, ...],
    overwrite: bool,
    quiet: bool,
) -> None:
    """Simulate a single-command approach with rovertrack in the loop; write it to OUT.

    The simulator renders at the true pose and joint angles and drives what rovertrack
    commands (pointing, drive arcs, handoff, base placement, the arm), with the scenario's
    odometry drift and pointing errors. OUT gets traverse/ (every offline command reads it)
    and closed_loop.json (placement error in cm, stops, drive, failure reason, per-stop
    compute times); `rovertrack validate OUT/traverse` checks it. Exit status 1 when the
    loop ends with a flagged failure.

    \b
    Example:
      rovertrack approach out/loop7 --preset small --seed 7 --set loop.max_missed=3
    """
    from rovertrack.errors import ConfigError
    from rovertrack.sim.closed_loop import approach as run
    from rovertrack.sim.closed_loop import loop_params
    from rovertrack.sim.config import load_config

    loop: dict[str, str] = {}
    sim: list[str] = []
    for item in overrides:
        if item.startswith("loop."):
            key, eq, value = item[len("loop.") :].partition("=")
            if not eq:
                msg = f"--set {item!r}: expected key=value, e.g. loop.max_missed=3"
                raise ConfigError(msg)
            loop[key] = value
        else:
            sim.append(item)
    cfg = load_config(preset, overrides=sim, seed=seed)
    params = loop_params(cfg, loop)
    say = (lambda _line: None) if quiet else (lambda line: click.echo(line, err=True))
    res = run(cfg, out, params=params, overwrite=overwrite, progress=say)
    where = f"{Path(out) / 'closed_loop.json'}"
    if res.status == "placed":
        click.echo(
            f"{where}: placed {res.placement_err_cm:.2f} cm from the target after {res.stops} "
            f"stops, {res.drive_m:.2f} m driven ({res.seconds:.1f} s)"
        )
        return
    click.echo(f"{where}: FAILED ({res.failure}) after {res.stops} stops; nothing placed")
    raise SystemExit(1)
