"""Read a rover description (a :class:`~rovertrack.calib.rig.Rig`) from a YAML file.

The file is either a traverse manifest (its ``rover`` section is used) or a file whose top level
is that section, or holds it under ``rover``. Camera model paths are relative to the file's
folder and must stay inside it; ``bits`` entries of a manifest's cameras are ignored here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from rovertrack.calib.base import CameraModel
from rovertrack.calib.rig import Rig
from rovertrack.configvalues import load_yaml
from rovertrack.errors import CalibrationError, DatasetError, FrameGraphError
from rovertrack.fileio import read_text

__all__ = ["read_rover_file"]


def read_rover_file(path: str | Path) -> Rig:
    """The rig described by a rover YAML file, a traverse manifest or a traverse folder.

    Raises
    ------
    DatasetError
        For a file that cannot be read or parsed, a model path outside the folder, or a
        description that is not valid (the message names the file and the key).
    """
    p = Path(path)
    if p.is_dir():
        p = p / "traverse.yaml"
    p, text = read_text(p, what="the rover description")  # a FIFO is refused, not waited on
    try:
        doc = load_yaml(text)  # 6e-1 is a number, as in YAML 1.2
    except yaml.YAMLError as err:
        msg = f"{p}: not valid YAML: {err}"
        raise DatasetError(msg) from err
    if not isinstance(doc, dict):
        msg = f"{p}: expected a mapping with a 'rover' section, got {type(doc).__name__}"
        raise DatasetError(msg)
    section: Any = doc.get("rover", doc)
    where = f"{p}: rover" if "rover" in doc else str(p)
    if isinstance(section, dict) and isinstance(section.get("cameras"), dict):
        section = dict(section)
        section["cameras"] = {
            name: {k: v for k, v in entry.items() if k != "bits"}
            if isinstance(entry, dict)
            else entry
            for name, entry in section["cameras"].items()
        }
    root = p.parent.resolve()

    def load_model(name: str, rel: str) -> CameraModel:
        from rovertrack.calib.io import read_camera_model

        target = (root / rel).resolve()
        if Path(rel).is_absolute() or not target.is_relative_to(root):
            msg = f"{where}.cameras.{name}.model: {rel!r} is outside the folder {root}"
            raise DatasetError(msg)
        try:
            return read_camera_model(target)
        except CalibrationError as err:
            msg = f"{where}.cameras.{name}.model: {err}"
            raise DatasetError(msg) from err

    try:
        return Rig.from_dict(section, load_model=load_model, where=where)
    except (CalibrationError, FrameGraphError) as err:
        raise DatasetError(str(err)) from err
