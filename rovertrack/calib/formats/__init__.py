"""Camera-model file formats: one module per format, one uniform interface.

Every format module offers

* ``parse_<fmt>(text, *, source) -> CameraModel``: read the model from the file's text
  (``source`` names the file in error messages);
* ``format_<fmt>(model) -> str``: the text of a file holding ``model`` (raises
  :class:`~rovertrack.errors.CalibrationError` saying why when the format cannot hold it);
* ``looks_like_<fmt>(text) -> bool``: a cheap test of the content, used by
  :func:`rovertrack.calib.io.read_camera_model` to pick the format.

Modules:

* :mod:`.cmod`: JPL cmod / mrcal ``.cahv``, ``.cahvor``, ``.cahvore`` text files;
* :mod:`.pds3`: PDS3 ODL labels (``.IMG`` with an attached label, detached ``.LBL``) and
  VICAR labels (``.VIC``), with their ``GEOMETRIC_CAMERA_MODEL`` group;
* :mod:`.m2020_json`: Mars 2020 raw-image metadata JSON;
* :mod:`.opencv_yaml`, :mod:`.ros_yaml`: OpenCV FileStorage and ROS ``camera_info`` YAML.

This package module also holds the few helpers the JPL-family readers and writers share
(building a CAHV / CAHVOR / CAHVORE model with the file named in its errors, writing floats
exactly). Files are read and written only in :mod:`rovertrack.calib.io`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import CalibrationError

__all__ = [
    "JPL_KINDS",
    "build_jpl_model",
    "construct",
    "fmt_float",
    "jpl_kind",
    "jpl_vectors",
    "model_class",
    "pinhole_as_cahv",
]

#: The JPL model kinds (``CameraModel.kind``) the CAHV-family formats hold.
JPL_KINDS = ("CAHV", "CAHVOR", "CAHVORE")

_MODULES = {
    "CAHV": ("rovertrack.calib.cahv", "CAHV"),
    "CAHVOR": ("rovertrack.calib.cahvor", "CAHVOR"),
    "CAHVORE": ("rovertrack.calib.cahvore", "CAHVORE"),
    "PINHOLE": ("rovertrack.calib.pinhole", "PinholeModel"),
}

# Numbers whose products overflow float64 make nonsense models; the models' validation
# would only warn about them, so their construction runs with these floating-point errors
# raised and reported as a CalibrationError naming the file.
_NUMERIC_ERRORS = {"over": "raise", "invalid": "raise", "divide": "raise", "under": "ignore"}


def fmt_float(x: float) -> str:
    """``repr`` of a finite float: the shortest text that reads back to the same double.

    >>> fmt_float(0.1), fmt_float(1e-05), fmt_float(3)
    ('0.1', '1e-05', '3.0')
    """
    return repr(float(x))


def model_class(kind: str, *, source: str) -> Any:
    """The class of the model ``kind`` ("CAHV", "CAHVOR", "CAHVORE", "PINHOLE").

    Imported lazily: the model modules are independent of the file formats. A missing
    module gives a :class:`CalibrationError` naming the file that needed it.
    """
    module_name, class_name = _MODULES[kind]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name != module_name:
            raise
        msg = f"{source}: reading a {kind} model needs {module_name}, which is not installed"
        raise CalibrationError(msg) from err
    return getattr(module, class_name)


def construct(
    kind: str,
    args: Sequence[Any],
    kwargs: dict[str, Any],
    *,
    source: str,
    locate: Callable[[str], str | None] | None = None,
) -> CameraModel:
    """Build a model, re-raising its :class:`CalibrationError` with the file and the key.

    The models raise errors such as ``"H: degenerate model, ..."`` without a file name;
    ``locate`` maps the leading name of such a message (``"H"``, ``"image size"``) to where
    it sits in the file (``"line 5"``, ``"MODEL_COMPONENT_3 (line 120)"``).
    """
    cls = model_class(kind, source=source)
    try:
        with np.errstate(**_NUMERIC_ERRORS):  # type: ignore[arg-type]
            model: CameraModel = cls(*args, **kwargs)
    except CalibrationError as err:
        text = str(err)
        head = text.split(":", 1)[0].strip()
        where = locate(head) if locate is not None else None
        msg = f"{source}: {where}: {text}" if where else f"{source}: {text}"
        raise CalibrationError(msg) from err
    except FloatingPointError as err:
        msg = f"{source}: {kind} model: numbers out of range ({err})"
        raise CalibrationError(msg) from err
    return model


def build_jpl_model(
    kind: str,
    vectors: Mapping[str, Sequence[float]],
    *,
    width: int,
    height: int,
    frame: str | None,
    model_type: int | None = None,
    linearity: float | None = None,
    source: str,
    locate: Callable[[str], str | None] | None = None,
) -> CameraModel:
    """Build a CAHV, CAHVOR or CAHVORE model from its vectors (keys ``"C"`` ... ``"E"``).

    Raises
    ------
    CalibrationError
        Prefixed with ``source`` and the location of the offending key.
    """
    names = {"CAHV": "CAHV", "CAHVOR": "CAHVOR", "CAHVORE": "CAHVORE"}[kind]
    args = [vectors[k] for k in names]
    kwargs: dict[str, Any] = {"width": width, "height": height, "frame": frame}
    if kind == "CAHVORE":
        kwargs["model_type"] = model_type
        kwargs["linearity"] = linearity
    return construct(kind, args, kwargs, source=source, locate=locate)


def jpl_kind(model: CameraModel) -> str | None:
    """``"CAHV"``, ``"CAHVOR"`` or ``"CAHVORE"`` for a JPL model, else None."""
    kind = getattr(type(model), "kind", None)
    return kind if kind in JPL_KINDS else None


def jpl_vectors(model: CameraModel) -> dict[str, FloatArray]:
    """The vectors of a JPL model as ``{"C": ..., "A": ..., ...}`` (only those it has)."""
    kind = jpl_kind(model)
    if kind is None:
        msg = f"{type(model).__name__}: not a CAHV, CAHVOR or CAHVORE model"
        raise CalibrationError(msg)
    return {k: np.asarray(getattr(model, k.lower()), dtype=np.float64) for k in kind}


def pinhole_as_cahv(model: CameraModel, *, target: str) -> CameraModel:
    """The CAHV equivalent of a distortion-free pinhole model, for the JPL formats.

    Raises
    ------
    CalibrationError
        If the model has distortion (``target`` names the format that cannot hold it) or
        is not a pinhole model at all.
    """
    distortion = getattr(model, "distortion", None)
    if getattr(type(model), "kind", None) in JPL_KINDS or distortion is None:
        msg = f"{target}: cannot hold a {type(model).__name__} model"
        raise CalibrationError(msg)
    shown = getattr(model, "distortion_coefficients", distortion)  # without the padding
    coeffs = np.asarray(shown, dtype=np.float64).reshape(-1)
    if np.any(coeffs != 0.0):
        msg = (
            f"{target}: holds only JPL models; a PinholeModel with distortion "
            f"{[float(c) for c in coeffs]} has no exact CAHV/CAHVOR/CAHVORE equivalent"
        )
        raise CalibrationError(msg)
    from rovertrack.calib.cahv import CAHV

    fx, fy = float(model.fx), float(model.fy)  # type: ignore[attr-defined]
    cx, cy = float(model.cx), float(model.cy)  # type: ignore[attr-defined]
    skew = float(getattr(model, "skew", 0.0))
    K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    T = np.asarray(getattr(model, "T_frame_from_cam", np.eye(4)), dtype=np.float64)
    return CAHV.from_intrinsics(K, T, width=model.width, height=model.height, frame=model.frame)
