"""The traverse format's fixed parts: names, the manifest's JSON Schema, safe YAML, safe paths.

A traverse is a folder (``docs/dataset-format.md``)::

    traverse.yaml     the manifest (rover description, designation, target)
    captures.csv      one row per image, columns :data:`COLUMNS`
    cameras/          camera-model files, each in its camera's own frame
    images/  depth/   image files and float32 range maps

This module holds what the reader, the writer and the validator share: the column names, the
allowed values, the JSON Schema of the manifest (``traverse.schema.json``, shipped as package
data), a YAML loader that refuses duplicate keys, the rule that every path in a traverse is a
relative POSIX path that stays inside the folder, and the grammar of a ``captures.csv`` row
(:class:`RowParser` -> :class:`Capture`). Parsers report problems to a *sink* ``(where,
message)``: the reader's raises at the first, the validator's collects them all.
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.configvalues import add_number_resolver
from rovertrack.errors import DatasetError

__all__ = [
    "CAPTURES_NAME",
    "COLUMNS",
    "DEFAULT_TARGET_ID",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FORMAT_VERSIONS",
    "MANIFEST_NAME",
    "QUATERNION_TOL",
    "RANGE_SOURCES",
    "STAGES",
    "TARGETS_VERSION",
    "VISIBILITIES",
    "Capture",
    "DesignationSpec",
    "RangeSpec",
    "RowParser",
    "Sink",
    "designation_entries",
    "key_path",
    "load_yaml",
    "manifest_schema",
    "path_problem",
    "resolve_inside",
    "schema_errors",
]

FORMAT_NAME = "rovertrack-traverse"
#: The version the writer writes (one designation).
FORMAT_VERSION = 1
#: The versions the reader accepts; a list of targets under ``designation`` needs
#: :data:`TARGETS_VERSION`.
FORMAT_VERSIONS = (1, 2)
TARGETS_VERSION = 2
#: The id of a lone designation mapping without an ``id`` key.
DEFAULT_TARGET_ID = "target"
MANIFEST_NAME = "traverse.yaml"
CAPTURES_NAME = "captures.csv"

#: Stages of a capture, in the order a traverse goes through them.
STAGES = ("panorama", "approach", "handoff", "base_placement")
#: Values of ``target_visibility``: in view and unobstructed, hidden behind something, or
#: projecting outside the image (or behind the camera).
VISIBILITIES = ("visible", "occluded", "outside")

#: Columns of ``captures.csv``, in the order the writer writes them.
COLUMNS = (
    "time_ns", "frame", "stop", "stage", "camera", "image",
    "pan_measured_rad", "tilt_measured_rad", "pan_commanded_rad", "tilt_commanded_rad",
    "est_x_m", "est_y_m", "est_z_m", "est_qw", "est_qx", "est_qy", "est_qz", "est_cov",
    "true_x_m", "true_y_m", "true_z_m", "true_qw", "true_qx", "true_qy", "true_qz",
    "true_pan_rad", "true_tilt_rad", "target_u", "target_v", "target_visibility", "depth", "model",
)  # fmt: skip

_MAX_MESSAGE = 240

#: ``(where, message)`` -> None: the reader raises, the validator collects.
Sink = Callable[[str, str], None]

#: Largest accepted | |q| - 1 | of a pose quaternion (it is normalised after the check).
QUATERNION_TOL = 1e-3
_COV_RTOL = 1e-9


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Capture:
    """One row of ``captures.csv``: an image and what was known when it was taken.

    Attributes
    ----------
    index : int
        Position in :attr:`Traverse.captures` (0-based).
    time_ns : int
        Capture time, nanoseconds (both images of a stereo pair share it).
    frame, stop : int
        Capture event index and rover stop index.
    stage : str
        One of :data:`STAGES`.
    camera, image : str
        Camera name and the image's path relative to the traverse folder.
    pan_measured_rad, tilt_measured_rad, pan_commanded_rad, tilt_commanded_rad : float
        Mast joint angles, radians; NaN when unknown.
    T_world_from_rover_est : (4, 4) ndarray of float64
        Estimated rover pose.
    pose_cov_est : (6, 6) ndarray of float64 or None
        Its covariance over a right perturbation ``[rho (m), phi (rad)]`` in the rover frame.
    T_world_from_rover_true : (4, 4) ndarray of float64 or None
        True pose, when known.
    pan_true_rad, tilt_true_rad : float
        True mast joint angles (where the head really pointed, which kinematic pointing error
        hides from the measured angles), radians; NaN when unknown.
    target_pixel_true : (2,) ndarray of float64 or None
        True target pixel ``(u, v)``, when known.
    target_visibility : str or None
        One of :data:`VISIBILITIES`, when known.
    depth, model : str or None
        Paths of the range map and of the per-capture camera model (rover frame), if any.
    """

    index: int
    time_ns: int
    frame: int
    stop: int
    stage: str
    camera: str
    image: str
    pan_measured_rad: float
    tilt_measured_rad: float
    pan_commanded_rad: float
    tilt_commanded_rad: float
    T_world_from_rover_est: FloatArray = field(repr=False)
    pose_cov_est: FloatArray | None = field(repr=False)
    T_world_from_rover_true: FloatArray | None = field(repr=False)
    pan_true_rad: float
    tilt_true_rad: float
    target_pixel_true: FloatArray | None
    target_visibility: str | None
    depth: str | None
    model: str | None


#: Range sources of a one-camera designation (``designation.range.source``).
RANGE_SOURCES = ("depth", "mesh", "dem", "stated")


@dataclass(frozen=True)
class RangeSpec:
    """Where a designation without a stereo partner takes its range from.

    Attributes
    ----------
    source : {"depth", "mesh", "dem", "stated"}
        The capture's range map, a terrain mesh (PLY/OBJ), a DEM (GeoTIFF) or a stated range.
    sigma_m : float
        Standard deviation of the range (``depth``, ``stated``) or of the surface along its
        normal (``mesh``, ``dem``), metres.
    range_m : float
        The stated range along the designated ray (NaN for the other sources).
    path : str or None
        The mesh or DEM file (relative to the traverse folder in a manifest).
    origin_enu_m : (3,) tuple of float
        A DEM's map coordinates (easting, northing, height) of the world frame's origin.
    """

    source: str
    sigma_m: float
    range_m: float = math.nan
    path: str | None = None
    origin_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """The manifest's ``designation.range`` mapping."""
        out: dict[str, Any] = {"source": self.source, "sigma_m": self.sigma_m}
        if self.source == "stated":
            out["range_m"] = self.range_m
        if self.path is not None:
            out["path"] = self.path
        if self.source == "dem" and any(self.origin_enu_m):
            out["origin_enu_m"] = list(self.origin_enu_m)
        return out

    def describe(self) -> str:
        """One line for messages: ``"stated range 12 m (sigma 0.5 m)"``."""
        what = {
            "depth": "the capture's range map",
            "mesh": f"the terrain mesh {self.path}",
            "dem": f"the DEM {self.path}",
            "stated": f"a stated range of {self.range_m:g} m",
        }.get(self.source, self.source)
        return f"{what} (sigma {self.sigma_m:g} m)"


@dataclass(frozen=True)
class DesignationSpec:
    """A designated target: a pixel ``(u, v)`` in one capture (frame, camera); ``range``
    says where its range comes from when the camera has no stereo partner; ``id`` names the
    target (unique in its traverse) and ``key`` is where the manifest holds it
    (``designation`` or ``designation[i]``), for messages."""

    frame: int
    camera: str
    pixel: FloatArray
    range: RangeSpec | None = None
    id: str = DEFAULT_TARGET_ID
    key: str = "designation"


def designation_entries(manifest: dict[str, Any], report: Sink) -> list[tuple[str, dict[str, Any]]]:
    """The schema-checked ``designation`` of ``manifest`` as ``(key, mapping)`` per target.

    A mapping is one target (key ``designation``), a list several (keys ``designation[i]``;
    ``version: 2`` only). Reports to ``report`` and returns no target for a list in a
    version-1 manifest; reports repeated ids and targets designated twice (one frame, camera
    and pixel) and drops the repeats.
    """
    des = manifest.get("designation")
    if isinstance(des, dict):
        return [("designation", des)]
    if not isinstance(des, list):
        return []
    where = f"{MANIFEST_NAME}: designation"
    if manifest.get("version") != TARGETS_VERSION:
        report(
            where,
            f"a list of targets needs version: {TARGETS_VERSION} (version "
            f"{manifest.get('version')} holds one designation mapping)",
        )
        return []
    out: list[tuple[str, dict[str, Any]]] = []
    ids: dict[str, int] = {}
    spots: dict[tuple[Any, Any, tuple[float, ...]], int] = {}
    for i, d in enumerate(des):
        key = f"designation[{i}]"
        spot = (d["frame"], d["camera"], tuple(float(x) for x in d["pixel"]))
        if d["id"] in ids:
            report(
                f"{MANIFEST_NAME}: {key}.id",
                f"{d['id']!r} is already designation[{ids[d['id']]}]'s id",
            )
        elif spot in spots:
            report(
                f"{MANIFEST_NAME}: {key}.pixel",
                f"{list(spot[2])} at frame {spot[0]} of {spot[1]} is already designated as "
                f"designation[{spots[spot]}]",
            )
        else:
            ids[d["id"]], spots[spot] = i, i
            out.append((key, d))
    return out


# ------------------------------------------------------------------------------ YAML
_SafeLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml


class _StrictSafeLoader(_SafeLoader):  # type: ignore[valid-type,misc]
    """A safe YAML loader (libyaml's when available) that rejects a key given twice."""


def _construct_mapping(loader: _StrictSafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            duplicate = key in seen
        except TypeError:  # an unhashable key: let the base class report it
            duplicate = False
        if duplicate:
            msg = f"key {key!r} is given twice in this mapping"
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark, msg, key_node.start_mark
            )
        seen[key] = True
    return loader.construct_mapping(node, deep=True)


_StrictSafeLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)
add_number_resolver(_StrictSafeLoader)  # 6e-1 and 1e12 are numbers, as in YAML 1.2


def load_yaml(text: str, source: str) -> Any:
    """Parse YAML safely (no Python objects, no duplicate keys).

    Raises
    ------
    DatasetError
        Naming ``source`` and the line and column of the syntax error.
    """
    try:
        return yaml.load(text, Loader=_StrictSafeLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = " ".join(x for x in (err.context, err.problem) if x)
        msg = f"{source}: {where}invalid YAML: {what}"
        raise DatasetError(msg) from err
    except (yaml.YAMLError, RecursionError) as err:
        what = " ".join(str(err).split()).replace(' in "<unicode string>",', "")  # one line
        msg = f"{source}: invalid YAML: {what}"
        raise DatasetError(msg) from err


# ------------------------------------------------------------------------------ schema
@functools.cache
def manifest_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``traverse.yaml``, as shipped with the package."""
    text = resources.files("rovertrack.datasets").joinpath("traverse.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


@functools.cache
def _validator() -> Any:
    import jsonschema

    return jsonschema.Draft202012Validator(manifest_schema())


def key_path(parts: Iterable[Any]) -> str:
    """``rover.cameras.mast_left.model`` / ``designation.pixel[1]`` from path parts."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def schema_errors(manifest: Any) -> list[tuple[str, str]]:
    """Every way ``manifest`` breaks the schema, as ``(key path, message)``, sorted by key.

    The key path is empty for the top level. Messages are cut to a readable length.
    """
    out: list[tuple[str, str]] = []
    for err in _validator().iter_errors(manifest):
        message = err.message
        if len(message) > _MAX_MESSAGE:
            message = message[: _MAX_MESSAGE - 3] + "..."
        out.append((key_path(list(err.absolute_path)), message))
    return sorted(out)


# ------------------------------------------------------------------------------ paths
def path_problem(root: Path, rel: Any) -> Path | str:
    """The file a traverse path names, or what is wrong with the path (a message).

    A path must be a non-empty relative POSIX string without a backslash, a NUL, a drive or a
    ``..`` component, and must resolve (through symbolic links) to a place inside ``root``.
    """
    if not isinstance(rel, str) or not rel.strip():
        return f"expected a relative path inside the traverse folder, got {rel!r}"
    if "\\" in rel or "\x00" in rel:
        return f"{rel!r}: paths use '/' and no backslash or NUL characters"
    pure = PurePosixPath(rel)
    if pure.is_absolute() or (len(rel) > 1 and rel[1] == ":"):
        return f"{rel!r}: expected a path relative to the traverse folder, not an absolute one"
    if ".." in pure.parts:
        return f"{rel!r}: '..' is not allowed, paths stay inside the traverse folder"
    base = root.resolve()
    try:
        target = (base / Path(*pure.parts)).resolve()
    except (OSError, RuntimeError) as err:  # a symbolic-link loop
        return f"{rel!r}: cannot resolve the path ({err})"
    if not target.is_relative_to(base):
        return f"{rel!r}: resolves outside the traverse folder (a symbolic link pointing out?)"
    return target


class PathResolver:
    """:func:`path_problem` for many paths of one traverse, resolving each folder once.

    ``resolver(rel)`` is ``path_problem(root, rel)``; the real path of each folder a path
    names is remembered, so a path costs one ``lstat`` (is its last part a symbolic link?)
    instead of one per component. For reading one table: folders changed meanwhile are not
    seen.
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        self._base: str | None = None
        self._dirs: dict[tuple[str, ...], str] = {}

    def __call__(self, rel: Any) -> Path | str:
        if not isinstance(rel, str) or not rel.strip() or "\\" in rel or "\x00" in rel:
            return path_problem(self.root, rel)
        parts = [p for p in rel.split("/") if p and p != "."]  # as PurePosixPath splits it
        if rel.startswith("/") or (len(rel) > 1 and rel[1] == ":") or ".." in parts or not parts:
            return path_problem(self.root, rel)
        try:
            if self._base is None:
                self._base = str(self.root.resolve())
            key = tuple(parts[:-1])
            folder = self._dirs.get(key)
            if folder is None:
                folder = str(Path(self._base, *key).resolve())
                self._dirs[key] = folder
        except (OSError, RuntimeError):  # a symbolic-link loop: say it as path_problem does
            return path_problem(self.root, rel)
        target = os.path.join(folder, parts[-1])
        if os.path.islink(target):  # rare: resolve it the slow way
            return path_problem(self.root, rel)
        base = self._base
        if target != base and not target.startswith(base.rstrip(os.sep) + os.sep):
            return path_problem(self.root, rel)
        return Path(target)


def resolve_inside(root: Path, rel: Any, where: str) -> Path:
    """:func:`path_problem`'s file, or a :class:`DatasetError` ``"<where>: <problem>"``.

    Parameters
    ----------
    root : Path
        The traverse folder.
    rel : str
        A relative POSIX path (``images/mast_left/000003.png``).
    where : str
        Where the path was found (``"traverse.yaml: rover.cameras.mast_left.model"``).
    """
    found = path_problem(root, rel)
    if isinstance(found, str):
        msg = f"{where}: {found}"
        raise DatasetError(msg)
    return found


# ------------------------------------------------------------------------------ captures.csv
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _cut(cell: str) -> str:
    """``repr(cell)``, cut to 40 characters for messages."""
    text = repr(cell)
    return text if len(text) <= 40 else text[:37] + "..."


def _T_from_unit_q(q_wxyz: list[float], t: list[float], norm: float) -> FloatArray:
    """:func:`~rovertrack.geometry.T_from_q_wxyz_t` of a checked, finite quaternion of norm
    ``norm`` (its formula, in Python floats: a table row costs a few microseconds, not 80)."""
    w, x, y, z = (c / norm for c in q_wxyz)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy), t[0]],
            [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx), t[1]],
            [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy), t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


class RowParser:
    """Parses the cells of one row; every problem goes to the sink, ``ok`` says if none."""

    def __init__(
        self,
        cells: dict[str, str],
        where: str,
        report: Sink,
        root: Path,
        resolver: PathResolver | None = None,
    ) -> None:
        self.cells, self.where, self.report, self.root = cells, where, report, root
        self.resolve = resolver or PathResolver(root)  # one per table: folders resolved once
        self.ok = True

    def bad(self, column: str, message: str) -> None:
        self.ok = False
        self.report(f"{self.where}: {column}" if column else self.where, message)

    def integer(self, name: str, *, minimum: int | None = None) -> int:
        cell = self.cells[name]
        try:
            value = int(cell)
        except ValueError:
            self.bad(name, f"expected an integer, got {_cut(cell)}")
            return 0
        if not _INT64_MIN <= value <= _INT64_MAX:  # numpy, CSV readers and sorting need int64
            self.bad(name, f"expected an integer in [-2**63, 2**63 - 1], got {_cut(cell)}")
            return 0
        if minimum is not None and value < minimum:
            self.bad(name, f"expected an integer >= {minimum}, got {value}")
        return value

    def number(self, name: str, *, required: bool = False) -> float:
        cell = self.cells[name]
        if not cell:
            if required:
                self.bad(name, "missing: expected a number")
            return math.nan
        try:
            value = float(cell)
        except ValueError:
            self.bad(name, f"expected a number or an empty cell, got {cell!r}")
            return math.nan
        if math.isinf(value) or (required and math.isnan(value)):
            self.bad(name, f"expected a finite number, got {cell!r}")
        return value

    def choice(self, name: str, values: tuple[str, ...], *, required: bool) -> str | None:
        cell = self.cells[name]
        if not cell and not required:
            return None
        if cell not in values:
            self.bad(name, f"expected one of {', '.join(values)}, got {cell!r}")
        return cell

    def path(self, name: str, *, required: bool) -> str | None:
        cell = self.cells[name]
        if not cell and not required:
            return None
        problem = self.resolve(cell)
        if isinstance(problem, str):
            self.bad(name, problem)
        return cell

    def pose(self, prefix: str, *, required: bool) -> FloatArray | None:
        names = [f"{prefix}_{a}_m" for a in "xyz"] + [f"{prefix}_q{a}" for a in "wxyz"]
        given = [n for n in names if self.cells[n]]
        if not required and not given:
            return None
        if not required and len(given) < len(names):
            self.bad(f"{prefix}_*", f"give all of {', '.join(names)} or none of them")
            return None
        v = [self.number(n, required=True) for n in names]
        if not all(map(math.isfinite, v)):
            return None
        norm = math.sqrt(sum(q * q for q in v[3:]))
        if abs(norm - 1.0) > QUATERNION_TOL:
            cols = f"{prefix}_qw..{prefix}_qz"
            self.bad(cols, f"expected a unit quaternion (w, x, y, z), its norm is {norm:.6g}")
            return None
        return _readonly(_T_from_unit_q(v[3:], v[:3], norm))

    def covariance(self, name: str) -> FloatArray | None:
        cell = self.cells[name]
        if not cell:
            return None
        try:
            c = np.array([float(x) for x in cell.split()], dtype=np.float64)
        except ValueError:
            self.bad(name, "expected 36 space-separated numbers (row-major 6x6)")
            return None
        if c.size != 36 or not np.all(np.isfinite(c)):
            self.bad(name, f"expected 36 finite numbers (row-major 6x6), got {c.size}")
            return None
        C = c.reshape(6, 6)
        scale = max(1.0, float(np.max(np.abs(C))))
        if float(np.max(np.abs(C - C.T))) > _COV_RTOL * scale:
            self.bad(name, "expected a symmetric 6x6 covariance")
            return None
        low = float(np.min(np.linalg.eigvalsh(C)))
        if low < -_COV_RTOL * scale:
            self.bad(name, f"expected a positive semi-definite covariance, eigenvalue {low:.3g}")
            return None
        return _readonly(C)

    def pixel(self) -> FloatArray | None:
        u, v = self.number("target_u"), self.number("target_v")
        if math.isnan(u) != math.isnan(v):
            self.bad("target_u", "give both target_u and target_v or neither")
        return None if math.isnan(u) or math.isnan(v) else _readonly(np.array([u, v]))

    def capture(self, index: int, rig: Rig | None) -> Capture | None:
        """The row as a :class:`Capture` (``index`` in the table), or None if a cell is bad."""
        camera = self.cells["camera"]
        if rig is not None and camera not in rig.cameras:
            self.bad(
                "camera", f"no camera {camera!r} in the manifest; cameras: {sorted(rig.cameras)}"
            )
        elif not camera:
            self.bad("camera", "missing: expected a camera name")
        visibility = self.choice("target_visibility", VISIBILITIES, required=False)
        pixel = self.pixel()
        if visibility == "visible" and pixel is None:
            self.bad(
                "target_visibility", "'visible' needs the true target pixel (target_u, target_v)"
            )
        est = self.pose("est", required=True)
        cap = Capture(
            index=index,
            time_ns=self.integer("time_ns"),
            frame=self.integer("frame", minimum=0),
            stop=self.integer("stop", minimum=0),
            stage=str(self.choice("stage", STAGES, required=True)),
            camera=camera,
            image=str(self.path("image", required=True)),
            pan_measured_rad=self.number("pan_measured_rad"),
            tilt_measured_rad=self.number("tilt_measured_rad"),
            pan_commanded_rad=self.number("pan_commanded_rad"),
            tilt_commanded_rad=self.number("tilt_commanded_rad"),
            T_world_from_rover_est=np.eye(4) if est is None else est,
            pose_cov_est=self.covariance("est_cov"),
            T_world_from_rover_true=self.pose("true", required=False),
            pan_true_rad=self.number("true_pan_rad"),
            tilt_true_rad=self.number("true_tilt_rad"),
            target_pixel_true=pixel,
            target_visibility=visibility,
            depth=self.path("depth", required=False),
            model=self.path("model", required=False),
        )
        return cap if self.ok else None
