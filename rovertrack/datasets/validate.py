"""Check a traverse and report every problem at once: :func:`validate_traverse`.

Two layers:

* :func:`~rovertrack.datasets.parse.load` (in :mod:`rovertrack.datasets.parse`, re-exported
  here) parses the manifest and ``captures.csv`` and sends each problem it finds to a *sink*
  ``(where, message)``. :func:`rovertrack.datasets.open_traverse` passes a sink that raises (it
  stops at the first problem); :func:`validate_traverse` one that collects.
* :func:`validate_traverse` reads the manifest that way, then streams the table
  (:func:`~rovertrack.datasets.parse.iter_captures`) and checks each row's files as it is
  read, keeping only what checks across rows need: each image decodes and has its camera
  model's size and a type and values that fit the camera's ``bits``; each range map decodes as
  float32 of the image's size with non-negative ranges; per-capture models read; mast cameras
  have joint angles; times increase per camera and the images of one frame share a time; the
  designated and the true target pixels lie inside their images. Each distinct file is
  decoded once, however many rows name it.

Problems are :class:`Problem` values (where, message) in a :class:`ValidationReport`; nothing
here raises for a bad traverse.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.datasets.images import read_depth, read_image
from rovertrack.datasets.parse import Loaded, iter_captures, load, strip_root
from rovertrack.datasets.schema import (
    COLUMNS,
    MANIFEST_NAME,
    Capture,
    DesignationSpec,
    PathResolver,
)
from rovertrack.datasets.traverse import Traverse
from rovertrack.errors import DatasetError, RovertrackError

__all__ = [
    "Loaded",
    "Problem",
    "ValidationReport",
    "depth_problem",
    "image_problem",
    "load",
    "validate_traverse",
]


# ------------------------------------------------------------------------------ the report
@dataclass(frozen=True)
class Problem:
    """One problem: where it is (file, key or line, column) and what was expected."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


@dataclass(frozen=True)
class ValidationReport:
    """Every problem found in a traverse, and what it holds.

    Attributes
    ----------
    path : Path
        The traverse folder.
    problems : list of Problem
        In the order found (manifest, then table rows, then files, then ordering checks).
    n_captures, n_frames : int
        Rows of ``captures.csv`` read without a problem, and their distinct frames.
    cameras : tuple of str
        Cameras that have captures, in the manifest's order.
    notes : list of str
        What is not a problem but worth saying: how the designation can be located in 3D
        (a stereo partner or a range source), or that it cannot without a range source.
    """

    path: Path
    problems: list[Problem] = field(default_factory=list)
    n_captures: int = 0
    n_frames: int = 0
    cameras: tuple[str, ...] = ()
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems

    def format(self) -> str:
        """The problems, one per line, or ``"<path>: ok (N captures, M frames, cameras ...)"``."""
        if self.problems:
            return "\n".join([*(str(p) for p in self.problems), *self.notes])
        cams = ", ".join(self.cameras) or "none"
        ok = f"{self.path}: ok ({self.n_captures} captures, {self.n_frames} frames, cameras {cams})"
        return "\n".join([ok, *self.notes])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: path, ok, counts, cameras and problems (``where``, ``message``)."""
        return {
            "path": str(self.path),
            "ok": self.ok,
            "n_captures": self.n_captures,
            "n_frames": self.n_frames,
            "cameras": list(self.cameras),
            "problems": [{"where": p.where, "message": p.message} for p in self.problems],
            "notes": list(self.notes),
        }


# ------------------------------------------------------------------------------ file checks
@dataclass(frozen=True)
class _Decoded:
    """What the checks need of a decoded image or range map (kept per distinct file)."""

    shape: tuple[int, ...] = ()
    dtype: np.dtype[Any] | None = None
    lo: int = 0
    hi: int = 0
    problem: str | None = None  # a range map's depth_problem
    error: RovertrackError | None = None  # the reader's, when it cannot be read


class _Checker:
    """Checks each capture as the table streams by and records what is wrong.

    Only what the checks across rows need is kept (each camera's last time, each frame's
    first time, the frames and cameras seen, the captures of the designation's frame), never
    the captures themselves; each distinct image or range-map file is decoded once.
    """

    def __init__(self, loaded: Loaded, problems: list[Problem], *, quick: bool = False) -> None:
        self.loaded, self.problems, self.root = loaded, problems, loaded.root
        self.quick = quick  # no image or range-map decoding
        ok = loaded.manifest is not None and loaded.rig is not None
        self.traverse = Traverse(loaded) if ok else None
        self.files: list[Problem] = []  # reported after the table's problems, as found
        self.ordering: list[Problem] = []
        self.lines: list[int] = []  # per capture index
        self.frames: set[int] = set()
        self.cameras: set[str] = set()
        self.resolve = PathResolver(self.root)
        self._decoded: dict[tuple[str, str], _Decoded] = {}
        self._last: dict[str, tuple[int, int]] = {}
        self._frame_time: dict[int, tuple[int, int]] = {}

    def add(self, where: str, message: str, into: list[Problem] | None = None) -> None:
        (self.files if into is None else into).append(
            Problem(where, strip_root(message, self.root))
        )

    def where(self, cap: Capture, column: str = "") -> str:
        name = self.loaded.manifest.get("captures", "") if self.loaded.manifest else ""
        w = f"{name}: line {self.lines[cap.index]} (frame {cap.frame}, {cap.camera})"
        return f"{w}: {column}" if column else w

    def error(self, cap: Capture, err: RovertrackError) -> None:
        """A reader error about a capture, split into where and what."""
        text, where = strip_root(str(err), self.root), self.where(cap)
        column, _, rest = text.removeprefix(f"{where}: ").partition(": ")
        if column in COLUMNS and text.startswith(where):
            self.add(f"{where}: {column}", rest)
        else:
            self.add(where, text.removeprefix(f"{where}: "))

    def row(self, cap: Capture, line: int) -> None:
        """Check one capture (``cap.index`` is the number of captures before it)."""
        self.lines.append(line)
        self.frames.add(cap.frame)
        self.cameras.add(cap.camera)
        t = self.traverse
        if t is not None:
            t._lines.append(line)  # the reader's messages name the row by capture.index
            if any(cap.frame == d.frame for d in self.loaded.designations):
                t._by_key[(cap.frame, cap.camera)] = cap  # what the designation checks need
        self.capture(cap)
        self.order(cap, line)

    def capture(self, cap: Capture) -> None:
        t = self.traverse
        if t is None:  # no rig: only check that the files decode
            for column, rel in (("image", cap.image), ("depth", cap.depth)):
                if rel and not self.quick:
                    got = self.decode(column, rel)
                    if got.error is not None:
                        self.add(self.where(cap, column), str(got.error))
            return
        try:
            size = t.image_size(cap)
        except RovertrackError as err:
            self.error(cap, err)
            size = None
        if cap.model is None:  # a bad per-capture model is reported above
            try:  # what placing the rig's camera needs (finite joint angles), not the model
                t._joint_values(cap)
            except RovertrackError as err:
                self.error(cap, err)
        if size is not None:
            if not self.quick:
                self.image(cap, size)
                self.depth(cap, size)
            self.pixel(cap, size)

    def decode(self, kind: str, rel: str) -> _Decoded:
        """The decoded file ``rel`` (``kind`` image or depth), read once per distinct file."""
        key = (kind, rel)
        got = self._decoded.get(key)
        if got is not None:
            return got
        path = self.resolve(rel)
        try:
            if isinstance(path, str):  # the parser refused the row already
                raise DatasetError(path)
            if kind == "image":
                img = read_image(path)
                integer = np.issubdtype(img.dtype, np.integer) and img.size > 0
                lo, hi = (int(img.min()), int(img.max())) if integer else (0, 0)
                got = _Decoded(img.shape, img.dtype, lo, hi)
            else:
                d = read_depth(path)
                got = _Decoded(d.shape, d.dtype, problem=depth_problem(d, rel))
        except RovertrackError as err:
            got = _Decoded(error=err)
        self._decoded[key] = got
        return got

    def sized(self, cap: Capture, kind: str, rel: str, size: tuple[int, int]) -> _Decoded | None:
        """The decoded file if it reads and has the capture's image size; else say why."""
        got = self.decode(kind, rel)
        if got.error is not None:
            self.add(self.where(cap, kind), str(got.error))
            return None
        w, h = size
        if got.shape != (h, w):
            size_of = "the camera model" if kind == "image" else "the image"
            shown = f"{got.shape[1]}x{got.shape[0]}" if len(got.shape) == 2 else str(got.shape)
            self.add(self.where(cap, kind), f"{rel} is {shown} px, {size_of} is {w}x{h}")
            return None
        return got

    def image(self, cap: Capture, size: tuple[int, int]) -> None:
        got = self.sized(cap, "image", cap.image, size)
        if got is None or got.dtype is None:
            return
        bits = self.loaded.image_bits[cap.camera]
        found = _values_problem(got.dtype, got.lo, got.hi, cap.image, cap.camera, bits)
        if found is not None:
            self.add(self.where(cap, "image"), found)

    def depth(self, cap: Capture, size: tuple[int, int]) -> None:
        if cap.depth is None:
            return
        got = self.sized(cap, "depth", cap.depth, size)
        if got is not None and got.problem is not None:
            self.add(self.where(cap, "depth"), got.problem)

    def pixel(self, cap: Capture, size: tuple[int, int]) -> None:
        if cap.target_pixel_true is None:
            return
        inside = _inside(cap.target_pixel_true, size)
        where = self.where(cap, "target_visibility")
        px = cap.target_pixel_true.tolist()
        if cap.target_visibility == "visible" and not inside:
            self.add(where, f"'visible' but the target pixel {px} is outside the image")
        elif cap.target_visibility == "outside" and inside:
            self.add(where, f"'outside' but the target pixel {px} is inside the image")

    def order(self, cap: Capture, line: int) -> None:
        prev = self._last.get(cap.camera)
        if prev is not None and cap.time_ns <= prev[0]:
            self.add(
                self.where(cap, "time_ns"),
                f"times of camera {cap.camera} must increase: {cap.time_ns} after "
                f"{prev[0]} on line {prev[1]}",
                self.ordering,
            )
        self._last[cap.camera] = (cap.time_ns, line)
        first = self._frame_time.setdefault(cap.frame, (cap.time_ns, line))
        if first[0] != cap.time_ns:
            self.add(
                self.where(cap, "time_ns"),
                f"the images of frame {cap.frame} share one time: {cap.time_ns} here, "
                f"{first[0]} on line {first[1]}",
                self.ordering,
            )

    def designation(self) -> None:
        for des in self.loaded.designations:  # one, or a list of targets
            self._target_pixel(des)

    def _target_pixel(self, des: DesignationSpec) -> None:
        t = self.traverse
        if t is None or (des.frame, des.camera) not in t._by_key:
            return
        try:
            size = t.image_size(t.capture(des.frame, des.camera))
        except RovertrackError:
            return  # reported with the capture
        if not _inside(des.pixel, size):
            self.add(
                f"{MANIFEST_NAME}: {des.key}.pixel",
                f"{des.pixel.tolist()} is outside the {size[0]}x{size[1]} image of "
                f"{des.camera} at frame {des.frame}",
                self.problems,
            )

    def designation_source(self) -> list[str]:
        """How the designation can be located in 3D without a stereo partner: one note (a
        range source, or that it needs one: ``--range-m``/``--mesh``/``--dem`` or
        ``designation.range``); none for stereo or when the designation is not readable.
        One per target of a list."""
        return [note for des in self.loaded.designations for note in self._source(des)]

    def _source(self, des: DesignationSpec) -> list[str]:
        t = self.traverse
        if t is None or (des.frame, des.camera) not in t._by_key:
            return []
        cap = t.capture(des.frame, des.camera)
        head = f"{des.key} (frame {des.frame}, {des.camera}): "
        right = next((r for left, r in t.rig.stereo_pairs.values() if left == des.camera), None)
        partner = right is not None and (des.frame, right) in t._by_key
        if des.range is not None:
            src = des.range.describe()
            return [f"{head}located from one camera with {src} (designation.range)"]
        if partner:
            return []  # stereo, as every check assumes: nothing to say
        if cap.depth is not None:
            return [f"{head}no stereo partner; located with its capture's range map (depth)"]
        return [
            f"{head}cannot be located in 3D: no stereo partner and no range source; give "
            "designation.range in the manifest, a depth column, or run/designate with "
            "--range-m R --range-sigma-m S, --mesh FILE or --dem FILE"
        ]


def image_problem(image: NDArray[Any], rel: str, camera: str, bits: int) -> str | None:
    """Why a decoded image (stored type, ``(height, width)``) does not fit its camera's
    ``bits``: a type too small for them or values outside ``0..2**bits - 1``; None when it fits.

    The per-image half of :func:`validate_traverse` (``rovertrack run`` applies it to each
    image as it reads it, so that no file is decoded twice). ``rel`` names the file.
    """
    if not np.issubdtype(image.dtype, np.integer) or image.size == 0:
        return None
    return _values_problem(image.dtype, int(image.min()), int(image.max()), rel, camera, bits)


def _values_problem(
    dtype: np.dtype[Any], lo: int, hi: int, rel: str, camera: str, bits: int
) -> str | None:
    """:func:`image_problem` from an image's type and its smallest and largest values."""
    if not np.issubdtype(dtype, np.integer):
        return None
    top = 2**bits - 1
    key = f"rover.cameras.{camera}.bits"
    if np.iinfo(dtype).max < top:
        return f"{rel} is {dtype}, too small for {key} = {bits}"
    if hi > top or lo < 0:
        return f"{rel} has values {lo}..{hi}, outside 0..{top} ({key} = {bits})"
    return None


def depth_problem(range_m: NDArray[Any], rel: str) -> str | None:
    """Why a decoded range map is wrong (negative or infinite ranges), or None."""
    with np.errstate(invalid="ignore"):
        bad = np.isinf(range_m) | (range_m < 0)
    if np.any(bad):
        return (
            f"{rel}: {int(bad.sum())} ranges are negative or infinite "
            "(expected metres >= 0, NaN where nothing is hit)"
        )
    return None


def _inside(pixel: FloatArray, size: tuple[int, int]) -> bool:
    u, v = float(pixel[0]), float(pixel[1])
    return -0.5 <= u <= size[0] - 0.5 and -0.5 <= v <= size[1] - 0.5


def validate_traverse(
    path: str | os.PathLike[str],
    *,
    quick: bool = False,
    progress: Callable[[int, float], None] | None = None,
) -> ValidationReport:
    """Check a traverse folder completely and return every problem found.

    ``captures.csv`` is streamed: each row is parsed and its files checked as it is read,
    and only what the checks across rows need is kept, so memory does not grow with the
    captures (docs/benchmarks.md, "validate"). Each distinct image or range-map file is
    decoded once, however many rows name it.

    Parameters
    ----------
    path : str or path-like
        The traverse folder (or its ``traverse.yaml``).
    quick : bool
        Skip decoding images and range maps (the checks that need them are
        :func:`image_problem` and :func:`depth_problem`): what ``rovertrack run`` checks
        before any work.
    progress : callable, optional
        ``progress(rows_read, fraction)``, called every 1000 rows of ``captures.csv`` and at
        its end (``fraction`` of the file's bytes read, 0..1).

    Returns
    -------
    ValidationReport
        ``report.ok`` is True when nothing is wrong; ``report.format()`` gives the text.
        Nothing is raised for a bad traverse.
    """
    problems: list[Problem] = []

    def collect(where: str, message: str) -> None:
        problems.append(Problem(where, message))

    loaded = load(path, collect, captures=False)
    check = _Checker(loaded, problems, quick=quick)

    def on_bytes(rows: int, done: int, total: int) -> None:
        if progress is not None:
            progress(rows, done / total if total > 0 else 1.0)

    for cap, line in iter_captures(loaded, collect, on_bytes):
        check.row(cap, line)
    problems.extend(check.files)
    problems.extend(check.ordering)
    check.designation()  # its problem comes last
    names = list(loaded.rig.cameras) if loaded.rig is not None else sorted(check.cameras)
    return ValidationReport(
        path=loaded.root,
        problems=problems,
        n_captures=len(check.lines),
        n_frames=len(check.frames),
        cameras=tuple(c for c in names if c in check.cameras),
        notes=check.designation_source(),
    )
