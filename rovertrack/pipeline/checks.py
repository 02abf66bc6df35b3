"""What ``rovertrack run`` checks of a traverse: ``rovertrack validate``'s checks, split by cost.

* Before any work, :func:`check_traverse` runs :func:`rovertrack.datasets.validate_traverse`
  with ``quick=True`` (the manifest, every row of the table, the camera models and joint angles,
  the true target pixels against the image size, the order of the times, the designation
  inside its image: nothing decoded) and refuses the traverse with validate's own message.
* As the run reads each image and range map, :class:`CheckedTraverse` applies validate's
  per-file checks to the array it decoded (:func:`~rovertrack.datasets.validate.image_problem`,
  :func:`~rovertrack.datasets.validate.depth_problem`), so no file is decoded twice; what it
  finds goes to ``metrics.json`` ``problems`` (the run completes, exit code 1). An image the
  run never reads is not checked (``rovertrack validate`` decodes every file).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.datasets.parse import load
from rovertrack.datasets.schema import MANIFEST_NAME, Capture, load_yaml
from rovertrack.datasets.traverse import Traverse
from rovertrack.errors import DatasetError

__all__ = ["CheckedTraverse", "check_traverse", "open_checked"]


def check_traverse(path: str | os.PathLike[str]) -> None:
    """Refuse a traverse that ``rovertrack validate`` rejects without decoding a file, or that
    has no designation.

    Raises
    ------
    DatasetError
        ``"PATH: <validate's first problem>"``, with how many more there are.
    """
    from rovertrack.datasets.validate import validate_traverse

    report = validate_traverse(path, quick=True)
    if report.problems:
        more = len(report.problems) - 1
        tail = f" (and {more} more problem(s): rovertrack validate {path})" if more else ""
        msg = f"{path}: {report.problems[0]}{tail}"
        raise DatasetError(msg)
    root = Path(path)
    root = root.parent if root.name == MANIFEST_NAME else root
    manifest = load_yaml((root / MANIFEST_NAME).read_text(encoding="utf-8-sig"), MANIFEST_NAME)
    if manifest.get("designation") is None:  # validate read it: a mapping
        msg = f"{path}: traverse.yaml: designation: the traverse has none to track"
        raise DatasetError(msg)


def _raise(where: str, message: str) -> None:
    msg = f"{where}: {message}"
    raise DatasetError(msg)


class CheckedTraverse(Traverse):
    """A :class:`~rovertrack.datasets.Traverse` that checks each image and range map it reads.

    ``problems`` holds validate's line for each file found wrong (``"captures.csv: line N
    (frame F, CAMERA): image: ..."``), once per file, in the order they were read.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.problems: list[str] = []
        self._checked: set[tuple[int, str]] = set()
        if len(self.designations) > 1:  # never dropped silently (the runner tracks one target)
            first, *rest = (d.id for d in self.designations)
            self.problems.append(
                f"traverse.yaml: designation: {len(self.designations)} targets; run tracks only "
                f"the first ({first!r}), not {', '.join(repr(r) for r in rest)}"
            )

    def __enter__(self) -> CheckedTraverse:
        return self

    def _record(self, cap: Capture, column: str, found: str | None) -> None:
        self._checked.add((cap.index, column))
        if found is not None:
            self.problems.append(f"{self.where(cap)}: {column}: {found}")

    def image(self, capture: Capture | int, *, normalize: bool = True) -> NDArray[Any]:
        """As :meth:`Traverse.image`, checking the stored values against the camera's bits."""
        from rovertrack.datasets.validate import image_problem

        cap = self._get(capture)
        img = super().image(cap, normalize=False)
        bits = self.image_bits[cap.camera]
        if (cap.index, "image") not in self._checked:
            self._record(cap, "image", image_problem(img, cap.image, cap.camera, bits))
        if not normalize:
            return img
        scale = np.float32(1.0 / (2**bits - 1))  # as Traverse.image
        out: NDArray[np.float32] = img.astype(np.float32) * scale
        return out

    def depth(self, capture: Capture | int) -> NDArray[np.float32] | None:
        """As :meth:`Traverse.depth`, checking for negative or infinite ranges."""
        from rovertrack.datasets.validate import depth_problem

        cap = self._get(capture)
        d = super().depth(cap)
        if d is not None and cap.depth is not None and (cap.index, "depth") not in self._checked:
            self._record(cap, "depth", depth_problem(d, cap.depth))
        return d


def open_checked(path: str | os.PathLike[str]) -> CheckedTraverse:
    """:func:`rovertrack.datasets.open_traverse`, giving a :class:`CheckedTraverse`."""
    return CheckedTraverse(load(Path(path), _raise))
