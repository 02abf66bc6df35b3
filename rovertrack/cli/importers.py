"""``rovertrack import``: write traverses from other sources' files (thin wrappers)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

_EXISTING = click.Path(exists=True, dir_okay=False, path_type=Path)
F = TypeVar("F", bound=Callable[..., Any])
_NAME = click.option("--name", default=None, help="Traverse name (default: OUT's folder name).")
_DESCRIPTION = click.option("--description", default=None, help="Free text for the manifest.")
_OVERWRITE = click.option("--overwrite", is_flag=True, help="Replace an existing traverse at OUT.")


def _designate(help_text: str = "The designated target pixel (u = column, v = row).") -> Any:
    return click.option(
        "--designate", nargs=4, type=(int, str, float, float), default=None,
        metavar="FRAME CAMERA U V", help=help_text,
    )  # fmt: skip


def _product_options(time_help: str) -> Callable[[F], F]:
    """The options every product importer (pds3, m2020) takes, in their --help order."""
    options = [
        _NAME,
        click.option(
            "--rover", "rover", type=_EXISTING, default=None,
            help="YAML file with a 'rover' section (manifest layout); default: a nominal rig "
            "built from the first product of each camera.",
        ),
        click.option("--stage", default="approach", show_default=True,
                     help="Stage of every capture."),
        click.option("--time-source", type=click.Choice(["start_time", "sclk"]),
                     default="start_time", show_default=True, help=time_help),
        click.option(
            "--pair-tolerance-s", type=float, default=0.5, show_default=True,
            help="Largest time difference (s) between the images of one frame (a stereo pair).",
        ),
        _designate(),
        _DESCRIPTION,
        _OVERWRITE,
    ]  # fmt: skip

    def apply(f: F) -> F:
        for option in reversed(options):
            f = option(f)
        return f

    return apply


@click.group(name="import")
def import_group() -> None:
    """Write a traverse from rover products (PDS3 / VICAR, Mars 2020 raw products) or ROS bags.

    \b
    Example:
      rovertrack import pds3 msl_trav NRB_701383954RAS_F0933408NCAM00200M1.IMG
    """


@import_group.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.argument("products", metavar="PRODUCT...", nargs=-1, required=True, type=_EXISTING)
@_product_options("START_TIME (UTC) or SPACECRAFT_CLOCK_START_COUNT as time_ns.")
def pds3(
    out: Path,
    products: tuple[Path, ...],
    name: str | None,
    rover: Path | None,
    stage: str,
    time_source: str,
    pair_tolerance_s: float,
    designate: tuple[int, str, float, float] | None,
    description: str | None,
    overwrite: bool,
) -> None:
    """Write the traverse OUT from PDS3 .IMG / .LBL or VICAR .VIC products.

    Camera models (per capture, rover frame) and rover poses come from the labels; the world
    frame is the SITE_FRAME of the first product in time. Images taken together (within
    --pair-tolerance-s, same sequence and drive) become one frame.

    \b
    Example:
      rovertrack import pds3 msl_trav NRB_701383954RAS_F0933408NCAM00200M1.IMG \\
          --designate 0 navcam_right 512 600
    """
    from rovertrack.datasets.importers.pds3 import import_pds3
    from rovertrack.datasets.importers.pds3_product import TimeSource

    source: TimeSource = "sclk" if time_source == "sclk" else "start_time"
    path = import_pds3(
        out,
        products,
        name=name,
        rover=rover,
        stage=stage,
        time_source=source,
        pair_tolerance_s=pair_tolerance_s,
        description=description,
        designation=designate,
        overwrite=overwrite,
    )
    n = len(products)
    click.echo(f"wrote {path} from {n} product{'s' if n > 1 else ''}")


@import_group.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.argument("products", metavar="PRODUCT...", nargs=-1, required=True, type=_EXISTING)
@click.option(
    "--poses",
    type=_EXISTING,
    default=None,
    help="CSV site,drive,x_m,y_m,z_m,qw,qx,qy,qz: the rover pose of each (site, drive) in "
    "the world (the raw metadata has no attitude; docs/dataset-format.md).",
)
@_product_options("date_taken_utc / start_date_time (UTC) or the spacecraft clock as time_ns.")
def m2020(
    out: Path,
    products: tuple[Path, ...],
    poses: Path | None,
    name: str | None,
    rover: Path | None,
    stage: str,
    time_source: str,
    pair_tolerance_s: float,
    designate: tuple[int, str, float, float] | None,
    description: str | None,
    overwrite: bool,
) -> None:
    """Write the traverse OUT from Mars 2020 raw products (Navcam, Hazcam, Mastcam-Z).

    Each PRODUCT is an image (.png / .IMG), its -metadata.json or its PDS4 .xml label; the
    product's other files are found next to it. Models are the delivered images' (tiles and
    subframes as delivered), in the rover frame. What the products lack (the rover's attitude)
    comes from --poses, else is assumed and printed. Left/right images taken together become
    one frame.

    \b
    Example:
      rovertrack import m2020 trav NLF_..._095J01.png NRF_..._095J01.png --poses poses.csv
    """
    from rovertrack.datasets.importers.m2020 import import_m2020
    from rovertrack.datasets.importers.m2020_product import TimeSource

    source: TimeSource = "sclk" if time_source == "sclk" else "start_time"
    result = import_m2020(
        out,
        products,
        poses=poses,
        name=name,
        rover=rover,
        stage=stage,
        time_source=source,
        pair_tolerance_s=pair_tolerance_s,
        description=description,
        designation=designate,
        overwrite=overwrite,
    )
    n = len(products)
    click.echo(f"wrote {result.path} from {n} file{'s' if n > 1 else ''}")
    for line in result.assumptions:
        click.echo(f"assumed: {line}")


@import_group.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.argument("bags", metavar="BAG...", nargs=-1, required=True,
                type=click.Path(exists=True, path_type=Path))  # fmt: skip
@click.option("--map", "map_file", type=_EXISTING, required=True,
              help="MAP.yaml: topics, frames and joints (docs/dataset-format.md).")  # fmt: skip
@_NAME
@_designate("The designated target pixel (u = column, v = row); overrides the map's.")
@_DESCRIPTION
@click.option("--skip-bad", is_flag=True,
              help="Leave bad messages out (listed, with the frames they affect) instead of "
              "refusing the bags.")  # fmt: skip
@_OVERWRITE
def rosbag(
    out: Path,
    bags: tuple[Path, ...],
    map_file: Path,
    name: str | None,
    designate: tuple[int, str, float, float] | None,
    description: str | None,
    skip_bad: bool,
    overwrite: bool,
) -> None:
    """Write the traverse OUT from ROS 1 .bag files or ROS 2 bags (sqlite3, mcap).

    Images and CameraInfo per camera, /tf_static and /tf for the rig, /joint_states for the
    mast, odometry (or PoseWithCovarianceStamped) for the pose and its covariance, as MAP.yaml
    names them; no ROS installation needed. Images taken together become one frame; stops are
    where the rover stands still.

    \b
    Example:
      rovertrack import rosbag trav run3.bag --map docs/examples/rosbag-map.yaml
    """
    from rovertrack.datasets.importers.rosbag import import_rosbag

    result = import_rosbag(
        out, bags, bag_map=map_file, name=name, description=description,
        designation=designate, skip_bad=skip_bad, overwrite=overwrite,
    )  # fmt: skip
    n = len(bags)
    click.echo(
        f"wrote {result.path}: {result.n_frames} frames, {result.n_captures} images from "
        f"{n} bag{'s' if n > 1 else ''}"
    )
    for line in result.notes:
        click.echo(f"note: {line}")
    for line in result.skipped:
        click.echo(f"skipped: {line}")
    for line in result.affected:
        click.echo(f"affected: {line}")
