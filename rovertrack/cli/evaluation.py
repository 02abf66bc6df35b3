"""``rovertrack contact-sheet``: thumbnails of a traverse with the true target marked."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["contact_sheet"]


@click.command("contact-sheet")
@click.argument("traverse", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--columns",
    type=click.IntRange(1, 32),
    default=6,
    show_default=True,
    help="Thumbnails per row (at most).",
)
@click.option("--thumb-px", type=click.IntRange(32, 2048), default=256, show_default=True)
@click.option("--max-images", type=click.IntRange(1, 1000), default=24, show_default=True)
def contact_sheet(traverse: Path, out: Path, columns: int, thumb_px: int, max_images: int) -> None:
    """Write OUT (.png or .jpg): the left image of each stereo pair, target marked.

    Each image is stretched for display (its 0.5-99.5 % percentiles to black and white, its
    median brought to mid-grey), so dim 12-bit flight products show their scene.

    \b
    Example:
      rovertrack contact-sheet out/demo/traverse sheet.png --columns 4 --thumb-px 320
    """
    from rovertrack.datasets import open_traverse
    from rovertrack.datasets.images import check_picture_path, write_picture
    from rovertrack.evaluation.contact_sheet import contact_sheet as make

    check_picture_path(out)  # before the work
    with open_traverse(traverse) as tr:
        sheet = make(tr, columns=columns, thumb_px=thumb_px, max_images=max_images)
    write_picture(out, sheet)
    click.echo(f"{out}: {sheet.shape[1]}x{sheet.shape[0]}")
