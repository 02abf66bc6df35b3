"""``rovertrack validate TRAVERSE``: check a traverse folder and list every problem."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click


class _Progress:
    """``progress(rows, fraction)`` for validate: ``TRAVERSE: 12000 rows (45 %), 20 s left`` on
    stderr, redrawn in place on a terminal, a line every 5 s elsewhere."""

    def __init__(self, name: str) -> None:
        self.name, self.tty = name, sys.stderr.isatty()
        self.start = self.last = time.monotonic()

    def __call__(self, rows: int, fraction: float) -> None:
        now, done = time.monotonic(), fraction >= 1.0
        if not done and now - self.last < (0.2 if self.tty else 5.0):
            return
        self.last = now
        left = (now - self.start) * (1.0 - fraction) / fraction if fraction > 0 else 0.0
        text = f"{self.name}: {rows} rows checked ({100 * fraction:.0f} %)"
        text += f", {now - self.start:.0f} s" if done else f", {left:.0f} s left"
        end = "\n" if done or not self.tty else ""
        click.echo(("\r" if self.tty else "") + text + end, err=True, nl=False)


@click.command()
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Rows checked and time left on stderr (default: when stderr is a terminal).",
)
@click.pass_context
def validate(ctx: click.Context, traverse: Path, as_json: bool, progress: bool | None) -> None:
    """Check a traverse: schema, files, image sizes and bits, poses, times.

    TRAVERSE is the folder (or its traverse.yaml). Prints every problem, one per line (file,
    key or line, what was expected), or "TRAVERSE: ok (N captures, M frames, cameras ...)".
    Exit status: 0 ok, 1 problems found, 2 bad usage or not a traverse.

    \b
    Example:
      rovertrack validate my_traverse --json
    """
    from rovertrack.datasets import validate_traverse
    from rovertrack.datasets.schema import MANIFEST_NAME
    from rovertrack.errors import DatasetError

    folder = traverse.parent if traverse.name == MANIFEST_NAME else traverse
    if not (folder / MANIFEST_NAME).is_file():
        exists = (folder / MANIFEST_NAME).exists()  # a FIFO or a folder of that name
        why = f"{MANIFEST_NAME} is not a regular file" if exists else f"no {MANIFEST_NAME} in it"
        msg = f"{traverse}: not a traverse ({why})"
        raise DatasetError(msg)
    show = sys.stderr.isatty() if progress is None else progress
    report = validate_traverse(traverse, progress=_Progress(str(traverse)) if show else None)
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
    else:
        click.echo(report.format())
    if not report.ok:
        if not as_json:
            click.echo(f"{traverse}: {len(report.problems)} problem(s)", err=True)
        ctx.exit(1)


@click.command()
@click.argument("traverse", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--rover",
    "rover_file",
    required=True,
    type=click.Path(exists=True, path_type=Path),
    help="Rover description: a YAML file with a rover section, a traverse manifest or folder.",
)
@click.option("--name", default=None, help="The traverse's name (default: TRAVERSE's folder name).")
@click.option(
    "--bits",
    type=click.IntRange(1, 16),
    default=None,
    help="Bit depth of every camera's images (default: the rover file's, else 12).",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing traverse in TRAVERSE.")
def init(
    traverse: Path, rover_file: Path, name: str | None, bits: int | None, overwrite: bool
) -> None:
    """Write a traverse template to fill in: traverse.yaml, captures.csv's header, folders.

    The manifest holds the rover description of ROVER (frames, mast joints, stereo pairs, each
    camera's model copied to cameras/); captures.csv has the full header and no rows; images/
    has an empty folder per camera. The template passes `rovertrack validate` (0 captures).
    Prints what to fill in next.

    \b
    Example:
      rovertrack init my_traverse --rover rover.yaml --name yard-run-1 --bits 12
    """
    from rovertrack.datasets.rover_file import read_rover_file
    from rovertrack.datasets.template import next_steps, rover_file_bits, write_template

    rig = read_rover_file(rover_file)
    image_bits: int | dict[str, int] = 12
    if bits is not None:
        image_bits = bits
    else:
        given = rover_file_bits(rover_file)
        image_bits = {cam: given.get(cam, 12) for cam in rig.cameras}
    folder = write_template(
        traverse,
        rig,
        name=name or traverse.resolve().name,
        image_bits=image_bits,
        overwrite=overwrite,
    )
    for line in next_steps(folder, rig):
        click.echo(line)
