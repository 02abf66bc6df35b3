"""``rovertrack track``: track the designated target through a traverse and save the results."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import click

from rovertrack.cli._options import tracker_options
from rovertrack.cli.pointing import range_options, range_spec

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
@range_options
@click.option("-q", "--quiet", is_flag=True, help="Print only the output path.")
def track(
    traverse: Path,
    out: Path,
    method: str,
    params_file: Path | None,
    overrides: tuple[str, ...],
    joint_sigma_rad: float,
    range_m: float | None,
    range_sigma_m: float | None,
    mesh: Path | None,
    dem: Path | None,
    dem_origin: tuple[float, float, float] | None,
    use_depth: bool,
    quiet: bool,
) -> None:
    """Track the designated target of TRAVERSE in the mast and body cameras.

    Writes one row per image (pixel, affine warp, status tracked / fallback / lost with a
    reason, scores, 3D check, timings) to OUT/results.csv. Exits 1 when the designation cannot
    be located in 3D (every image is then lost), 2 on bad input (unknown method, bad parameter
    file or key, unreadable traverse, a designation camera with neither a stereo partner nor
    a range source).

    Without a stereo partner the designation is made from one camera (--range-m, --mesh,
    --dem, or the capture's range map) and the checks that need the partner are skipped; they
    are printed ("skipped: ...") and written to OUT/provenance.json (checks_skipped).

    \b
    Examples:
      rovertrack track out/demo/traverse -o out/track --method ncc_magnify
      rovertrack track --list-methods
    """
    from rovertrack.datasets import open_traverse
    from rovertrack.fileio import ensure_dir
    from rovertrack.results.tracks import write_results
    from rovertrack.tracking.params import load_params
    from rovertrack.tracking.run import checks_skipped, make_method, track_traverse

    params = load_params(params_file, overrides)
    make_method(method, params)  # an unknown method fails before the traverse is read
    ensure_dir(out, probe=True)  # an unusable OUT fails here, before any work
    spec = range_spec(range_m, range_sigma_m, mesh, dem, dem_origin, use_depth)
    with open_traverse(traverse) as tr:
        skipped = checks_skipped(tr, spec)
        results = track_traverse(
            tr, method=method, params=params, joint_sigma_rad=joint_sigma_rad, range_source=spec
        )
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
            "range_source": None if spec is None else spec.to_dict(),
            "checks_skipped": skipped,
        },
    )
    if not quiet:
        for camera in dict.fromkeys(r.camera for r in results):
            n = Counter(r.status for r in results if r.camera == camera)
            click.echo(
                f"{camera}: {sum(n.values())} images: {n['tracked']} tracked, "
                f"{n['fallback']} fallback, {n['lost']} lost"
            )
    for line in skipped if not quiet else ():
        click.echo(f"skipped: {line}")
    click.echo(str(path))
    if results and results[0].reason.startswith("designation_failed"):
        click.echo(f"error: {_designation_failure(tr, results[0].reason)}", err=True)
        raise SystemExit(EXIT_NOT_DESIGNATED)


def _designation_failure(tr: Any, reason: str) -> str:
    """The failed designation's reason, with the pixel and image size when it is outside."""
    des = tr.designation
    if des is None or des.camera not in tr.rig.cameras:
        return reason
    w, h = tr.rig.cameras[des.camera].image_size
    u, v = (float(x) for x in des.pixel)
    where = f"{tr.path / 'traverse.yaml'}: designation.pixel"
    if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
        return (
            f"{reason}: {where}: ({u:g}, {v:g}) is outside the {w}x{h} image of {des.camera} "
            f"(u in [-0.5, {w - 0.5:g}], v in [-0.5, {h - 0.5:g}])"
        )
    return f"{reason} (at {where} ({u:g}, {v:g}) in {des.camera}, frame {des.frame})"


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
