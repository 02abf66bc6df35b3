"""``rovertrack navigate``: per stop, the traversability map and the arc chosen vs driven."""

from __future__ import annotations

import sys
from pathlib import Path

import click

__all__ = ["navigate"]


@click.command("navigate")
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for navigation.csv, navigation.json and navigation/stop_NNN.png.",
)
@click.option(
    "--goal",
    nargs=2,
    type=float,
    default=None,
    metavar="X Y",
    help="Target position in the world frame, metres (default: the designation, by stereo).",
)
@click.option(
    "--standoff-m",
    type=float,
    default=1.0,
    show_default=True,
    help="The navigation goal lies this far short of the target.",
)
@click.option(
    "--pair",
    "pairs",
    multiple=True,
    help="Stereo pair to map from (repeatable; default: every pair imaged at a stop).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print only the path of navigation.json.")
def navigate(
    traverse: Path,
    out: Path,
    goal: tuple[float, float] | None,
    standoff_m: float,
    pairs: tuple[str, ...],
    quiet: bool,
) -> None:
    """Re-run Morphin-style navigation over the stops of TRAVERSE.

    At every stop that imaged a stereo pair: the dense stereo's traversability map (slope,
    roughness, step over the rover's footprint), the candidate arcs towards the goal (STANDOFF
    short of the target designated in the manifest, located by stereo; or --goal), the arc
    chosen, and the arc the rover drove to the next stop (from the estimated poses). Writes
    OUT/navigation.csv, OUT/navigation.json and an overlay per stop. --goal X Y takes the
    target's world position (x north, y east; its height is taken as the rover's).

    \b
    Example:
      rovertrack navigate out/demo/traverse -o out/navigation
    """
    import numpy as np

    from rovertrack import __version__
    from rovertrack.datasets import open_traverse
    from rovertrack.errors import ConfigError
    from rovertrack.fileio import ensure_dir
    from rovertrack.navigation.outputs import write_navigation
    from rovertrack.navigation.run import navigate_traverse

    if not (standoff_m >= 0 and np.isfinite(standoff_m)):
        msg = f"--standoff-m: expected a distance >= 0 m, got {standoff_m}"
        raise ConfigError(msg)
    if goal is not None and not np.all(np.isfinite(goal)):
        msg = f"--goal: expected two finite numbers (metres), got {list(goal)}"
        raise ConfigError(msg)
    ensure_dir(out, probe=True)  # an unusable OUT fails here, before any work
    say = (lambda _line: None) if quiet else click.echo
    with open_traverse(traverse) as tr:
        goal_world = None
        if goal is not None:
            z = float(tr.captures[0].T_world_from_rover_est[2, 3])
            goal_world = np.array([goal[0], goal[1], z])
        stops = navigate_traverse(
            tr,
            goal_world=goal_world,
            standoff_m=standoff_m,
            pairs=tuple(pairs) or None,
            progress=say,
        )
    path = write_navigation(
        out,
        stops,
        extra={
            "goal_source": "--goal" if goal is not None else "designation",
            "standoff_m": standoff_m,
            "provenance": {"version": __version__, "command": sys.argv, "traverse": str(traverse)},
        },
    )
    click.echo(str(path))
