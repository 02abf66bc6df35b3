"""Read a traverse folder: :func:`open_traverse` -> :class:`Traverse` (images loaded lazily).

The reader checks the structure on opening (the manifest against its schema, the rover's
kinematics and camera-model files, every cell of ``captures.csv``, paths staying inside the
folder, unit quaternions, symmetric positive semi-definite covariances, unique
``(frame, camera)`` pairs, the designation naming a capture) and raises :class:`DatasetError` on
the first problem, naming the file, the key or line and what was expected. Images, range maps
and per-capture models are read only when asked for. :func:`rovertrack.datasets.validate_traverse`
runs the same checks collecting every problem (through the same parser,
:func:`rovertrack.datasets.parse.load`), then decodes every file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.io import read_camera_model
from rovertrack.calib.rig import Rig
from rovertrack.datasets.images import read_depth, read_image
from rovertrack.datasets.parse import Loaded, load, strip_root
from rovertrack.datasets.schema import MANIFEST_NAME, Capture, DesignationSpec, path_problem
from rovertrack.errors import DatasetError, RovertrackError

__all__ = ["Capture", "DesignationSpec", "Traverse", "open_traverse"]


# ------------------------------------------------------------------------------ the reader
class Traverse:
    """An opened traverse: manifest, rig and captures; images are read on demand.

    Use :func:`open_traverse` to make one. It is a context manager (leaving it drops the cached
    per-capture models).

    Attributes
    ----------
    path : Path
        The traverse folder.
    name : str
    manifest : dict
        The manifest as loaded (plain values).
    rig : Rig
        Kinematics and camera models (each in its own frame).
    captures : tuple of Capture
        In file order; ``captures[i].index == i``.
    designation : DesignationSpec or None
        The first of ``designations`` (the target a one-target run tracks).
    designations : tuple of DesignationSpec
        Every designated target, in manifest order, ids unique (one for a ``designation``
        mapping, several for a list: docs/dataset-format.md).
    target_world : (3,) ndarray of float64 or None
        True target position in the world frame (metres), when known.
    image_bits : dict of str to int
        Bit depth of each camera's images (``normalize`` divides by ``2**bits - 1``).
    world_frame : str
        Name of the world frame (``world`` unless the manifest says otherwise).
    """

    def __init__(self, loaded: Loaded) -> None:
        assert loaded.manifest is not None and loaded.rig is not None
        self.path: Path = loaded.root
        self.manifest: dict[str, Any] = loaded.manifest
        self.name: str = str(loaded.manifest.get("name", ""))
        self.world_frame: str = str(loaded.manifest.get("world_frame", "world"))
        self.rig: Rig = loaded.rig
        self.captures: tuple[Capture, ...] = tuple(loaded.captures)
        self.designation: DesignationSpec | None = loaded.designation
        self.designations: tuple[DesignationSpec, ...] = tuple(loaded.designations)
        self.target_world: FloatArray | None = loaded.target_world
        self.image_bits: dict[str, int] = dict(loaded.image_bits)
        self._lines = list(loaded.lines)
        self._by_key = {(c.frame, c.camera): c for c in self.captures}
        self._models: dict[str, CameraModel] = {}

    def __repr__(self) -> str:
        return f"<Traverse {self.name!r} {len(self.captures)} captures at {str(self.path)!r}>"

    def __enter__(self) -> Traverse:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Drop cached per-capture models (nothing else is held open)."""
        self._models.clear()

    # ------------------------------------------------------------------ lookups
    def where(self, capture: Capture) -> str:
        """``"captures.csv: line N (frame F, camera C)"`` for messages about a capture."""
        name = self.manifest.get("captures", "captures.csv")
        return (
            f"{name}: line {self._lines[capture.index]} (frame {capture.frame}, {capture.camera})"
        )

    def frames(self) -> tuple[int, ...]:
        """The frame indices present, ascending."""
        return tuple(sorted({c.frame for c in self.captures}))

    def capture(self, frame: int, camera: str) -> Capture:
        """The capture of ``camera`` at ``frame``; :class:`DatasetError` if there is none."""
        try:
            return self._by_key[(frame, camera)]
        except KeyError:
            there = sorted(c.camera for c in self.captures if c.frame == frame)
            msg = (
                f"{self.path}: no capture of camera {camera!r} at frame {frame}; "
                f"cameras at that frame: {there}"
            )
            raise DatasetError(msg) from None

    def _get(self, capture: Capture | int) -> Capture:
        if isinstance(capture, Capture):
            return capture
        if isinstance(capture, (int, np.integer)) and 0 <= capture < len(self.captures):
            return self.captures[int(capture)]
        msg = f"{self.path}: no capture {capture!r}; indices are 0..{len(self.captures) - 1}"
        raise DatasetError(msg)

    def _file(self, rel: str, capture: Capture, column: str) -> Path:
        path = path_problem(self.path, rel)
        if isinstance(path, str):
            msg = f"{self.where(capture)}: {column}: {path}"
            raise DatasetError(msg)
        return path

    def _model_file(self, capture: Capture) -> CameraModel | None:
        if capture.model is None:
            return None
        if capture.model not in self._models:
            path = self._file(capture.model, capture, "model")
            try:
                self._models[capture.model] = read_camera_model(path)
            except RovertrackError as err:
                msg = f"{self.where(capture)}: model: {strip_root(str(err), self.path)}"
                raise DatasetError(msg) from err
        return self._models[capture.model]

    def image_size(self, capture: Capture | int) -> tuple[int, int]:
        """``(width, height)`` the capture's image must have (from its camera model)."""
        cap = self._get(capture)
        model = self._model_file(cap) or self.rig.cameras[cap.camera]
        return model.image_size

    # ------------------------------------------------------------------ data
    def image(self, capture: Capture | int, *, normalize: bool = True) -> NDArray[Any]:
        """The capture's image, ``(height, width)``.

        Parameters
        ----------
        capture : Capture or int
            A capture or its index.
        normalize : bool
            True: float32 in ``[0, 1]`` (value / ``(2**bits - 1)`` with the camera's ``bits``);
            False: the stored type (``uint8`` / ``uint16`` ...).

        Raises
        ------
        DatasetError
            For a missing or undecodable file, or a size that is not the camera model's.
        """
        cap = self._get(capture)
        img = self._read_sized(cap, "image", cap.image, read_image, "the camera model")
        if not normalize:
            return img
        scale = np.float32(1.0 / (2 ** self.image_bits[cap.camera] - 1))
        out: NDArray[np.float32] = img.astype(np.float32) * scale
        return out

    def depth(self, capture: Capture | int) -> NDArray[np.float32] | None:
        """The capture's range map (metres along each pixel's ray, NaN = no hit), or None."""
        cap = self._get(capture)
        if cap.depth is None:
            return None
        return self._read_sized(cap, "depth", cap.depth, read_depth, "the image")

    def _read_sized(
        self, cap: Capture, key: str, rel: str, reader: Callable[[Path], Any], size_of: str
    ) -> Any:
        """Read the file a row names under ``key``; its shape must be the camera's image size."""
        try:
            arr = reader(self._file(rel, cap, key))
        except DatasetError as err:
            msg = f"{self.where(cap)}: {key}: {strip_root(str(err), self.path)}"
            raise DatasetError(msg) from err
        w, h = self.image_size(cap)
        if arr.shape != (h, w):
            msg = (
                f"{self.where(cap)}: {key}: {rel} is {arr.shape[1]}x{arr.shape[0]} px, "
                f"{size_of} is {w}x{h}"
            )
            raise DatasetError(msg)
        return arr

    def joints(
        self, capture: Capture, which: Literal["measured", "commanded", "true"] = "measured"
    ) -> dict[str, float]:
        """``{pan_joint: pan_rad, tilt_joint: tilt_rad}`` as recorded (NaN when unknown)."""
        if which == "measured":
            pan, tilt = capture.pan_measured_rad, capture.tilt_measured_rad
        elif which == "commanded":
            pan, tilt = capture.pan_commanded_rad, capture.tilt_commanded_rad
        elif which == "true":
            pan, tilt = capture.pan_true_rad, capture.tilt_true_rad
        else:
            msg = f"which: expected 'measured', 'commanded' or 'true', got {which!r}"
            raise ValueError(msg)
        return {self.rig.pan_joint: pan, self.rig.tilt_joint: tilt}

    def _joint_values(self, capture: Capture, *, true: bool = False) -> dict[str, float]:
        measured, commanded = self.joints(capture), self.joints(capture, "commanded")
        if true:
            truth = self.joints(capture, "true")
            measured = {k: truth[k] if math.isfinite(truth[k]) else measured[k] for k in truth}
        out: dict[str, float] = {}
        for joint in self.rig.graph.joints_on_path(self.rig.base_frame, capture.camera):
            if joint not in measured:
                msg = f"{self.where(capture)}: camera: rides on joint {joint!r}, not pan or tilt"
                raise DatasetError(msg)
            value = measured[joint] if math.isfinite(measured[joint]) else commanded[joint]
            if not math.isfinite(value):
                kind = "pan" if joint == self.rig.pan_joint else "tilt"
                msg = (
                    f"{self.where(capture)}: no {kind} angle: {kind}_measured_rad and "
                    f"{kind}_commanded_rad are both empty"
                )
                raise DatasetError(msg)
            out[joint] = value
        return out

    def camera_model(
        self,
        capture: Capture,
        frame: Literal["rover", "world"] = "rover",
        which: Literal["estimated", "true"] = "estimated",
    ) -> CameraModel:
        """The capture's camera model in the rover or the world frame.

        The per-capture ``model`` file when the row has one (it is in the rover frame), else the
        rig's camera for the measured joint angles (a joint whose measured angle is NaN uses the
        commanded one). For ``frame="world"`` the rover-frame model is moved by the estimated
        (or, with ``which="true"``, the true) ``T_world_from_rover``. With ``which="true"`` the
        rig's camera is placed with the true joint angles where the row has them, so the model is
        the one the image was really taken with (whatever ``frame``).

        Raises
        ------
        DatasetError
            For a mast camera with neither angle of a joint, no true pose when one is asked
            for, or an unreadable per-capture model; naming the row.
        """
        if frame not in ("rover", "world") or which not in ("estimated", "true"):
            msg = f"frame, which: expected rover|world, estimated|true; got {frame!r}, {which!r}"
            raise ValueError(msg)
        model = self._model_file(capture)
        if model is None:
            joints = self._joint_values(capture, true=which == "true")
            model = self.rig.camera_in(capture.camera, None, joints)
        if frame == "rover":
            return model
        T = (
            capture.T_world_from_rover_est
            if which == "estimated"
            else capture.T_world_from_rover_true
        )
        if T is None:
            msg = f"{self.where(capture)}: no true pose (true_* columns are empty)"
            raise DatasetError(msg)
        return model.transformed(T, frame=self.world_frame)


def _raise(where: str, message: str) -> None:
    msg = f"{where}: {message}"
    raise DatasetError(msg)


def open_traverse(path: str | os.PathLike[str]) -> Traverse:
    """Open a traverse folder (or its ``traverse.yaml``) for reading.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    Traverse
        With the manifest, rig and captures parsed; images are read when asked for.

    Raises
    ------
    DatasetError
        On the first structural problem, naming the file, the key or line, and what was
        expected (:func:`rovertrack.datasets.validate_traverse` lists them all).
    """
    folder = Path(path)
    if folder.name == MANIFEST_NAME and folder.is_file():
        folder = folder.parent

    def fail(where: str, message: str) -> None:  # name the traverse: a run may open several
        _raise(where if where.startswith(str(folder)) else f"{folder / where}", message)

    return Traverse(load(path, fail))  # the shared parser, raising at the first problem
