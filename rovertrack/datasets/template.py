"""A traverse template to fill in by hand: the manifest from a rover description, the table's
header, and a folder per camera for its images.

:func:`write_template` writes what ``rovertrack init`` makes: ``traverse.yaml`` (the rover's
frames, mast joints, stereo pairs and each camera's model copied to ``cameras/``),
``captures.csv`` with the full header and no rows (CSV has no comments, so the example row lives
in :func:`next_steps` and in docs/dataset-format.md), and an empty ``images/<camera>/`` per
camera. The template is a valid traverse (``rovertrack validate`` passes it with 0 captures).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from rovertrack.calib.rig import Rig
from rovertrack.datasets.schema import CAPTURES_NAME, COLUMNS, MANIFEST_NAME
from rovertrack.datasets.writer import TraverseWriter
from rovertrack.errors import DatasetError

__all__ = ["next_steps", "rover_file_bits", "write_template"]


def rover_file_bits(path: str | os.PathLike[str]) -> dict[str, int]:
    """The ``bits`` a rover file (or traverse manifest) gives its cameras (those that have one)."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST_NAME
    try:
        doc: Any = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return {}  # read_rover_file reports what is wrong with the file
    section = doc.get("rover", doc) if isinstance(doc, dict) else None
    cameras = section.get("cameras") if isinstance(section, dict) else None
    if not isinstance(cameras, dict):
        return {}
    return {
        str(name): entry["bits"]
        for name, entry in cameras.items()
        if isinstance(entry, dict) and isinstance(entry.get("bits"), int)
    }


def write_template(
    path: str | os.PathLike[str],
    rig: Rig,
    *,
    name: str,
    image_bits: int | Mapping[str, int] = 12,
    description: str = "",
    overwrite: bool = False,
) -> Path:
    """Write a traverse template for ``rig`` into the folder ``path``; return the folder.

    Parameters
    ----------
    path : str or path-like
        The folder to create; an existing non-empty one needs ``overwrite`` and must hold only
        a traverse's files.
    rig : Rig
        The rover (camera models in their own frames).
    name : str
        The traverse's name (manifest ``name``).
    image_bits : int or mapping of str to int
        Bit depth of each camera's images, 1..16.

    Raises
    ------
    DatasetError
        For a name, bit depth or folder the writer refuses (the message says which).
    """
    folder = Path(path)
    writer = TraverseWriter(
        folder,
        rig,
        name=name,
        description=description,
        image_bits=image_bits,
        provenance={"generator": "rovertrack init"},
        overwrite=overwrite,
    )
    out = writer.close()
    for camera in rig.cameras:
        (out / "images" / camera).mkdir(parents=True, exist_ok=True)
    if not (out / MANIFEST_NAME).is_file():  # pragma: no cover - the writer raises first
        msg = f"{out}: the template was not written"
        raise DatasetError(msg)
    return out


def next_steps(folder: Path, rig: Rig) -> list[str]:
    """What is left to fill in, as lines to print (camera names and the columns to write)."""
    mast, body = list(rig.mast_cameras), list(rig.body_cameras)
    cam = mast[0] if mast else next(iter(rig.cameras))
    angles = "0.1,-0.3,0.1,-0.3" if cam in mast else ",,,"
    example = (
        f"1000000000,0,0,panorama,{cam},images/{cam}/000000.png,{angles},"
        "0,0,0,1,0,0,0" + "," * (len(COLUMNS) - 17)
    )
    pairs = ", ".join(f"{k}: {a} + {b}" for k, (a, b) in rig.stereo_pairs.items()) or "none"
    return [
        f"wrote {folder}: {MANIFEST_NAME}, {CAPTURES_NAME} (header only), cameras/, images/",
        f"cameras: {', '.join(rig.cameras)} (mast: {', '.join(mast) or 'none'}; "
        f"body: {', '.join(body) or 'none'}); stereo pairs: {pairs}",
        "next:",
        f"  1. put each camera's images in images/<camera>/ and check 'bits' in {MANIFEST_NAME}",
        f"  2. add one row per image to {CAPTURES_NAME}; the images of a stereo pair share "
        "'frame' and 'time_ns'; leave unknown cells empty; est_* (the pose) is required and "
        "mast cameras need pan/tilt angles (measured or commanded), e.g.",
        f"     {example}",
        f"  3. set 'designation' in {MANIFEST_NAME}: {{frame: 0, camera: {cam}, pixel: [U, V]}}",
        f"  4. rovertrack validate {folder}",
    ]
