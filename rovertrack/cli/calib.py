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

    \b
    Example:
      rovertrack calib show NRB_701383954RAS_F0933408NCAM00200M1.IMG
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
    """Print a model's type, parameters, frame, image size and field of view.

    \b
    Example:
      rovertrack calib show my_traverse/cameras/mast_left.cahvor --json
    """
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


def _output_format(dst: Path, fmt: str | None) -> str | None:
    """The format to write ``dst`` in: ``--format``, else the extension's (named by the flag)."""
    from rovertrack.calib.io import FORMATS

    if fmt is not None:
        if fmt not in FORMATS:
            msg = f"--format: unknown format {fmt!r}; known formats: {', '.join(FORMATS)}"
            raise click.BadParameter(msg)
        return fmt
    suffix = dst.suffix.lower()
    if suffix in (".img", ".vic"):
        return None  # the library says why it does not write those
    matches = [name for name, f in FORMATS.items() if suffix in f.extensions]
    if len(matches) == 1:
        return matches[0]
    from rovertrack.errors import CalibrationError

    why = "is ambiguous" if matches else "names no format"
    choices = matches or [name for name, f in FORMATS.items() if f.format is not None]
    msg = (
        f"{dst}: the extension {suffix or '(none)'!r} {why}; pass --format ({' or '.join(choices)})"
    )
    raise CalibrationError(msg)


@calib.command()
@click.argument("src", metavar="IN", type=_EXISTING)
@click.argument("dst", metavar="OUT", type=_PATH)
@click.option(
    "--format",
    "fmt",
    default=None,
    help="Output format when the extension does not say it (e.g. opencv_yaml, ros_yaml, cahvor, "
    "pds3).",
)
@click.option(
    "--fit",
    type=click.Choice(["opencv", "ros"]),
    default=None,
    help="Fit an OpenCV pinhole model with distortion to IN (e.g. a CAHVOR or CAHVORE model) "
    "and write it as OpenCV FileStorage YAML (opencv) or ROS camera_info YAML (ros); prints "
    "the fit's residual over the image.",
)
@click.option(
    "--distortion",
    type=click.Choice(["plumb_bob", "rational_polynomial"]),
    default="plumb_bob",
    show_default=True,
    help="With --fit: OpenCV's 5-coefficient model or the 8-coefficient rational one (better "
    "for wide-angle lenses).",
)
def convert(src: Path, dst: Path, fmt: str | None, fit: str | None, distortion: str) -> None:
    """Convert a camera model file to another format (chosen by OUT's extension or --format).

    A model the target format cannot hold exactly (a CAHVOR or CAHVORE into OpenCV or ROS
    YAML) is refused unless --fit asks for the best-fitting pinhole model instead: fitted by
    least squares over a 64 x 64 grid of the image's pixels (edges included), its residual
    (rms and max, pixels) printed. ROS camera_info holds no pose: the fitted camera's pose in
    IN's frame is printed instead.

    \b
    Examples:
      rovertrack calib convert NRB_701383954RAS_F0933408NCAM00200M1.IMG navcam.cahvor
      rovertrack calib convert haz.cahvore haz_ros.yaml --fit ros --distortion rational_polynomial
    """
    from rovertrack.calib.io import read_camera_model, write_camera_model
    from rovertrack.errors import CalibrationError

    model = read_camera_model(src)
    if fit is None:
        out_fmt = _output_format(dst, fmt)
        try:
            write_camera_model(model, dst, format=out_fmt)
        except CalibrationError as err:
            if out_fmt in ("opencv_yaml", "ros_yaml") and "no OpenCV equivalent" in str(err):
                fit_as = "ros" if out_fmt == "ros_yaml" else "opencv"
                msg = f"{err}; --fit {fit_as} writes the best-fitting pinhole model instead"
                raise CalibrationError(msg) from err
            raise
        click.echo(f"wrote {model.kind} model to {dst}")
        return
    wanted = {"opencv": "opencv_yaml", "ros": "ros_yaml"}[fit]
    if fmt is not None and fmt != wanted:
        msg = f"--format {fmt} contradicts --fit {fit} (which writes {wanted})"
        raise click.BadParameter(msg)
    from rovertrack.calib.fit import fit_pinhole
    from rovertrack.geometry import T_to_q_wxyz_t, rpy_from_R

    result = fit_pinhole(model, distortion=distortion)  # type: ignore[arg-type]
    nu, nv = result.grid_shape
    click.echo(
        f"fitted a pinhole model ({distortion}) to the {model.kind} model: residual "
        f"{result.rms_px:.4f} px rms, {result.max_px:.4f} px max over {result.n_points} pixels "
        f"({nu} x {nv} grid, points {result.range_m:g} m along each ray)"
    )
    if result.n_left_out:
        click.echo(
            f"  {result.n_left_out} grid pixels left out: their rays are beyond 85 deg off the "
            "axis or outside the fitted model's domain"
        )
    if result.max_px > 0.5 and distortion == "plumb_bob":
        click.echo("  note: --distortion rational_polynomial may fit a wide-angle lens better")
    write_camera_model(result.model, dst, format=wanted)
    if fit == "ros":
        T = result.model.T_frame_from_cam
        q, t = T_to_q_wxyz_t(T)
        frame = model.frame or "the model's frame"
        click.echo(
            f"  camera_info holds no pose; the camera (x right, y down, z forward) in {frame}: "
            f"xyz_m {_fmt([float(x) for x in t])}, "
            f"rpy_rad {_fmt([float(x) for x in rpy_from_R(T[:3, :3])])}, "
            f"q_wxyz {_fmt([float(x) for x in q])}"
        )
    click.echo(f"wrote PINHOLE model to {dst}")


@calib.command()
@click.argument("model", type=_EXISTING)
@click.option(
    "-o", "--out", "out", type=_PATH, required=True, help="Model file to write (format as convert)."
)
@click.option("--to-frame", default=None, help="The frame to express the model in.")
@click.option(
    "--rover",
    "rover_file",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="Rover description (YAML, traverse manifest or folder) whose frames --to-frame and "
    "--from-frame name.",
)
@click.option(
    "--from-frame",
    default=None,
    help="With --rover: the rig frame MODEL is in now (default: the frame MODEL names).",
)
@click.option(
    "--joints",
    multiple=True,
    metavar="NAME=RAD,...",
    help="With --rover: joint angles on the way, radians, e.g. --joints pan=0.1,tilt=-0.3.",
)
@click.option(
    "--transform",
    default=None,
    metavar="NUMBERS",
    help="Instead of --rover: T_new_from_old as 16 numbers (row-major 4x4) or 6 (x y z in m, "
    "roll pitch yaw in rad, URDF).",
)
@click.option(
    "--own-frame",
    is_flag=True,
    help="Instead of --rover: the camera's own frame (C at the origin, A along +z), named "
    "--to-frame; prints that frame's pose in the old one.",
)
@click.option(
    "--format", "fmt", default=None, help="Output format when OUT's extension does not say it."
)
def move(
    model: Path,
    out: Path,
    to_frame: str | None,
    rover_file: Path | None,
    from_frame: str | None,
    joints: tuple[str, ...],
    transform: str | None,
    own_frame: bool,
    fmt: str | None,
) -> None:
    """Express a camera model in another frame (same camera, new vectors or pose).

    Three ways, one per call: through a rig's kinematics (--rover, --to-frame, the joint
    angles on the way with --joints), by a given transform T_new_from_old (--transform), or
    into the camera's own frame (--own-frame), which is what a traverse's cameras/ files hold;
    the pose printed then is the camera's frames entry (T_parent_from_child, xyz_m / rpy_rad)
    when the old frame is its parent.

    \b
    Examples:
      rovertrack calib move navcam_rover.cahvor --rover rover.yaml --from-frame rover \\
          --to-frame mast_left --joints pan=0.52,tilt=-0.31 -o mast_left.cahvor
      rovertrack calib move navcam_rover.cahvor --own-frame --to-frame mast_left -o own.cahvor
      rovertrack calib move cam.yaml --transform "0.1 0 -1.2 0 0 1.5708" --to-frame rover -o r.yaml
    """
    from rovertrack.calib.io import read_camera_model, write_camera_model
    from rovertrack.calib.move import (
        move_in_rig,
        move_to_own_frame,
        parse_joint_values,
        parse_transform,
    )

    ways = [name for name, on in (("--rover", rover_file is not None),
            ("--transform", transform is not None), ("--own-frame", own_frame)) if on]  # fmt: skip
    if len(ways) != 1:
        msg = f"give one of --rover, --transform, --own-frame (got {', '.join(ways) or 'none'})"
        raise click.UsageError(msg)
    if rover_file is None and (from_frame is not None or joints):
        raise click.UsageError("--from-frame and --joints need --rover")
    cam = read_camera_model(model)
    old = cam.frame or "(unnamed frame)"
    if rover_file is not None:
        from rovertrack.datasets.rover_file import read_rover_file

        if to_frame is None:
            raise click.UsageError("--rover needs --to-frame")
        rig = read_rover_file(rover_file)
        angles = parse_joint_values(joints, name="--joints")
        moved, T = move_in_rig(cam, rig, to_frame, from_frame=from_frame, joints=angles)
        old = from_frame or old
        what = f"T_{to_frame}_from_{old}"
    elif transform is not None:
        T = parse_transform(transform, name="--transform")
        moved = cam.transformed(T, frame=to_frame)
        what = "T_new_from_old"
    else:
        moved, T = move_to_own_frame(cam, to_frame)
        what = f"T_{old}_from_{to_frame or 'cam'} (the camera's pose)"
    _echo_transform(what, T)
    write_camera_model(moved, out, format=_output_format(out, fmt))
    click.echo(f"wrote {moved.kind} model in frame {moved.frame or '(unnamed)'} to {out}")


def _echo_transform(what: str, T: Any) -> None:
    from rovertrack.geometry import rpy_from_R

    click.echo(f"{what}:")
    for row in np.asarray(T):
        click.echo("  [" + ", ".join(f"{float(x):.10g}" for x in row) + "]")
    xyz = [float(x) for x in np.asarray(T)[:3, 3]]
    rpy = [float(x) for x in rpy_from_R(np.asarray(T)[:3, :3])]
    click.echo(f"  xyz_m: {_fmt(xyz)}, rpy_rad: {_fmt(rpy)}")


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
    """Project 3D points to pixels (u = column, v = row, (0, 0) = centre of the top-left pixel).

    \b
    Example:
      rovertrack calib project navcam.cahvor --points points.csv --out pixels.csv
    """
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
    """Turn pixels into rays (origin and unit direction in the model's frame).

    \b
    Example:
      rovertrack calib unproject navcam.cahvor --pixels pixels.csv --out rays.csv
    """
    from rovertrack.calib.io import read_camera_model
    from rovertrack.fileio import read_csv_columns, write_csv_columns

    cam = read_camera_model(model)
    px = read_csv_columns(pixels_csv, ["u", "v"])
    origins, dirs = cam.unproject(px)
    write_csv_columns(out_csv, ["ox", "oy", "oz", "dx", "dy", "dz"], np.hstack([origins, dirs]))
    bad = int(np.isnan(dirs).any(axis=1).sum())
    click.echo(f"unprojected {len(px)} pixels to {out_csv} ({bad} outside the model's domain)")
