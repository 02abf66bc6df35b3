"""``rovertrack calib``: inspect, convert and use camera models (thin wrappers)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click
import numpy as np

_PATH = click.Path(dir_okay=False, path_type=Path)
_EXISTING = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.group()
def calib() -> None:
    """Inspect, convert and use camera models.

    MODEL files may be JPL .cahv/.cahvor/.cahvore text, PDS3 products or labels (.IMG, .LBL),
    VICAR (.VIC), Mars 2020 raw-image JSON, OpenCV FileStorage YAML or ROS camera_info YAML;
    the format is chosen by content.
    """


def _describe(model: Any, path: Path) -> dict[str, Any]:
    hfov, vfov = model.field_of_view()
    return {
        "file": str(path),
        "type": model.kind,
        "frame": model.frame,
        "width": model.width,
        "height": model.height,
        "hfov_deg": None if math.isnan(hfov) else math.degrees(hfov),
        "vfov_deg": None if math.isnan(vfov) else math.degrees(vfov),
        "parameters": model.parameters(),
    }


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, list | tuple):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    return str(value)


@calib.command()
@click.argument("model", type=_EXISTING)
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def show(model: Path, as_json: bool) -> None:
    """Print a model's type, parameters, frame, image size and field of view."""
    from rovertrack.calib.io import read_camera_model

    info = _describe(read_camera_model(model), model)
    if as_json:
        click.echo(json.dumps(info, indent=2))
        return
    fov = (
        "n/a"
        if info["hfov_deg"] is None or info["vfov_deg"] is None
        else f"{info['hfov_deg']:.3f} x {info['vfov_deg']:.3f} deg (h x v)"
    )
    click.echo(f"file:          {info['file']}")
    click.echo(f"type:          {info['type']}")
    click.echo(f"frame:         {info['frame'] or '(not named)'}")
    click.echo(f"image size:    {info['width']} x {info['height']} px")
    click.echo(f"field of view: {fov}")
    click.echo("parameters:")
    for key, value in info["parameters"].items():
        click.echo(f"  {key:<12} {_fmt(value)}")


@calib.command()
@click.argument("src", metavar="IN", type=_EXISTING)
@click.argument("dst", metavar="OUT", type=_PATH)
@click.option(
    "--format",
    "fmt",
    default=None,
    help="Output format when the extension does not say it (e.g. opencv, ros, cahvor, pds3).",
)
def convert(src: Path, dst: Path, fmt: str | None) -> None:
    """Convert a camera model file to another format (chosen by OUT's extension)."""
    from rovertrack.calib.io import read_camera_model, write_camera_model

    model = read_camera_model(src)
    write_camera_model(model, dst, format=fmt)
    click.echo(f"wrote {model.kind} model to {dst}")


@calib.command()
@click.argument("model", type=_EXISTING)
@click.option(
    "--points",
    "points_csv",
    type=_EXISTING,
    required=True,
    help="CSV with header x,y,z (metres, in the model's frame).",
)
@click.option(
    "--out",
    "out_csv",
    type=_PATH,
    required=True,
    help="CSV to write with header u,v (pixels; empty where a point does not project).",
)
def project(model: Path, points_csv: Path, out_csv: Path) -> None:
    """Project 3D points to pixels (u = column, v = row, (0, 0) = centre of the top-left pixel)."""
    from rovertrack.calib.io import read_camera_model
    from rovertrack.fileio import read_csv_columns, write_csv_columns

    cam = read_camera_model(model)
    pts = read_csv_columns(points_csv, ["x", "y", "z"])
    uv = cam.project(pts)
    write_csv_columns(out_csv, ["u", "v"], uv)
    bad = int(np.isnan(uv).any(axis=1).sum())
    click.echo(f"projected {len(pts)} points to {out_csv} ({bad} do not project)")


@calib.command()
@click.argument("model", type=_EXISTING)
@click.option(
    "--pixels", "pixels_csv", type=_EXISTING, required=True, help="CSV with header u,v (pixels)."
)
@click.option(
    "--out",
    "out_csv",
    type=_PATH,
    required=True,
    help="CSV to write with header ox,oy,oz,dx,dy,dz (ray origin in metres, unit direction).",
)
def unproject(model: Path, pixels_csv: Path, out_csv: Path) -> None:
    """Turn pixels into rays (origin and unit direction in the model's frame)."""
    from rovertrack.calib.io import read_camera_model
    from rovertrack.fileio import read_csv_columns, write_csv_columns

    cam = read_camera_model(model)
    px = read_csv_columns(pixels_csv, ["u", "v"])
    origins, dirs = cam.unproject(px)
    write_csv_columns(out_csv, ["ox", "oy", "oz", "dx", "dy", "dz"], np.hstack([origins, dirs]))
    bad = int(np.isnan(dirs).any(axis=1).sum())
    click.echo(f"unprojected {len(px)} pixels to {out_csv} ({bad} outside the model's domain)")
