"""``rovertrack handoff``: hand the target from the mast to a body camera at one stop."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

__all__ = ["handoff"]

EXIT_FAILED = 1


@click.command("handoff")
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for synthetic.png, synthetic_mask.png, overlay.png and handoff.json.",
)
@click.option(
    "--stop", type=int, default=None, help="Stop to hand off at (default: the handoff stop)."
)
@click.option(
    "--camera", default=None, help="Body camera (default: left camera of the first body pair)."
)
@click.option(
    "--method",
    type=click.Choice(["image", "geometric", "registration", "combined"]),
    default="image",
    show_default=True,
    help="Image match of the reprojected mast stereo, projection, registration, or both.",
)
@click.option(
    "--mast-pixel",
    nargs=2,
    type=float,
    default=None,
    metavar="U V",
    help="Target pixel in the left mast image at that stop (default: the true pixel).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print only the path of handoff.json.")
def handoff(
    traverse: Path,
    out: Path,
    stop: int | None,
    camera: str | None,
    method: str,
    mast_pixel: tuple[float, float] | None,
    quiet: bool,
) -> None:
    """Hand the target of TRAVERSE over from the mast to a body camera.

    Writes OUT/handoff.json (pixel, status and reason, score, prior, error against the truth
    when known, timings), and for the image methods OUT/synthetic.png (the mast's dense stereo
    rendered into the body camera; black = no data), OUT/synthetic_mask.png and OUT/overlay.png
    (synthetic and real crops with the target marked). Exits 0 when the handoff gave a pixel,
    1 when it failed (the reason is in the JSON and on stderr), 2 on bad input.

    \b
    Example:
      rovertrack handoff out/demo/traverse -o out/handoff --method combined
    """
    import numpy as np

    from rovertrack import __version__
    from rovertrack.datasets import open_traverse
    from rovertrack.datasets.images import write_picture
    from rovertrack.errors import DatasetError
    from rovertrack.fileio import atomic_write_text, ensure_dir
    from rovertrack.handoff.handoff import handoff as run_handoff
    from rovertrack.handoff.overlay import match_overlay, synthetic_png_arrays

    ensure_dir(out, probe=True)  # an unusable OUT fails here, before any work
    with open_traverse(traverse) as tr:
        if stop is None:
            stops = [c.stop for c in tr.captures if c.stage == "handoff"]
            if not stops:
                msg = f"{traverse}: no capture has stage 'handoff'; pass --stop"
                raise DatasetError(msg)
            stop = stops[0]
        px = None if mast_pixel is None else np.asarray(mast_pixel, dtype=np.float64)
        result = run_handoff(tr, stop, camera=camera, method=method, mast_pixel=px)
        body_image = None
        truth = None
        if result.frame >= 0:
            cap = tr.capture(result.frame, result.camera)
            body_image = tr.image(cap)
            truth = cap.target_pixel_true

    def png(name: str, arr: np.ndarray) -> None:
        write_picture(out / name, arr)

    arrays = synthetic_png_arrays(result)
    if arrays is not None:
        png("synthetic.png", arrays[0])
        png("synthetic_mask.png", arrays[1])
    if body_image is not None:
        png("overlay.png", match_overlay(result, body_image, truth=truth))
    doc = result.to_dict()
    doc["provenance"] = {
        "version": __version__,
        "command": sys.argv,
        "traverse": str(traverse),
    }
    path = out / "handoff.json"
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
    if not quiet:
        err = "" if doc["error_px"] is None else f", error {doc['error_px']:.2f} px"
        where = "" if not result.ok else f" at ({result.pixel[0]:.2f}, {result.pixel[1]:.2f})"
        click.echo(
            f"{result.camera} frame {result.frame}: {method} handoff {result.status}{where}{err}"
        )
    click.echo(str(path))
    if not result.ok:
        click.echo(f"error: handoff failed: {result.reason}", err=True)
        raise SystemExit(EXIT_FAILED)
