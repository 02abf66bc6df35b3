"""Import a traverse from Mars 2020 raw products (PNG / IMG with JSON metadata or PDS4 labels).

:func:`import_m2020` reads every product (:func:`~.m2020_product.read_m2020_product`) and
writes a traverse with :class:`~rovertrack.datasets.writer.TraverseWriter`, in the shape of
:func:`~rovertrack.datasets.importers.import_pds3`:

* frames: in time order, a product joins the current frame when it is within
  ``pair_tolerance_s`` of the frame's first product, has the same sequence and
  ``(site, drive)``, and its camera is not in the frame yet (a stereo pair);
* stops: distinct ``(site, drive)``; captures: ``stage`` for all, the per-capture model
  (delivered image, rover frame) in the ``model`` column;
* rover pose, per ``(site, drive)``: from the poses file when given (:func:`read_poses`; its
  frame is the world), else the PDS4 label's ``ROVER_NAV_FRAME`` in its ``SITE_FRAME``, else
  the metadata's ``xyz`` with a level attitude heading north (the raw JSON has no attitude:
  said in the result's ``assumptions``, printed and kept in the manifest). Without a poses
  file the world is the ``SITE_FRAME`` of the products' site, and one site is required.

Everything is read and checked before the first file is written, and the writer writes the
manifest last: a refused import leaves no traverse (or an unfinished folder, never one that
looks complete).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack import __version__
from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.datasets.importers.m2020_product import (
    M2020Product,
    TimeSource,
    product_files,
    read_m2020_product,
)
from rovertrack.datasets.importers.rig import nominal_rig
from rovertrack.errors import DatasetError
from rovertrack.fileio import read_text
from rovertrack.geometry import R_from_q_wxyz, make_T, nearest_rotation

__all__ = ["POSE_COLUMNS", "M2020Import", "group_m2020_frames", "import_m2020", "read_poses"]

POSE_COLUMNS = ("site", "drive", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")


@dataclass(frozen=True)
class M2020Import:
    """What :func:`import_m2020` wrote and what it had to assume.

    Attributes
    ----------
    path : pathlib.Path
        The traverse folder.
    assumptions : tuple of str
        One line per assumption (also in the manifest's ``provenance.parameters.assumed``).
    """

    path: Path
    assumptions: tuple[str, ...]


def read_poses(path: str | os.PathLike[str]) -> dict[tuple[int, int], tuple[FloatArray, bool]]:
    """Read a poses file: the rover pose of each ``(site, drive)`` in the traverse's world.

    A CSV file with the header ``site,drive,x_m,y_m,z_m,qw,qx,qy,qz`` (lines starting with
    ``#`` are comments): ``T_world_from_rover`` of the rover frame (x forward, y right, z down)
    at that site and drive, position in metres and rotation as a unit quaternion, scalar first.
    Empty ``x_m,y_m,z_m`` cells take the products' ``xyz`` (their site frame: the world is then
    that site's frame).

    Returns
    -------
    dict
        ``{(site, drive): (T_world_from_rover (4, 4), position_given)}``.

    Raises
    ------
    DatasetError
        Naming the file and the line: a missing column, a value that is not a number, a
        quaternion that is not of unit norm (within 1e-3), a (site, drive) given twice.
    """
    p, text = read_text(path, what="the poses file")  # a FIFO is refused, not waited on
    lines = [
        (i, ln) for i, ln in enumerate(text.splitlines(), 1) if not ln.lstrip().startswith("#")
    ]
    lines = [(i, ln) for i, ln in lines if ln.strip()]
    if not lines:
        msg = f"{p}: empty poses file (expected the header {','.join(POSE_COLUMNS)})"
        raise DatasetError(msg)
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in lines)))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in POSE_COLUMNS if c not in header]
    if missing:
        msg = (
            f"{p}: line {lines[0][0]}: missing columns {missing} (header {','.join(POSE_COLUMNS)})"
        )
        raise DatasetError(msg)
    out: dict[tuple[int, int], tuple[FloatArray, bool]] = {}
    for (lineno, _), row in zip(lines[1:], reader, strict=True):
        cells = dict(zip(header, (c.strip() for c in row), strict=False))
        where = f"{p}: line {lineno}"
        try:
            key = (int(cells["site"]), int(cells["drive"]))
        except (KeyError, ValueError) as err:
            msg = f"{where}: site, drive: expected integers, got {row[:2]}"
            raise DatasetError(msg) from err
        if key in out:
            msg = f"{where}: site {key[0]} drive {key[1]} given twice"
            raise DatasetError(msg)
        xyz_cells = [cells.get(k, "") for k in ("x_m", "y_m", "z_m")]
        given = any(xyz_cells)
        try:
            q = np.array([float(cells[k]) for k in ("qw", "qx", "qy", "qz")])
            t = np.array([float(c) for c in xyz_cells]) if given else np.zeros(3)
        except (KeyError, ValueError) as err:
            msg = f"{where}: expected numbers in {', '.join(POSE_COLUMNS[2:])}, got {row[2:]}"
            raise DatasetError(msg) from err
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
            msg = f"{where}: expected finite numbers, got {row[2:]}"
            raise DatasetError(msg)
        if abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
            msg = f"{where}: qw,qx,qy,qz: not a unit quaternion (norm {np.linalg.norm(q):.6g})"
            raise DatasetError(msg)
        R = nearest_rotation(R_from_q_wxyz(q / np.linalg.norm(q)))
        out[key] = (make_T(R, t), given)
    return out


def group_m2020_frames(
    products: Sequence[M2020Product], *, pair_tolerance_s: float = 0.5
) -> list[list[M2020Product]]:
    """Group products, sorted by time, into capture frames (see the module notes).

    Raises
    ------
    DatasetError
        If two products are of the same camera at the same time (a product given twice).
    """
    tolerance_ns = round(pair_tolerance_s * 1e9)
    frames: list[list[M2020Product]] = []
    seen: dict[tuple[str, int], M2020Product] = {}
    for p in sorted(products, key=lambda q: (q.time_ns, q.camera, q.stem)):
        other = seen.setdefault((p.camera, p.time_ns), p)
        if other is not p:
            msg = f"{p.path}: same camera ({p.camera}) and time as {other.path}: given twice?"
            raise DatasetError(msg)
        f = frames[-1] if frames else None
        joins = (
            f is not None
            and p.time_ns - f[0].time_ns <= tolerance_ns
            and p.camera not in {q.camera for q in f}
            and (p.site, p.drive) == (f[0].site, f[0].drive)
            and (None in (p.sequence_id, f[0].sequence_id) or p.sequence_id == f[0].sequence_id)
        )
        if joins and f is not None:
            f.append(p)
        else:
            frames.append([p])
    return frames


def _poses(
    items: Sequence[M2020Product], poses_path: Path | None
) -> tuple[dict[int, FloatArray], dict[str, Any], list[str]]:
    """``T_world_from_rover`` per product (by id), the world's description, the assumptions."""
    out: dict[int, FloatArray] = {}
    assumed: list[str] = []
    if poses_path is not None:
        table = read_poses(poses_path)
        from_xyz = False
        for p in items:
            key = (p.site, p.drive)
            if None in key or key not in table:
                msg = f"{p.path}: site {p.site} drive {p.drive}: not in the poses file {poses_path}"
                raise DatasetError(msg)
            T, given = table[(int(key[0] or 0), int(key[1] or 0))]
            if not given:
                if p.position_site_m is None:
                    msg = (
                        f"{poses_path}: site {p.site} drive {p.drive}: no x_m,y_m,z_m, and "
                        f"{p.path} has no xyz"
                    )
                    raise DatasetError(msg)
                T = T.copy()
                T[:3, 3] = p.position_site_m
                from_xyz = True
            out[id(p)] = T
        if from_xyz:
            assumed.append(
                "position: the metadata's xyz where the poses file leaves x_m,y_m,z_m empty "
                "(the world is then that site's SITE_FRAME)"
            )
        return out, {"frame": "poses file", "of": poses_path.name}, assumed
    sites = sorted({p.site for p in items}, key=lambda s: (s is None, s))
    if len(sites) > 1:
        msg = (
            f"products from sites {sites}: raw Mars 2020 metadata links no site frames; give "
            "a poses file (--poses) with every (site, drive) in one world frame"
        )
        raise DatasetError(msg)
    level: list[tuple[Any, Any]] = []
    for p in items:
        if p.T_site_from_rover is not None:
            out[id(p)] = p.T_site_from_rover
        elif p.position_site_m is not None:
            out[id(p)] = make_T(np.eye(3), p.position_site_m)
            if (p.site, p.drive) not in level:
                level.append((p.site, p.drive))
        else:
            msg = (
                f"{p.path}: no rover position (no 'xyz' key, no PDS4 label pose); give a poses "
                "file (--poses)"
            )
            raise DatasetError(msg)
    if level:
        stops = ", ".join(f"site {s} drive {d}" for s, d in level)
        assumed.append(
            f"rover attitude: level, heading north (identity in SITE_FRAME) at {stops}: the "
            "raw metadata has none (give --poses for the real attitude)"
        )
        assumed.append("position: the metadata's xyz, as the rover origin in its SITE_FRAME")
    return out, {"frame": "SITE_FRAME", "site": sites[0]}, assumed


def import_m2020(
    out: str | os.PathLike[str],
    products: Sequence[str | os.PathLike[str]],
    *,
    poses: str | os.PathLike[str] | None = None,
    name: str | None = None,
    rover: Rig | str | os.PathLike[str] | None = None,
    stage: str = "approach",
    time_source: TimeSource = "start_time",
    pair_tolerance_s: float = 0.5,
    description: str | None = None,
    designation: tuple[int, str, float, float] | None = None,
    overwrite: bool = False,
) -> M2020Import:
    """Write a traverse from Mars 2020 raw products.

    Parameters
    ----------
    out : str or path-like
        The traverse folder to write.
    products : sequence of str or path-like
        Each product's image, ``-metadata.json`` or PDS4 ``.xml`` (its other files are found
        next to it), in any order; a product named by several of its files counts once.
    poses : str or path-like, optional
        A poses file (:func:`read_poses`).
    name, rover, stage, time_source, pair_tolerance_s, description, designation, overwrite
        As for :func:`~rovertrack.datasets.importers.import_pds3`.

    Returns
    -------
    M2020Import

    Raises
    ------
    DatasetError, CalibrationError
        For a product the importer cannot use (the message names its file and key), products
        of several sites without a poses file, a (site, drive) the poses file lacks, a camera
        the rig lacks. Nothing is written then.
    """
    from rovertrack.datasets.writer import TraverseWriter  # the writer's codecs: only here

    if not products:
        msg = "import_m2020: no products given"
        raise DatasetError(msg)
    if not pair_tolerance_s >= 0.0:
        msg = f"import_m2020: pair_tolerance_s: expected >= 0 seconds, got {pair_tolerance_s}"
        raise DatasetError(msg)
    unique: dict[tuple[Path, str], str | os.PathLike[str]] = {}
    for given in products:
        stem = product_files(given)[0]
        unique.setdefault((Path(given).resolve().parent, stem), given)
    read = [read_m2020_product(p, time_source=time_source) for p in unique.values()]
    frames = group_m2020_frames(read, pair_tolerance_s=pair_tolerance_s)
    items = [p for f in frames for p in f]
    images = {id(p): p.image() for p in items}  # every image read before anything is written
    if designation is not None:
        f_des, cam_des = int(designation[0]), str(designation[1])
        if not (0 <= f_des < len(frames) and cam_des in {p.camera for p in frames[f_des]}):
            have = [(i, p.camera) for i, f in enumerate(frames) for p in f]
            msg = f"designation: no capture of camera {cam_des} at frame {f_des} (captures: {have})"
            raise DatasetError(msg)
    poses_path = None if poses is None else Path(poses)
    T_world, world, assumed = _poses(items, poses_path)
    if any(p.label_path is None for p in items):
        assumed.append("camera model frame: ROVER_NAV_FRAME (the metadata JSON names none)")
    bits: dict[str, int] = {}
    for p in items:
        img = images[id(p)]
        b = p.bits if p.bits and int(img.max()) < 2**p.bits else 8 * img.dtype.itemsize
        bits[p.camera] = max(bits.get(p.camera, 1), b)
    if rover is None:
        rig, rig_source = nominal_rig([p.view() for p in items]), "nominal"
    elif isinstance(rover, Rig):
        rig, rig_source = rover, "given"
    else:
        from rovertrack.datasets.rover_file import read_rover_file

        rig, rig_source = read_rover_file(Path(rover)), Path(rover).name
    missing = sorted({p.camera for p in items} - set(rig.cameras))
    if missing:
        msg = f"rig ({rig_source}): no camera {missing} (cameras: {sorted(rig.cameras)})"
        raise DatasetError(msg)
    stops: dict[tuple[Any, ...], int] = {}
    stop_of = [
        stops.setdefault((f[0].site, f[0].drive) if f[0].drive is not None else (i,), len(stops))
        for i, f in enumerate(frames)
    ]
    provenance = {
        "generator": "rovertrack import m2020",
        "version": __version__,
        "parameters": {
            "products": [p.stem for p in items],
            "world": world,
            "time_source": time_source,
            "pair_tolerance_s": pair_tolerance_s,
            "stage": stage,
            "rig": rig_source,
            "assumed": list(assumed),
        },
    }
    text = description
    if text is None:
        n = len(items)
        where = world.get("of") or f"SITE_FRAME {world.get('site')}"
        text = f"{n} Mars 2020 product{'s' if n > 1 else ''}; world = {where}; per-capture models"
        text += "".join(f"; assumed {a}" for a in assumed)
    writer = TraverseWriter(
        out, rig, name=name or Path(out).name, description=text, image_bits=bits,
        provenance=provenance, overwrite=overwrite,
    )  # fmt: skip
    with writer:
        for index, frame in enumerate(frames):
            for p in frame:
                model = p.model_rover
                if rig.base_frame != model.frame:
                    model = model.transformed(np.eye(4), frame=rig.base_frame)
                writer.add_capture(
                    time_ns=frame[0].time_ns, frame=index, stop=stop_of[index], stage=stage,
                    camera=p.camera, image=images[id(p)], T_world_from_rover_est=T_world[id(p)],
                    pan_measured_rad=p.pan_measured_rad, tilt_measured_rad=p.tilt_measured_rad,
                    image_format="png", model=model,
                )  # fmt: skip
        if designation is not None:
            f, camera, u, v = designation
            writer.set_designation(int(f), str(camera), [float(u), float(v)])
    return M2020Import(writer.path, tuple(assumed))
