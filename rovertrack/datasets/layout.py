"""The files of a traverse folder: where they go and how they are written.

Used by :class:`~rovertrack.datasets.TraverseWriter` (the layout is listed in
:mod:`rovertrack.datasets.writer`): the top-level names of a traverse (:data:`LAYOUT`), the
camera-model file of each model kind (:func:`model_extension`, :func:`write_model`), the safe
replacement of an existing traverse folder (:func:`prepare_folder`) and the files of one capture
(:func:`write_capture_files`). Every file is written atomically.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel
from rovertrack.calib.io import write_camera_model
from rovertrack.datasets.images import write_depth, write_image
from rovertrack.datasets.schema import CAPTURES_NAME, MANIFEST_NAME
from rovertrack.errors import CalibrationError, DatasetError
from rovertrack.fileio import atomic_write_bytes, ensure_dir, read_bytes

__all__ = [
    "EXTENSIONS",
    "LAYOUT",
    "model_extension",
    "prepare_folder",
    "write_capture_files",
    "write_model",
]

# The names a traverse folder holds at its top (what prepare_folder may remove).
LAYOUT = frozenset({MANIFEST_NAME, CAPTURES_NAME, "cameras", "images", "depth"})
# Camera-model file extension of each model kind.
EXTENSIONS = {
    "CAHV": ".cahv", "CAHVOR": ".cahvor", "CAHVORE": ".cahvore", "PINHOLE": ".yaml",
    "FISHEYE": ".yaml",
}  # fmt: skip


def model_extension(model: CameraModel) -> tuple[str, str | None]:
    """The file extension (and ``format=`` for :func:`write_camera_model`) for a model's type."""
    ext = EXTENSIONS.get(model.kind)
    if ext is None:
        msg = f"no traverse file format for a {model.kind} camera model"
        raise CalibrationError(msg)
    return ext, ("opencv_yaml" if ext == ".yaml" else None)


def prepare_folder(path: Path, overwrite: bool) -> None:
    """Make ``path`` an empty folder; replace an existing one only if it holds a traverse.

    An existing non-empty folder needs ``overwrite`` and must hold nothing but the entries of
    :data:`LAYOUT` and hidden ones. Its manifest is removed first, so an interrupted
    replacement leaves an unfinished traverse, never one that looks complete.
    """
    p = path
    if p.exists() and not p.is_dir():
        msg = f"{p}: exists and is not a folder"
        raise DatasetError(msg)
    entries = sorted(e.name for e in p.iterdir()) if p.exists() else []
    if entries:
        if not overwrite:
            msg = f"{p}: folder exists and is not empty; --overwrite (overwrite=True) replaces it"
            raise DatasetError(msg)
        foreign = [e for e in entries if e not in LAYOUT and not e.startswith(".")]
        if foreign:
            msg = f"{p}: not a traverse folder (holds {foreign[:5]}); refusing to replace it"
            raise DatasetError(msg)
        (p / MANIFEST_NAME).unlink(missing_ok=True)  # first: the folder is now unfinished
        for e in entries:
            q = p / e
            if q.is_dir() and not q.is_symlink():
                shutil.rmtree(q)
            elif e in LAYOUT or e.endswith(".tmp"):
                q.unlink(missing_ok=True)
    ensure_dir(p, probe=True)  # OutputError: a read-only folder or a file in the way


def write_model(root: Path, model: CameraModel, stem: str) -> str:
    """Write ``model`` as ``<root>/<stem><ext>``; return that path relative to ``root``."""
    ext, fmt = model_extension(model)
    rel = f"{stem}{ext}"
    ensure_dir((root / rel).parent)
    write_camera_model(model, root / rel, format=fmt)
    return rel


def write_capture_files(
    root: Path,
    image_rel: str,
    image: NDArray[Any] | Path,
    *,
    image_format: str,
    depth_rel: str | None = None,
    depth_m: NDArray[Any] | None = None,
    model: CameraModel | None = None,
    model_stem: str = "",
) -> None:
    """Write the files of one capture below ``root`` (the values are checked already).

    ``image`` is an array written as ``image_format``, or an image file copied byte for byte;
    ``depth_m`` is written as a float32 range map at ``depth_rel``, ``model`` at
    ``model_stem`` (:func:`write_model`).
    """
    ensure_dir((root / image_rel).parent)
    if isinstance(image, Path):
        atomic_write_bytes(root / image_rel, read_bytes(image, what="the image"))
    else:
        write_image(root / image_rel, image, format=image_format)
    if depth_rel is not None:
        ensure_dir((root / depth_rel).parent)
        write_depth(root / depth_rel, np.asarray(depth_m))
    if model is not None:
        write_model(root, model, model_stem)
