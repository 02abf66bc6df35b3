"""Parse a traverse's manifest and ``captures.csv``: :func:`load` -> :class:`Loaded`.

:func:`load` sends each problem it finds to a *sink* ``(where, message)``:
:func:`rovertrack.datasets.open_traverse` passes one that raises (it stops at the first
problem), :func:`rovertrack.datasets.validate_traverse` one that collects, and then reads every
file. The parser checks the manifest against its schema, reads the rover's camera models and
kinematics, parses every row of the table (:class:`~rovertrack.datasets.schema.RowParser`),
refuses repeated ``(frame, camera)`` pairs and checks that the designation names a capture.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.io import read_camera_model
from rovertrack.calib.rig import Rig
from rovertrack.datasets.schema import (
    COLUMNS,
    DEFAULT_TARGET_ID,
    MANIFEST_NAME,
    Capture,
    DesignationSpec,
    PathResolver,
    RangeSpec,
    RowParser,
    Sink,
    designation_entries,
    load_yaml,
    path_problem,
    schema_errors,
)
from rovertrack.errors import DatasetError, RovertrackError
from rovertrack.fileio import open_input, reason

__all__ = ["Loaded", "iter_captures", "load", "strip_root"]


def strip_root(text: str, root: Path) -> str:
    """A message with the traverse folder's absolute prefix removed."""
    return text.replace(f"{root.resolve()}{os.sep}", "")


def _read_all(path: Path) -> bytes:
    """The bytes of a regular file (a FIFO or a device is refused: OSError, never a hang)."""
    with open_input(path) as f:
        return f.read()


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.setflags(write=False)
    return a


# ------------------------------------------------------------------------------ manifest
@dataclass
class Loaded:
    """What parsing a traverse produced (fields are None where a part could not be read)."""

    root: Path
    manifest: dict[str, Any] | None = None
    rig: Rig | None = None
    image_bits: dict[str, int] = field(default_factory=dict)
    designation: DesignationSpec | None = None  # the first of designations
    designations: list[DesignationSpec] = field(default_factory=list)
    target_world: FloatArray | None = None
    captures: list[Capture] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)


def _load_rig(loaded: Loaded, rover: Mapping[str, Any], report: Sink) -> None:
    root = loaded.root
    models: dict[str, CameraModel] = {}
    for name, entry in rover["cameras"].items():
        where = f"{MANIFEST_NAME}: rover.cameras.{name}.model"
        loaded.image_bits[name] = int(entry["bits"])
        path = path_problem(root, entry["model"])
        if isinstance(path, str):
            report(where, path)
            continue
        try:
            models[name] = read_camera_model(path)
        except RovertrackError as err:
            report(where, strip_root(str(err), root))
    if len(models) != len(rover["cameras"]):
        return
    d = dict(rover)
    d["cameras"] = {n: {"model": e["model"]} for n, e in rover["cameras"].items()}
    arm = rover.get("arm")
    if isinstance(arm, Mapping):  # the URDF: a file of the traverse, checked (stdlib XML only)
        urdf = _check_arm(root, arm, report)
        if urdf is None:
            return
        d["arm"] = {**arm, "urdf": str(urdf)}
    try:
        loaded.rig = Rig.from_dict(d, load_model=lambda n, _: models[n], where="rover")
    except RovertrackError as err:
        report(MANIFEST_NAME, str(err))


def _check_arm(root: Path, arm: Mapping[str, Any], report: Sink) -> Path | None:
    """The resolved path of ``rover.arm.urdf`` if it is a readable URDF with the tool frame."""
    from rovertrack.calib.formats.urdf import check_urdf

    where = f"{MANIFEST_NAME}: rover.arm.urdf"
    path = path_problem(root, arm["urdf"])
    if isinstance(path, str):
        report(where, path)
        return None
    try:
        text = _read_all(path).decode("utf-8-sig")
        check_urdf(text, f"{where} ({arm['urdf']})", tool_frame=str(arm.get("tool_frame", "tool")))
    except (OSError, UnicodeDecodeError) as err:
        why = reason(err) if isinstance(err, OSError) else str(err)
        report(where, f"cannot read the file ({why})")
        return None
    except RovertrackError as err:
        report(MANIFEST_NAME, strip_root(str(err), root).removeprefix(f"{MANIFEST_NAME}: "))
        return None
    return path


def _range_spec(root: Path, d: Any, report: Sink, key: str = "designation") -> RangeSpec | None:
    """``designation.range`` (already schema-checked) as a :class:`RangeSpec`."""
    if not isinstance(d, Mapping):
        return None
    rel = d.get("path")
    if rel is not None:
        found = path_problem(root, rel)
        if isinstance(found, str):
            report(f"{MANIFEST_NAME}: {key}.range.path", found)
            return None
    origin = tuple(float(x) for x in d.get("origin_enu_m", (0.0, 0.0, 0.0)))
    return RangeSpec(
        str(d["source"]),
        float(d["sigma_m"]),
        float(d.get("range_m", float("nan"))),
        None if rel is None else str(rel),
        (origin[0], origin[1], origin[2]),
    )


def _load_manifest(loaded: Loaded, report: Sink) -> None:
    path = loaded.root / MANIFEST_NAME
    try:
        text = _read_all(path).decode("utf-8-sig")
    except FileNotFoundError:
        report(MANIFEST_NAME, "missing: a traverse folder holds a traverse.yaml manifest")
        return
    except (OSError, UnicodeDecodeError) as err:
        why = reason(err) if isinstance(err, OSError) else str(err)
        report(MANIFEST_NAME, f"cannot read the file ({why})")
        return
    try:
        manifest = load_yaml(text, MANIFEST_NAME)
    except DatasetError as err:
        report(MANIFEST_NAME, str(err).removeprefix(f"{MANIFEST_NAME}: "))
        return
    if not isinstance(manifest, dict):
        report(MANIFEST_NAME, f"expected a mapping of keys, got {type(manifest).__name__}")
        return
    loaded.manifest = manifest
    broken: set[str] = set()
    for key, message in schema_errors(manifest):
        report(f"{MANIFEST_NAME}: {key}" if key else MANIFEST_NAME, message)
        broken.add(key.split(".")[0].split("[")[0])
    if "rover" in manifest and "rover" not in broken:
        _load_rig(loaded, manifest["rover"], report)
    entries = [] if "designation" in broken else designation_entries(manifest, report)
    for key, des in entries:
        pixel = np.array(des["pixel"], dtype=np.float64)
        if not np.all(np.isfinite(pixel)):
            report(f"{MANIFEST_NAME}: {key}.pixel", f"expected finite (u, v), got {des['pixel']}")
        elif loaded.rig is not None and des["camera"] not in loaded.rig.cameras:
            cams = sorted(loaded.rig.cameras)
            report(
                f"{MANIFEST_NAME}: {key}.camera",
                f"no camera {des['camera']!r}; cameras: {cams}",
            )
        else:
            spec = _range_spec(loaded.root, des.get("range"), report, key)
            loaded.designations.append(
                DesignationSpec(
                    int(des["frame"]),
                    des["camera"],
                    _readonly(pixel),
                    spec,
                    str(des.get("id", DEFAULT_TARGET_ID)),
                    key,
                )
            )
    loaded.designation = loaded.designations[0] if loaded.designations else None
    target = manifest.get("target")
    if isinstance(target, dict) and "target" not in broken:
        pos = np.array(target["position_world_m"], dtype=np.float64)
        if np.all(np.isfinite(pos)):
            loaded.target_world = _readonly(pos)
        else:
            where = f"{MANIFEST_NAME}: target.position_world_m"
            report(where, f"expected 3 finite numbers (m), got {target['position_world_m']}")


def iter_captures(
    loaded: Loaded, report: Sink, progress: Callable[[int, int, int], None] | None = None
) -> Iterator[tuple[Capture, int]]:
    """Parse ``captures.csv`` row by row: each good row's :class:`Capture` and its line.

    The table is streamed (never held in memory whole), so a caller that does not keep the
    captures reads a table of any length in constant memory. Problems go to ``report``: a bad
    header (nothing is yielded), bad cells, a ``(frame, camera)`` pair seen before and, once
    the table is read, a designation naming no capture. ``capture.index`` counts the yielded
    captures. ``progress(rows_read, bytes_read, bytes_total)`` is called every 1000 rows and
    once at the end.
    """
    manifest, root = loaded.manifest, loaded.root
    if manifest is None or not isinstance(manifest.get("captures"), str):
        return
    name = manifest["captures"]
    path = path_problem(root, name)
    if isinstance(path, str):
        report(f"{MANIFEST_NAME}: captures", path)
        return
    try:
        raw = open_input(path)
    except OSError as err:
        report(name, f"cannot read the file ({reason(err)})")
        return
    with raw, io.TextIOWrapper(raw, encoding="utf-8-sig", newline="") as text:
        total = os.fstat(raw.fileno()).st_size
        rows = csv.reader(text)
        seen: dict[tuple[int, str], int] = {}
        bad_rows: set[tuple[str, str]] = set()
        resolver = PathResolver(root)
        n = 0
        try:
            header = [h.strip() for h in next(rows, [])]
            missing = [c for c in COLUMNS if c not in header]
            unknown = [c for c in header if c not in COLUMNS]
            dup = sorted({c for c in header if header.count(c) > 1})
            if missing or unknown or dup:
                what = "; ".join(
                    f"{label} {', '.join(cols)}"
                    for label, cols in (
                        ("missing", missing),
                        ("unknown", unknown),
                        ("repeated", dup),
                    )
                    if cols
                )
                report(f"{name}: line 1", f"header: {what} (expected columns: {','.join(COLUMNS)})")
                return
            for count, cells_list in enumerate(rows, 1):
                line = rows.line_num
                if progress is not None and count % 1000 == 0 and raw.tell() < total:
                    progress(count, raw.tell(), total)
                if not cells_list:
                    continue
                if len(cells_list) != len(header):
                    k = len(cells_list)
                    report(f"{name}: line {line}", f"expected {len(header)} cells, got {k}")
                    continue
                cells = {h: c.strip() for h, c in zip(header, cells_list, strict=True)}
                where = f"{name}: line {line}"
                cap = RowParser(cells, where, report, root, resolver).capture(n, loaded.rig)
                if cap is None:  # a bad row still names its capture (no cascade of problems)
                    bad_rows.add((cells["frame"], cells["camera"]))
                    continue
                key = (cap.frame, cap.camera)
                if key in seen:
                    report(
                        where, f"frame {cap.frame}, camera {cap.camera} repeats line {seen[key]}"
                    )
                    continue
                seen[key] = line
                n += 1
                yield cap, line
        except csv.Error as err:
            report(f"{name}: line {rows.line_num}", f"malformed CSV: {err}")
            return
        except (OSError, UnicodeDecodeError) as err:
            why = reason(err) if isinstance(err, OSError) else strip_root(str(err), root)
            report(name, f"cannot read the file ({why})")
            return
        if progress is not None:
            progress(rows.line_num - 1, total, total)
    for des in loaded.designations:
        if (str(des.frame), des.camera) in bad_rows or (des.frame, des.camera) in seen:
            continue
        report(
            f"{MANIFEST_NAME}: {des.key}",
            f"no capture of camera {des.camera} at frame {des.frame} in {name}",
        )


def load(path: str | os.PathLike[str], report: Sink, *, captures: bool = True) -> Loaded:
    """Parse a traverse, sending every problem found to ``report`` (which may raise).

    With ``captures=False`` only the manifest (and the rig) is read; the caller streams the
    table with :func:`iter_captures` (as :func:`rovertrack.datasets.validate_traverse` does).
    """
    root = Path(path)
    if root.name == MANIFEST_NAME and root.is_file():
        root = root.parent
    loaded = Loaded(root=root)
    if not root.is_dir():
        report(str(root), "not a traverse folder (no such directory)")
        return loaded
    _load_manifest(loaded, report)
    if captures:
        for cap, line in iter_captures(loaded, report):
            loaded.captures.append(cap)
            loaded.lines.append(line)
    return loaded
