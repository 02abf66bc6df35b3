"""``rovertrack place``: base placement for the arm at each base-placement stop of a traverse."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import click

__all__ = ["place"]


def _plain(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x


@click.command("place")
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--run",
    "run_out",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Output folder of `rovertrack run` (its NAME/frames.csv holds the tracked target).",
)
@click.option(
    "-o",
    "--out",
    "out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Folder for placement.json and placement.csv (default: RUN/NAME).",
)
@click.option(
    "--arm",
    "arm_urdf",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="URDF of the arm, mounted on rover.arm_base (default: the traverse's rover.arm, "
    "else the packaged Rocky 8-like arm).",
)
@click.option("--tool-frame", default="tool", show_default=True, help="The URDF's tool frame.")
def place(
    traverse: Path, run_out: Path, out: Path | None, arm_urdf: Path | None, tool_frame: str
) -> None:
    """Choose the base-placement move and the arm pose at each base-placement stop.

    Writes placement.json (per stop: the surface, the commanded move, manipulability, IK
    joints, predicted error; metrics: placement_err_mm at the last stop where truth exists)
    and placement.csv. RUN is the output of ``rovertrack run TRAVERSE -o RUN``.

    \b
    Example:
      rovertrack place out/demo/traverse --run out/run
    """
    from rovertrack.fileio import atomic_write_text, ensure_dir
    from rovertrack.placement.run import place_traverse, placement_csv
    from rovertrack.provenance import provenance

    report = place_traverse(traverse, run_out, arm_urdf=arm_urdf, tool_frame=tool_frame)
    folder = ensure_dir(out if out is not None else run_out / report["traverse"], probe=True)
    report["provenance"] = provenance(["rovertrack", *sys.argv[1:]])
    atomic_write_text(folder / "placement.json", json.dumps(_plain(report), indent=1) + "\n")
    atomic_write_text(folder / "placement.csv", placement_csv(report))
    m = report["metrics"]
    err = m["placement_err_mm"]
    click.echo(
        f"{report['traverse']}: {m['planned']}/{m['stops']} stops planned; placement_err_mm "
        f"{'n/a' if err is None else f'{err:.1f}'} -> {folder / 'placement.json'}"
    )
