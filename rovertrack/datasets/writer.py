"""Write a traverse folder: :class:`TraverseWriter`, used by the simulator and the importers.

The writer checks every value as it is added (what :func:`~rovertrack.datasets.validate_traverse`
would reject is refused here, with a :class:`DatasetError` or :class:`ShapeError` naming the
argument), writes camera models when it starts and each image (range map, per-capture model)
when it is added, and writes ``captures.csv`` and then ``traverse.yaml`` on :meth:`close`. Every
file is written atomically, and the manifest last: a folder without ``traverse.yaml`` is an
unfinished traverse. The same inputs give the same bytes (no time stamps, fixed encoders, floats
written exactly with ``repr``). Where each file goes and how it is written:
:mod:`rovertrack.datasets.layout`.

Layout written::

    traverse.yaml  captures.csv
    cameras/<camera>.<ext>                    (.cahv, .cahvor, .cahvore, or .yaml for pinhole)
    cameras/<camera>/<frame:06d>.<ext>        per-capture models (rover frame), if given
    images/<camera>/<frame:06d>.png           (or .tif / .pgm)
    depth/<camera>/<frame:06d>.tif            float32 range maps, if given
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.datasets.images import IMAGE_EXTENSIONS, WRITE_FORMATS, read_image
from rovertrack.datasets.layout import (
    model_extension,
    prepare_folder,
    write_capture_files,
    write_model,
)
from rovertrack.datasets.schema import (
    CAPTURES_NAME,
    COLUMNS,
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST_NAME,
    Capture,
    RowParser,
    schema_errors,
)
from rovertrack.errors import DatasetError, ShapeError
from rovertrack.fileio import atomic_write_text
from rovertrack.geometry import T_to_q_wxyz_t, check_T

__all__ = ["TraverseWriter", "model_extension"]

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def _plain(value: Any, where: str) -> Any:
    """Provenance values as plain YAML-able Python values (numpy scalars and arrays allowed)."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    msg = f"{where}: cannot store a {type(value).__name__} in the manifest"
    raise DatasetError(msg)


def _cell(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))


def _int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        msg = f"{name}: expected an integer, got {value!r}"
        raise DatasetError(msg)
    return int(value)


def _raise(where: str, message: str) -> None:
    msg = f"{where}: {message}"
    raise DatasetError(msg)


def _pose_cells(T: FloatArray | None) -> list[str]:
    if T is None:
        return [""] * 7
    q, t = T_to_q_wxyz_t(T)
    return [repr(float(x)) for x in (*t, *q)]


class TraverseWriter:
    """Write a traverse folder, capture by capture.

    Parameters
    ----------
    path : str or path-like
        The folder to create (parents too). An existing non-empty folder needs ``overwrite``,
        and is replaced only if it holds nothing but a traverse's files.
    rig : Rig
        The rover; its camera models are written to ``cameras/``.
    name : str
        Traverse name (manifest ``name``).
    description : str
    image_bits : int or mapping of str to int
        Bit depth of the images of every camera (or of each camera), 1..16.
    provenance : mapping, optional
        ``generator``, ``version``, ``parameters``... (plain values; no time stamps, so that the
        same run gives the same bytes).
    overwrite : bool

    Examples
    --------
    >>> import tempfile
    >>> from rovertrack.sim.rover import default_rig
    >>> rig = default_rig(mast_size=(8, 6), haz_size=(8, 6))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     with TraverseWriter(tmp + "/t", rig, name="demo", image_bits=8) as w:
    ...         cap = w.add_capture(time_ns=0, frame=0, stop=0, stage="panorama",
    ...                             camera="mast_left", image=np.zeros((6, 8), np.uint8),
    ...                             T_world_from_rover_est=np.eye(4), pan_measured_rad=0.1,
    ...                             tilt_measured_rad=-0.2)
    ...     cap.image
    'images/mast_left/000000.png'
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        rig: Rig,
        *,
        name: str,
        description: str = "",
        image_bits: int | Mapping[str, int] = 12,
        provenance: Mapping[str, Any] | None = None,
        overwrite: bool = False,
    ) -> None:
        from rovertrack import __version__

        self.path = Path(path)
        self.rig = rig
        if not isinstance(name, str) or not name:
            msg = f"name: expected a non-empty string, got {name!r}"
            raise DatasetError(msg)
        for cam in rig.cameras:
            if not _NAME.match(cam):
                msg = f"rig: camera name {cam!r} is not usable as a file name ([A-Za-z0-9_.-])"
                raise DatasetError(msg)
        bits = dict.fromkeys(rig.cameras, image_bits) if isinstance(image_bits, int) else image_bits
        missing = sorted(set(rig.cameras) - set(bits))
        if missing:
            msg = f"image_bits: no bit depth for cameras {missing}"
            raise DatasetError(msg)
        for cam in rig.cameras:
            b = bits[cam]
            if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 1 <= b <= 16:
                msg = f"image_bits[{cam!r}]: expected an integer 1..16, got {b!r}"
                raise DatasetError(msg)
        self.image_bits = {cam: int(bits[cam]) for cam in rig.cameras}
        self._prov = _plain(
            {"generator": "rovertrack.datasets.TraverseWriter", "version": __version__}
            | dict(provenance or {}),
            "provenance",
        )
        self._name, self._description = name, str(description)
        self._rows: list[list[str]] = []
        self._keys: set[tuple[int, str]] = set()
        self._last_time: dict[str, int] = {}
        self._frame_time: dict[int, int] = {}
        self._designation: dict[str, Any] | None = None
        self._target: list[float] | None = None
        self._closed = False
        prepare_folder(self.path, overwrite)
        self._model_paths: dict[str, str] = {}
        for cam, model in rig.cameras.items():
            self._model_paths[cam] = write_model(self.path, model, f"cameras/{cam}")
        self._arm_path: str | None = None
        if rig.arm is not None:  # the arm's URDF is copied in: a traverse names only its files
            from rovertrack.fileio import read_text

            _, urdf = read_text(rig.arm.urdf, what="the arm's URDF")
            self._arm_path = f"arm/{Path(rig.arm.urdf).name}"
            (self.path / "arm").mkdir(exist_ok=True)
            atomic_write_text(self.path / self._arm_path, urdf)

    # ------------------------------------------------------------------ set-up
    def _check_open(self) -> None:
        if self._closed:
            msg = f"{self.path}: the writer is closed"
            raise DatasetError(msg)

    # ------------------------------------------------------------------ manifest parts
    def set_designation(self, frame: int, camera: str, pixel: ArrayLike) -> None:
        """The designated target pixel ``(u, v)`` in the capture (frame, camera)."""
        self._check_open()
        self.rig.check_camera(camera)
        px = np.asarray(pixel, dtype=np.float64)
        if px.shape != (2,) or not np.all(np.isfinite(px)):
            msg = f"pixel: expected finite (u, v), got {np.asarray(pixel).tolist()}"
            raise ShapeError(msg)
        f = _int(frame, "frame")
        self._designation = {"frame": f, "camera": camera, "pixel": [float(x) for x in px]}

    def set_target(self, position_world_m: ArrayLike) -> None:
        """The target's true position (world frame, metres)."""
        self._check_open()
        p = np.asarray(position_world_m, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            got = np.asarray(position_world_m).tolist()
            msg = f"position_world_m: expected 3 finite numbers, got {got}"
            raise ShapeError(msg)
        self._target = [float(x) for x in p]

    # ------------------------------------------------------------------ captures
    def _image(self, image: NDArray[Any] | str | os.PathLike[str], camera: str,
               size: tuple[int, int]) -> NDArray[Any]:  # fmt: skip
        """The image as an array, checked against the model's size and the camera's bits."""
        if isinstance(image, (str, os.PathLike)):
            if Path(image).suffix.lower() not in IMAGE_EXTENSIONS:
                msg = f"image: {image}: unknown image extension {Path(image).suffix!r}"
                raise DatasetError(msg)
            arr = read_image(image)
        else:
            arr = np.asarray(image)
            if arr.ndim != 2 or arr.dtype not in (np.uint8, np.uint16):
                msg = f"image: expected a 2-D uint8 or uint16 array, got {arr.dtype} {arr.shape}"
                raise ShapeError(msg)
        if arr.shape != (size[1], size[0]):
            w, h = size
            msg = f"image: {arr.shape[1]}x{arr.shape[0]} px, the {camera} model is {w}x{h}"
            raise ShapeError(msg)
        bits = self.image_bits[camera]
        top = 2**bits - 1
        if np.issubdtype(arr.dtype, np.integer) and (
            np.iinfo(arr.dtype).max < top or int(arr.max()) > top or int(arr.min()) < 0
        ):
            lo, hi = int(arr.min()), int(arr.max())
            msg = f"image: {arr.dtype} values {lo}..{hi} do not fit {bits} bits (0..{top})"
            raise DatasetError(msg)
        return arr

    def _check_keys(self, t_ns: int, fr: int, camera: str) -> None:
        self.rig.check_camera(camera)
        if (fr, camera) in self._keys:
            msg = f"frame {fr}, camera {camera}: captured already"
            raise DatasetError(msg)
        last = self._last_time.get(camera)
        if last is not None and t_ns <= last:
            msg = f"time_ns: {t_ns} does not follow {last}, the last time of {camera}"
            raise DatasetError(msg)
        if self._frame_time.get(fr, t_ns) != t_ns:
            first = self._frame_time[fr]
            msg = f"time_ns: the images of frame {fr} share one time ({first}), got {t_ns}"
            raise DatasetError(msg)

    def add_capture(
        self,
        *,
        time_ns: int,
        frame: int,
        stop: int,
        stage: str,
        camera: str,
        image: NDArray[Any] | str | os.PathLike[str],
        T_world_from_rover_est: ArrayLike,
        pose_cov_est: ArrayLike | None = None,
        pan_measured_rad: float = math.nan,
        tilt_measured_rad: float = math.nan,
        pan_commanded_rad: float = math.nan,
        tilt_commanded_rad: float = math.nan,
        T_world_from_rover_true: ArrayLike | None = None,
        pan_true_rad: float = math.nan,
        tilt_true_rad: float = math.nan,
        target_pixel_true: ArrayLike | None = None,
        target_visibility: str | None = None,
        depth_m: NDArray[Any] | None = None,
        image_format: str = "png",
        model: CameraModel | None = None,
    ) -> Capture:
        """Add one image capture; its files are written now, its row on :meth:`close`.

        Parameters
        ----------
        image : (h, w) ndarray of uint8 / uint16, or a path
            The image (written as ``image_format``: png, tiff or pgm), or an existing image
            file of any readable format (PDS3 .IMG, RAW, ...), copied byte for byte. Its size
            must be the camera model's and its values must fit the camera's bits.
        T_world_from_rover_est, T_world_from_rover_true : (4, 4) array_like
        pan_true_rad, tilt_true_rad : float
            The true mast joint angles (simulators know them), radians.
        pose_cov_est : (6, 6) array_like, optional
            Right-perturbation covariance ``[rho (m), phi (rad)]``, symmetric PSD.
        depth_m : (h, w) array_like of float, optional
            Range along each pixel's ray (metres), NaN where nothing is hit.
        model : CameraModel, optional
            This capture's camera model in the rover frame (overrides the rig kinematics).

        Returns
        -------
        Capture
            The row as :func:`open_traverse` will read it back.

        Raises
        ------
        DatasetError, ShapeError, CalibrationError
            Naming the argument: a bad stage / camera / visibility, a repeated (frame, camera),
            a time that does not increase for the camera or differs within a frame, a
            non-rigid pose, a covariance that is not symmetric PSD, an image of the wrong
            size, type or bit depth. Nothing is written then.
        """
        self._check_open()
        t_ns, fr, st = _int(time_ns, "time_ns"), _int(frame, "frame"), _int(stop, "stop")
        self._check_keys(t_ns, fr, camera)
        if image_format not in WRITE_FORMATS:
            msg = f"image_format: expected one of {sorted(WRITE_FORMATS)}, got {image_format!r}"
            raise DatasetError(msg)
        T_est = check_T(T_world_from_rover_est, "T_world_from_rover_est")
        T_true = None
        if T_world_from_rover_true is not None:
            T_true = check_T(T_world_from_rover_true, "T_world_from_rover_true")
        cov = None if pose_cov_est is None else np.asarray(pose_cov_est, dtype=np.float64)
        if cov is not None and cov.shape != (6, 6):
            msg = f"pose_cov_est: expected shape (6, 6), got {cov.shape}"
            raise ShapeError(msg)
        px = None if target_pixel_true is None else np.asarray(target_pixel_true, dtype=float)
        if px is not None and (px.shape != (2,) or not np.all(np.isfinite(px))):
            msg = f"target_pixel_true: expected finite (u, v) or None, got {px.tolist()}"
            raise ShapeError(msg)
        size = (model or self.rig.cameras[camera]).image_size
        if depth_m is not None and np.shape(depth_m) != (size[1], size[0]):
            msg = f"depth_m: shape {np.shape(depth_m)}, the image is {size[0]}x{size[1]} px"
            raise ShapeError(msg)
        arr = self._image(image, camera, size)
        stem = f"{camera}/{fr:06d}"
        src = Path(image) if isinstance(image, (str, os.PathLike)) else None
        ext = WRITE_FORMATS[image_format][0] if src is None else src.suffix.lower()
        image_rel = f"images/{stem}{ext}"
        depth_rel = None if depth_m is None else f"depth/{stem}.tif"
        model_rel = None if model is None else f"cameras/{stem}{model_extension(model)[0]}"
        angles = (pan_measured_rad, tilt_measured_rad, pan_commanded_rad, tilt_commanded_rad)
        row = [str(t_ns), str(fr), str(st), stage, camera, image_rel, *map(_cell, angles)]
        row += _pose_cells(T_est)
        row.append("" if cov is None else " ".join(repr(float(x)) for x in cov.ravel()))
        row += _pose_cells(T_true)
        row += [_cell(pan_true_rad), _cell(tilt_true_rad)]
        row += ["", ""] if px is None else [repr(float(px[0])), repr(float(px[1]))]
        row += [target_visibility or "", depth_rel or "", model_rel or ""]
        # The reader's own checks of every cell (stage, angles, visibility, covariance ...).
        parser = RowParser(dict(zip(COLUMNS, row, strict=True)), "add_capture", _raise, self.path)
        out = parser.capture(len(self._rows), self.rig)
        assert out is not None  # _raise raised otherwise
        # Every value is checked: write the files, then keep the row for close().
        write_capture_files(
            self.path,
            image_rel,
            arr if src is None else src,
            image_format=image_format,
            depth_rel=depth_rel,
            depth_m=depth_m,
            model=model,
            model_stem=f"cameras/{stem}",
        )
        self._rows.append(row)
        self._keys.add((fr, camera))
        self._last_time[camera] = t_ns
        self._frame_time[fr] = t_ns
        return out

    # ------------------------------------------------------------------ finishing
    def manifest(self) -> dict[str, Any]:
        """The manifest :meth:`close` writes (plain values, key order as written)."""
        rover = self.rig.to_dict(self._model_paths)
        for cam, entry in rover["cameras"].items():
            entry["bits"] = self.image_bits[cam]
        if self._arm_path is not None:
            rover["arm"]["urdf"] = self._arm_path
        out: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": self._name,
            "description": self._description,
            "provenance": self._prov,
            "world_frame": "world",
            "rover": rover,
            "designation": self._designation,
            "target": None if self._target is None else {"position_world_m": self._target},
            "captures": CAPTURES_NAME,
        }
        return out

    def close(self) -> Path:
        """Write ``captures.csv`` then ``traverse.yaml``; return the traverse folder.

        Raises
        ------
        DatasetError
            If the designation names no capture or the manifest breaks the schema.
        """
        if self._closed:
            return self.path
        des = self._designation
        if des is not None and (des["frame"], des["camera"]) not in self._keys:
            msg = f"designation: no capture of camera {des['camera']} at frame {des['frame']}"
            raise DatasetError(msg)
        manifest = self.manifest()
        errors = schema_errors(manifest)
        if errors:
            key, message = errors[0]
            msg = f"{MANIFEST_NAME}: {key or '(top)'}: {message}"
            raise DatasetError(msg)
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(COLUMNS)
        writer.writerows(self._rows)
        atomic_write_text(self.path / CAPTURES_NAME, buf.getvalue())
        text = yaml.safe_dump(manifest, sort_keys=False, default_flow_style=None, width=100)
        atomic_write_text(self.path / MANIFEST_NAME, text)
        self._closed = True
        return self.path

    def __enter__(self) -> TraverseWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:  # after an error the folder stays unfinished (no traverse.yaml)
            self.close()
