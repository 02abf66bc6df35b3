"""``rovertrack track``: track the designated target through a traverse and save the results."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import click

from rovertrack.cli._options import tracker_options

__all__ = ["track"]

EXIT_NOT_DESIGNATED = 1


@click.command("track")
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for results.csv, params.json and provenance.json.",
)
@tracker_options
@click.option(
    "--list-methods",
    is_flag=True,
    is_eager=True,
    expose_value=False,
    callback=lambda ctx, _param, value: _list_methods(ctx, value),
    help="Print the available methods and exit (no TRAVERSE needed).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print only the output path.")
def track(
    traverse: Path,
    out: Path,
    method: str,
    params_file: Path | None,
    overrides: tuple[str, ...],
    joint_sigma_rad: float,
    quiet: bool,
) -> None:
    """Track the designated target of TRAVERSE in the mast and body cameras.

    Writes one row per image (pixel, affine warp, status tracked / fallback / lost with a
    reason, scores, 3D check, timings) to OUT/results.csv. Exits 1 when the designation cannot
    be located in 3D (every image is then lost), 2 on bad input (unknown method, bad parameter
    file or key, unreadable traverse).
    """
    from rovertrack.datasets import open_traverse
    from rovertrack.tracking.params import load_params
    from rovertrack.tracking.run import make_method, track_traverse, write_results

    params = load_params(params_file, overrides)
    make_method(method, params)  # an unknown method fails before the traverse is read
    with open_traverse(traverse) as tr:
        results = track_traverse(tr, method=method, params=params, joint_sigma_rad=joint_sigma_rad)
    path = write_results(
        results,
        out,
        params=params,
        provenance={
            "traverse": str(traverse),
            "method": method,
            "joint_sigma_rad": joint_sigma_rad,
            "params_file": None if params_file is None else str(params_file),
            "overrides": list(overrides),
        },
    )
    if not quiet:
        for camera in dict.fromkeys(r.camera for r in results):
            n = Counter(r.status for r in results if r.camera == camera)
            click.echo(
                f"{camera}: {sum(n.values())} images: {n['tracked']} tracked, "
                f"{n['fallback']} fallback, {n['lost']} lost"
            )
    click.echo(str(path))
    if results and results[0].reason.startswith("designation_failed"):
        click.echo(f"error: {results[0].reason}", err=True)
        raise SystemExit(EXIT_NOT_DESIGNATED)


def _list_methods(ctx: click.Context, value: bool) -> None:
    """``--list-methods``: print the methods and exit before TRAVERSE and --out are required."""
    if value and not ctx.resilient_parsing:
        _print_methods()
        ctx.exit()


def _print_methods() -> None:
    try:
        from rovertrack.tracking.baselines import METHODS
    except ImportError:
        METHODS = {"rovertrack": "the paper's tracker"}
    for name, text in METHODS.items():
        click.echo(f"{name}: {text}")
