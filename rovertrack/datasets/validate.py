"""Check a traverse and report every problem at once: :func:`validate_traverse`.

Two layers:

* :func:`~rovertrack.datasets.parse.load` (in :mod:`rovertrack.datasets.parse`, re-exported
  here) parses the manifest and ``captures.csv`` and sends each problem it finds to a *sink*
  ``(where, message)``. :func:`rovertrack.datasets.open_traverse` passes a sink that raises (it
  stops at the first problem); :func:`validate_traverse` one that collects.
* :func:`validate_traverse` then reads every file: each image decodes and has its camera
  model's size and a type and values that fit the camera's ``bits``; each range map decodes as
  float32 of the image's size with non-negative ranges; per-capture models read; mast cameras
  have joint angles; times increase per camera and the images of one frame share a time; the
  designated and the true target pixels lie inside their images.

Problems are :class:`Problem` values (where, message) in a :class:`ValidationReport`; nothing
here raises for a bad traverse.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.datasets.images import read_depth, read_image
from rovertrack.datasets.parse import Loaded, load, strip_root
from rovertrack.datasets.schema import COLUMNS, MANIFEST_NAME, path_problem
from rovertrack.datasets.traverse import Traverse
from rovertrack.errors import RovertrackError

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
    """

    path: Path
    problems: list[Problem] = field(default_factory=list)
    n_captures: int = 0
    n_frames: int = 0
    cameras: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems

    def format(self) -> str:
        """The problems, one per line, or ``"<path>: ok (N captures, M frames, cameras ...)"``."""
        if self.problems:
            return "\n".join(str(p) for p in self.problems)
        cams = ", ".join(self.cameras) or "none"
        return (
            f"{self.path}: ok ({self.n_captures} captures, {self.n_frames} frames, cameras {cams})"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: path, ok, counts, cameras and problems (``where``, ``message``)."""
        return {
            "path": str(self.path),
            "ok": self.ok,
            "n_captures": self.n_captures,
            "n_frames": self.n_frames,
            "cameras": list(self.cameras),
            "problems": [{"where": p.where, "message": p.message} for p in self.problems],
        }


# ------------------------------------------------------------------------------ file checks
class _Checker:
    """Reads every file of a parsed traverse and records what is wrong."""

    def __init__(self, loaded: Loaded, problems: list[Problem], *, quick: bool = False) -> None:
        self.loaded, self.problems, self.root = loaded, problems, loaded.root
        self.quick = quick  # no image or range-map decoding
        ok = loaded.manifest is not None and loaded.rig is not None
        self.traverse = Traverse(loaded) if ok else None

    def add(self, where: str, message: str) -> None:
        self.problems.append(Problem(where, strip_root(message, self.root)))

    def where(self, i: int, column: str = "") -> str:
        c = self.loaded.captures[i]
        name = self.loaded.manifest.get("captures", "") if self.loaded.manifest else ""
        w = f"{name}: line {self.loaded.lines[i]} (frame {c.frame}, {c.camera})"
        return f"{w}: {column}" if column else w

    def error(self, i: int, err: RovertrackError) -> None:
        """A reader error about capture i, split into where and what."""
        text, where = strip_root(str(err), self.root), self.where(i)
        column, _, rest = text.removeprefix(f"{where}: ").partition(": ")
        if column in COLUMNS and text.startswith(where):
            self.add(f"{where}: {column}", rest)
        else:
            self.add(where, text.removeprefix(f"{where}: "))

    def capture(self, i: int) -> None:
        cap, t = self.loaded.captures[i], self.traverse
        if t is None:  # no rig: only check that the files decode
            for column, rel in (("image", cap.image), ("depth", cap.depth)):
                found = path_problem(self.root, rel) if rel and not self.quick else None
                try:
                    if isinstance(found, Path):
                        (read_image if column == "image" else read_depth)(found)
                except RovertrackError as err:
                    self.add(self.where(i, column), str(err))
            return
        try:
            size = t.image_size(cap)
        except RovertrackError as err:
            self.error(i, err)
            size = None
        try:
            t.camera_model(cap)
        except RovertrackError as err:
            if cap.model is None:  # a bad per-capture model is reported above
                self.error(i, err)
        if size is not None:
            if not self.quick:
                self.image(i, size)
                self.depth(i)
            self.pixel(i, size)

    def image(self, i: int, size: tuple[int, int]) -> None:
        cap, t = self.loaded.captures[i], self.traverse
        assert t is not None
        try:
            img = t.image(cap, normalize=False)
        except RovertrackError as err:
            self.error(i, err)
            return
        found = image_problem(img, cap.image, cap.camera, self.loaded.image_bits[cap.camera])
        if found is not None:
            self.add(self.where(i, "image"), found)

    def depth(self, i: int) -> None:
        cap, t = self.loaded.captures[i], self.traverse
        assert t is not None
        try:
            d = t.depth(cap)
        except RovertrackError as err:
            self.error(i, err)
            return
        found = None if d is None or cap.depth is None else depth_problem(d, cap.depth)
        if found is not None:
            self.add(self.where(i, "depth"), found)

    def pixel(self, i: int, size: tuple[int, int]) -> None:
        cap = self.loaded.captures[i]
        if cap.target_pixel_true is None:
            return
        inside = _inside(cap.target_pixel_true, size)
        where = self.where(i, "target_visibility")
        px = cap.target_pixel_true.tolist()
        if cap.target_visibility == "visible" and not inside:
            self.add(where, f"'visible' but the target pixel {px} is outside the image")
        elif cap.target_visibility == "outside" and inside:
            self.add(where, f"'outside' but the target pixel {px} is inside the image")

    def order(self) -> None:
        last: dict[str, tuple[int, int]] = {}
        frame_time: dict[int, tuple[int, int]] = {}
        for i, cap in enumerate(self.loaded.captures):
            line = self.loaded.lines[i]
            prev = last.get(cap.camera)
            if prev is not None and cap.time_ns <= prev[0]:
                self.add(
                    self.where(i, "time_ns"),
                    f"times of camera {cap.camera} must increase: {cap.time_ns} after "
                    f"{prev[0]} on line {prev[1]}",
                )
            last[cap.camera] = (cap.time_ns, line)
            first = frame_time.setdefault(cap.frame, (cap.time_ns, line))
            if first[0] != cap.time_ns:
                self.add(
                    self.where(i, "time_ns"),
                    f"the images of frame {cap.frame} share one time: {cap.time_ns} here, "
                    f"{first[0]} on line {first[1]}",
                )

    def designation(self) -> None:
        des, t = self.loaded.designation, self.traverse
        if des is None or t is None or (des.frame, des.camera) not in t._by_key:
            return
        try:
            size = t.image_size(t.capture(des.frame, des.camera))
        except RovertrackError:
            return  # reported with the capture
        if not _inside(des.pixel, size):
            self.add(
                f"{MANIFEST_NAME}: designation.pixel",
                f"{des.pixel.tolist()} is outside the {size[0]}x{size[1]} image of "
                f"{des.camera} at frame {des.frame}",
            )


def image_problem(image: NDArray[Any], rel: str, camera: str, bits: int) -> str | None:
    """Why a decoded image (stored type, ``(height, width)``) does not fit its camera's
    ``bits``: a type too small for them or values outside ``0..2**bits - 1``; None when it fits.

    The per-image half of :func:`validate_traverse` (``rovertrack run`` applies it to each
    image as it reads it, so that no file is decoded twice). ``rel`` names the file.
    """
    if not np.issubdtype(image.dtype, np.integer):
        return None
    top = 2**bits - 1
    key = f"rover.cameras.{camera}.bits"
    if np.iinfo(image.dtype).max < top:
        return f"{rel} is {image.dtype}, too small for {key} = {bits}"
    lo, hi = int(image.min()), int(image.max())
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


def validate_traverse(path: str | os.PathLike[str], *, quick: bool = False) -> ValidationReport:
    """Check a traverse folder completely and return every problem found.

    Parameters
    ----------
    path : str or path-like
        The traverse folder (or its ``traverse.yaml``).
    quick : bool
        Skip decoding images and range maps (the checks that need them are
        :func:`image_problem` and :func:`depth_problem`): what ``rovertrack run`` checks
        before any work.

    Returns
    -------
    ValidationReport
        ``report.ok`` is True when nothing is wrong; ``report.format()`` gives the text.
        Nothing is raised for a bad traverse.
    """
    problems: list[Problem] = []

    def collect(where: str, message: str) -> None:
        problems.append(Problem(where, message))

    loaded = load(path, collect)
    check = _Checker(loaded, problems, quick=quick)
    for i in range(len(loaded.captures)):
        check.capture(i)
    check.order()
    check.designation()
    caps = loaded.captures
    names = list(loaded.rig.cameras) if loaded.rig is not None else sorted({c.camera for c in caps})
    used = {c.camera for c in caps}
    return ValidationReport(
        path=loaded.root,
        problems=problems,
        n_captures=len(caps),
        n_frames=len({c.frame for c in caps}),
        cameras=tuple(c for c in names if c in used),
    )
