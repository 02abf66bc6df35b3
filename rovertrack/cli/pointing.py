"""``rovertrack point`` and ``rovertrack designate``: exact mast pointing and pixel -> 3D."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

if TYPE_CHECKING:
    from rovertrack.datasets.schema import RangeSpec

__all__ = ["designate", "point", "range_options", "range_spec"]

EXIT_UNREACHABLE = 1

F = TypeVar("F", bound=Callable[..., Any])


def range_options(func: F) -> F:
    """``--range-m``, ``--range-sigma-m``, ``--mesh``, ``--dem``, ``--dem-origin``, ``--depth``:
    the range source of a designation without a stereo partner (``range_spec`` reads them)."""
    options = [
        click.option(
            "--range-m",
            type=click.FloatRange(min=0.0, min_open=True),
            default=None,
            help="Designate from one camera at this range along the pixel's ray (metres); "
            "needs --range-sigma-m.",
        ),
        click.option(
            "--range-sigma-m",
            type=click.FloatRange(min=0.0),
            default=None,
            help="Sigma of --range-m or of the range map (metres), or of the --mesh / --dem "
            "surface along its normal.",
        ),
        click.option(
            "--mesh",
            type=click.Path(dir_okay=False, exists=True, path_type=Path),
            default=None,
            help="Terrain mesh (PLY/OBJ, world frame) to cast the designated ray on.",
        ),
        click.option(
            "--dem",
            type=click.Path(dir_okay=False, exists=True, path_type=Path),
            default=None,
            help="GeoTIFF DEM (projected, metres) to cast the designated ray on.",
        ),
        click.option(
            "--dem-origin",
            nargs=3,
            type=float,
            default=None,
            metavar="E N H",
            help="The world frame's origin in the DEM's map coordinates (default 0 0 0).",
        ),
        click.option(
            "--depth",
            "use_depth",
            is_flag=True,
            help="Designate from one camera with the capture's range map (its depth column).",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def range_spec(
    range_m: float | None,
    range_sigma_m: float | None,
    mesh: Path | None,
    dem: Path | None,
    dem_origin: tuple[float, float, float] | None,
    use_depth: bool,
) -> RangeSpec | None:
    """The :class:`~rovertrack.datasets.schema.RangeSpec` the range options give, or None.

    Raises
    ------
    click.UsageError
        Two sources, a stated range or a surface without its sigma, ``--dem-origin`` alone.
    """
    from rovertrack.datasets.schema import RangeSpec
    from rovertrack.pointing.one_camera import DEFAULT_DEPTH_SIGMA_M

    given = [
        n
        for n, v in (
            ("--range-m", range_m),
            ("--mesh", mesh),
            ("--dem", dem),
            ("--depth", use_depth),
        )
        if v
    ]
    if len(given) > 1:
        msg = f"give one range source, got {' and '.join(given)}"
        raise click.UsageError(msg)
    if dem_origin is not None and dem is None:
        raise click.UsageError("--dem-origin: only with --dem")
    if not given:
        if range_sigma_m is not None:
            raise click.UsageError(
                "--range-sigma-m: give it with --range-m, --mesh, --dem or --depth"
            )
        return None
    if use_depth:
        sigma = DEFAULT_DEPTH_SIGMA_M if range_sigma_m is None else range_sigma_m
        return RangeSpec("depth", sigma)
    if range_sigma_m is None:
        msg = f"{given[0]}: give its uncertainty with --range-sigma-m (metres)"
        raise click.UsageError(msg)
    if range_m is not None:
        return RangeSpec("stated", range_sigma_m, range_m=range_m)
    path = mesh if mesh is not None else dem
    assert path is not None
    origin = (0.0, 0.0, 0.0) if dem_origin is None else dem_origin
    kind = "mesh" if mesh is not None else "dem"
    return RangeSpec(kind, range_sigma_m, path=str(path.resolve()), origin_enu_m=origin)


def _finite_or_none(x: Any) -> Any:
    """JSON-safe values: NaN and inf become null, arrays lists."""
    import numpy as np

    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite_or_none(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


@click.command("point")
@click.argument("rover_file", type=click.Path(exists=True, path_type=Path))
@click.option("--camera", required=True, help="Mast camera to point, e.g. mast_left.")
@click.option(
    "--target",
    nargs=3,
    type=float,
    required=True,
    metavar="X Y Z",
    help="Target in the rover frame (x forward, y right, z down), metres.",
)
@click.option(
    "--pixel",
    nargs=2,
    type=float,
    default=None,
    metavar="U V",
    help="Pixel to put the target on (default: the image centre).",
)
@click.option("--naive", is_flag=True, help="Aim the head as if the camera sat on the axes.")
def point(
    rover_file: Path,
    camera: str,
    target: tuple[float, float, float],
    pixel: tuple[float, float] | None,
    naive: bool,
) -> None:
    """Pan and tilt that put TARGET on a pixel of CAMERA, as JSON.

    ROVER_FILE is a rover description (YAML), a traverse manifest or a traverse folder. Prints
    pan_rad, tilt_rad, residual_px, status (ok / unreachable) and reason; exits 1 when the
    target is unreachable, 2 on bad input.

    \b
    Example:
      rovertrack point out/demo/traverse --camera mast_left --target 8.0 0.5 0.2
    """
    from rovertrack.datasets.rover_file import read_rover_file
    from rovertrack.pointing import point_camera, point_camera_naive

    rig = read_rover_file(rover_file)
    solve = point_camera_naive if naive else point_camera
    res = solve(rig, camera, list(target), pixel=None if pixel is None else list(pixel))
    click.echo(json.dumps(_finite_or_none(res.to_dict()), indent=2))
    if res.status != "ok":
        raise SystemExit(EXIT_UNREACHABLE)


@click.command("designate")
@click.argument("traverse", type=click.Path(exists=True, path_type=Path))
@click.option("--frame", "frame", type=int, required=True, help="Frame index of the capture.")
@click.option("--pixel", nargs=2, type=float, required=True, metavar="U V", help="Left pixel.")
@click.option(
    "--pair",
    default=None,
    help="Stereo pair name (rover.stereo_pairs); default: the pair of the designation's camera.",
)
@click.option(
    "--camera",
    default=None,
    help="Camera of the pixel for a one-camera designation (default: the designation's).",
)
@click.option("--sigma-px", type=float, default=0.3, show_default=True, help="Matching error.")
@click.option(
    "--joint-sigma-rad",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Pointing accuracy of the mast head (per joint), added to the covariance.",
)
@range_options
def designate(
    traverse: Path,
    frame: int,
    pixel: tuple[float, float],
    pair: str | None,
    camera: str | None,
    sigma_px: float,
    joint_sigma_rad: float,
    range_m: float | None,
    range_sigma_m: float | None,
    mesh: Path | None,
    dem: Path | None,
    dem_origin: tuple[float, float, float] | None,
    use_depth: bool,
) -> None:
    """The 3D point (rover and world frames) under a left-image pixel, with its uncertainty.

    Matches the pixel along the epipolar line of the right image of the pair (NCC, then
    sub-pixel), triangulates it, and prints JSON. Without a stereo partner (or with a range
    source given) the point is on the pixel's ray at a range from --range-m, the capture's
    range map (--depth, the default without a partner when the capture has one), a --mesh or
    a --dem; ``method`` says which. Where the traverse holds the true pose and a range map,
    the true point of that pixel and the error are printed too. Exits 1 when the pixel cannot
    be located (the reason is printed), 2 on bad input (no partner and no range source).

    \b
    Examples:
      rovertrack designate out/demo/traverse --frame 0 --pixel 512 400
      rovertrack designate TRAVERSE --frame 0 --pixel 512 400 --range-m 12 --range-sigma-m 0.5
    """
    import numpy as np

    from rovertrack.datasets import open_traverse
    from rovertrack.errors import DatasetError
    from rovertrack.pointing import with_joint_uncertainty
    from rovertrack.pointing.designation import designate as run
    from rovertrack.pointing.one_camera import designate_one_camera, range_source_for

    given = range_spec(range_m, range_sigma_m, mesh, dem, dem_origin, use_depth)
    with open_traverse(traverse) as tr:
        rig = tr.rig
        des_cam = tr.designation.camera if tr.designation else None
        if camera is not None and camera not in rig.cameras:
            msg = f"--camera {camera!r}: no such camera; cameras: {sorted(rig.cameras)}"
            raise DatasetError(msg)
        left_name = camera
        right_name: str | None = None
        if pair is not None:
            if pair not in rig.stereo_pairs:
                msg = f"--pair {pair!r}: not a stereo pair; pairs: {sorted(rig.stereo_pairs)}"
                raise DatasetError(msg)
            left_name, right_name = rig.stereo_pairs[pair]
        else:
            want = camera or des_cam
            pairs = [n for n, (left, _) in rig.stereo_pairs.items() if left == want]
            if not pairs and camera is None:
                pairs = [
                    n
                    for n, (left, _) in rig.stereo_pairs.items()
                    if any(c.frame == frame and c.camera == left for c in tr.captures)
                ]
            if pairs:
                pair = pairs[0]
                left_name, right_name = rig.stereo_pairs[pair]
            elif left_name is None:
                at = [c.camera for c in tr.captures if c.frame == frame]
                left_name = des_cam if des_cam in at else (at[0] if len(at) == 1 else None)
            if left_name is None:
                msg = f"{traverse}: frame {frame} has no left image of a stereo pair"
                raise DatasetError(msg)
        cl = tr.capture(frame, left_name)
        has_right = right_name is not None and any(
            c.frame == frame and c.camera == right_name for c in tr.captures
        )
        d = tr.designation
        manifest_range = d.range if d and (d.frame, d.camera) == (frame, left_name) else None
        stereo = given is None and manifest_range is None and has_right
        spec = None if stereo else range_source_for(tr, cl, given)
        if spec is None and not stereo:
            msg = (
                f"{traverse}: {left_name} at frame {frame} has no stereo partner image and no "
                "range source: give --range-m R --range-sigma-m S, --mesh FILE, --dem FILE "
                "or a depth column"
            )
            raise DatasetError(msg)
        if spec is None:
            assert right_name is not None
            cr = tr.capture(frame, right_name)
            res = run(
                tr.image(cl),
                tr.image(cr),
                tr.camera_model(cl, "rover"),
                tr.camera_model(cr, "rover"),
                list(pixel),
                T_world_from_rover=cl.T_world_from_rover_est,
                pose_cov=cl.pose_cov_est,
                sigma_px=sigma_px,
            )
        else:
            res = designate_one_camera(
                tr, cl, list(pixel), spec, sigma_px=sigma_px, pose_cov=cl.pose_cov_est
            )
        if joint_sigma_rad > 0 and left_name in rig.mast_cameras:
            res = with_joint_uncertainty(
                res,
                rig,
                left_name,
                tr.joints(cl),
                np.eye(2) * joint_sigma_rad**2,
                T_world_from_rover=cl.T_world_from_rover_est,
            )
        out: dict[str, Any] = {
            "traverse": str(traverse),
            "frame": frame,
            "pair": pair if spec is None else None,
            "camera": left_name,
            "method": res.method,
            "range_source": None if spec is None else spec.describe(),
            "status": res.status,
            "reason": res.reason,
            "pixel_left": res.pixel_left,
            "pixel_right": res.pixel_right,
            "score": res.score,
            "point_rover_m": res.point_rover,
            "cov_rover_m2": res.cov_rover,
            "point_world_m": res.point_world,
            "cov_world_m2": res.cov_world,
            "range_m": res.range_m,
            "range_sigma_m": res.range_sigma_m,
        }
        depth = tr.depth(cl)
        if depth is not None and cl.T_world_from_rover_true is not None:
            true_model = tr.camera_model(cl, "world", which="true")
            u, v = pixel
            r = float(depth[round(v), round(u)])
            origin, direction = true_model.unproject(np.array(pixel))
            truth = origin + r * direction
            out["truth"] = {
                "point_world_m": truth,
                "note": "from the range map at the nearest pixel and the true pose",
                "error_m": float(np.linalg.norm(res.point_world - truth))
                if res.status == "ok"
                else None,
            }
    click.echo(json.dumps(_finite_or_none(out), indent=2))
    if res.status != "ok":
        raise SystemExit(EXIT_UNREACHABLE)
