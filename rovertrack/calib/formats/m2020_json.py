"""Mars 2020 raw-image metadata JSON (the ``-metadata.json`` next to a raw-image PNG).

The camera model is ``camera_model_component_list`` =
``"(C);(A);(H);(V);(O);(R);(E);type;param"`` (CAHVORE; CAHVOR stops after R, CAHV after V)
with ``camera_model_type`` naming the kind. The vectors are used exactly as printed.

Which pixels the model refers to. ``subframe_rect`` = ``[first sample, first line, width,
height]`` is the part of the full sensor frame (5120 x 3840 for the Navcams, 1-based) that
was read out, ``scale_factor`` the on-board downsampling, and ``dimension`` = ``(W, H)`` the
delivered image (``subframe width / scale`` x ``subframe height / scale``). The model refers
to the **delivered image**: its pixel ``(u, v)`` is the image's column ``u``, row ``v``.
Evidence from the two products in ``shared/data/real/m2020``:

* ``camera_vector`` (the pointing published with the image) is the ray of the model's
  linear part (C, A, H, V) through the image centre ``(W/2, H/2)`` = (644, 484), to the
  printed precision, for both products (the full frame's centre is 39 and 50 deg away);
* the right Navcam product (``subframe_rect = [2545, 1, 2576, 1936]``, ``scale_factor =
  2``) has ``A.H`` = 17 px and ``|A x H|`` = 1476 px: the full-frame principal point
  (about 2580 px) moved by the subframe and halved, the focal length halved;
* the left product (``[1, 1, 1288, 968]``, scale 1) is the top-left full-resolution tile
  of the sensor, so its image and full-frame pixels coincide: its principal point (2595,
  1943) lies outside the 1288 x 968 tile simply because the tile is a corner of the frame.

So the model gets ``width, height = dimension`` and needs no correction;
:func:`full_frame_model` gives the same camera in full-sensor pixels (to place tiles of
one exposure in a mosaic).

The JSON does not name the model's frame. For rover cameras it is the rover navigation
frame (C equals ``camera_position``, about 1.9 m above the origin, z down, as in MSL's
labels), so ``model.frame`` is ``"ROVER_NAV_FRAME"``; for the helicopter's cameras
(``instrument`` ``HELI_*``) it is left None. A ``reference_coord_system_name`` key (written
by :func:`format_m2020_json`, not by NASA) overrides both.
"""

from __future__ import annotations

import json
import math
import re
import reprlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.formats import (
    build_jpl_model,
    fmt_float,
    jpl_kind,
    jpl_vectors,
    pinhole_as_cahv,
)
from rovertrack.errors import CalibrationError

__all__ = [
    "M2020Metadata",
    "format_m2020_json",
    "full_frame_model",
    "looks_like_m2020_json",
    "parse_m2020_json",
    "parse_m2020_metadata",
]

ROVER_FRAME = "ROVER_NAV_FRAME"
_KEY = "camera_model_component_list"
_FRAME_KEY = "reference_coord_system_name"
_COUNTS = {"CAHV": 4, "CAHVOR": 6, "CAHVORE": 9}
_NUMBER = re.compile(r"\s*[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\s*")


@dataclass(frozen=True, eq=False)
class M2020Metadata:
    """The camera model of a Mars 2020 raw image and the geometry published with it.

    Attributes
    ----------
    model : CameraModel
        For the delivered image (see the module docstring).
    image_size : (int, int)
        ``dimension``: (width, height) of the delivered image, pixels.
    subframe_rect : (4,) tuple of float or None
        ``(first sample, first line, width, height)`` on the full sensor, 1-based pixels.
    scale_factor : int
        On-board downsampling (1 when not given).
    mast_az_rad, mast_el_rad : float or None
        ``mast_az`` / ``mast_el``, converted from degrees.
    camera_vector, camera_position : (3,) ndarray or None
        Pointing (unit) and camera centre (metres) as published.
    """

    model: CameraModel
    image_size: tuple[int, int]
    subframe_rect: tuple[float, float, float, float] | None
    scale_factor: int
    mast_az_rad: float | None
    mast_el_rad: float | None
    camera_vector: FloatArray | None
    camera_position: FloatArray | None
    instrument: str | None
    image_id: str | None
    sol: int | None


def looks_like_m2020_json(text: str) -> bool:
    """True when ``text`` is a JSON object with a ``camera_model_component_list``.

    >>> looks_like_m2020_json('{"camera_model_component_list": "(0,0,0);(0,0,1)"}')
    True
    """
    return text.lstrip().startswith("{") and f'"{_KEY}"' in text


def _load(text: str, *, source: str) -> dict[str, Any]:
    if not text.strip():
        msg = f"{source}: empty file"
        raise CalibrationError(msg)
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        where = f"line {err.lineno}: " if isinstance(err, json.JSONDecodeError) else ""
        msg = f"{source}: {where}not valid JSON ({err})"
        raise CalibrationError(msg) from err
    if not isinstance(doc, dict):
        msg = f"{source}: expected a JSON object, got {type(doc).__name__}"
        raise CalibrationError(msg)
    return doc


def _tuple_numbers(value: Any, count: int | None, *, source: str, key: str) -> list[float]:
    """Numbers from ``"(a,b,c)"``, ``"a"``, ``[a, b, c]`` or a number."""
    if isinstance(value, bool):
        items: list[Any] = [value]
    elif isinstance(value, int | float):
        items = [value]
    elif isinstance(value, list):
        items = value
    elif isinstance(value, str):
        inner = value.strip()
        if inner.startswith("(") and inner.endswith(")"):
            inner = inner[1:-1]
        items = inner.split(",") if inner.strip() else []
    else:
        msg = f"{source}: {key}: expected numbers, got {reprlib.repr(value)}"
        raise CalibrationError(msg)
    out = []
    for item in items:
        number = isinstance(item, int | float) and not isinstance(item, bool)
        if number or (isinstance(item, str) and _NUMBER.fullmatch(item)):
            out.append(float(item))
        else:
            shown = f"{reprlib.repr(item)} in {reprlib.repr(value)}"
            msg = f"{source}: {key}: expected numbers, got {shown}"
            raise CalibrationError(msg)
    if count is not None and len(out) != count:
        msg = f"{source}: {key}: expected {count} numbers, got {len(out)} in {reprlib.repr(value)}"
        raise CalibrationError(msg)
    if not all(math.isfinite(x) for x in out):
        msg = f"{source}: {key}: expected finite numbers, got {reprlib.repr(value)}"
        raise CalibrationError(msg)
    return out


def _image_size(doc: dict[str, Any], *, source: str) -> tuple[int, int]:
    if "dimension" in doc:
        w, h = _tuple_numbers(doc["dimension"], 2, source=source, key="dimension")
        where = "dimension"
    elif "subframe_rect" in doc:  # no dimension: the subframe, downsampled
        rect = _tuple_numbers(doc["subframe_rect"], 4, source=source, key="subframe_rect")
        scale = _scale(doc, source=source)
        w, h = rect[2] / scale, rect[3] / scale
        where = "subframe_rect"
    else:
        msg = f"{source}: missing key 'dimension' (the image size, '(W,H)')"
        raise CalibrationError(msg)
    if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
        msg = f"{source}: {where}: expected a positive integer image size, got {w} x {h}"
        raise CalibrationError(msg)
    return int(w), int(h)


def _scale(doc: dict[str, Any], *, source: str) -> int:
    value = doc.get("scale_factor", 1)
    if value is None:
        return 1
    (s,) = _tuple_numbers(value, 1, source=source, key="scale_factor")
    if not (s.is_integer() and s >= 1):
        msg = f"{source}: scale_factor: expected a positive integer, got {reprlib.repr(value)}"
        raise CalibrationError(msg)
    return int(s)


def _kind(doc: dict[str, Any], parts: list[str], *, source: str) -> str:
    given = doc.get("camera_model_type")
    if given is None:  # MSL's raw-image JSON gives the list alone
        for kind, n in _COUNTS.items():
            if len(parts) == n:
                return kind
        msg = f"{source}: {_KEY}: expected 4, 6 or 9 ';'-separated parts, got {len(parts)}"
        raise CalibrationError(msg)
    kind = str(given).upper()
    if kind not in _COUNTS:
        msg = (
            f"{source}: camera_model_type: unknown model type {reprlib.repr(given)} "
            "(known: CAHV, CAHVOR, CAHVORE)"
        )
        raise CalibrationError(msg)
    if len(parts) != _COUNTS[kind]:
        msg = (
            f"{source}: {_KEY}: a {kind} model has {_COUNTS[kind]} ';'-separated parts, "
            f"got {len(parts)}"
        )
        raise CalibrationError(msg)
    return kind


def _model(doc: dict[str, Any], *, source: str, frame: str | None) -> CameraModel:
    if _KEY not in doc:
        msg = f"{source}: missing key {_KEY!r}"
        raise CalibrationError(msg)
    value = doc[_KEY]
    if not isinstance(value, str):
        msg = f"{source}: {_KEY}: expected a string '(C);(A);...', got {reprlib.repr(value)}"
        raise CalibrationError(msg)
    parts = value.split(";")
    kind = _kind(doc, parts, source=source)
    vectors = {
        k: _tuple_numbers(p, 3, source=source, key=f"{_KEY} ({k})")
        for k, p in zip(kind, parts, strict=False)
    }
    mtype: int | None = None
    linearity: float | None = None
    if kind == "CAHVORE":
        (t,) = _tuple_numbers(parts[7], 1, source=source, key=f"{_KEY} (type)")
        if t not in (1.0, 2.0, 3.0):
            msg = f"{source}: {_KEY} (type): unknown CAHVORE type {parts[7]!r} (known: 1, 2, 3)"
            raise CalibrationError(msg)
        mtype = int(t)
        (param,) = _tuple_numbers(parts[8], 1, source=source, key=f"{_KEY} (param)")
        # The parameter is the linearity of type 3; types 1 and 2 imply 1 and 0.
        linearity = param if mtype == 3 else (1.0 if mtype == 1 else 0.0)
    width, height = _image_size(doc, source=source)

    def locate(head: str) -> str | None:
        if head == "image size":
            return "dimension"
        return _KEY

    return build_jpl_model(
        kind,
        vectors,
        width=width,
        height=height,
        frame=frame,
        model_type=mtype,
        linearity=linearity,
        source=source,
        locate=locate,
    )


def _frame(doc: dict[str, Any], frame: str | None, *, source: str) -> str | None:
    if _FRAME_KEY in doc:  # written by format_m2020_json, null for "no frame"
        given = doc[_FRAME_KEY]
        if given is not None and not isinstance(given, str):
            msg = (
                f"{source}: {_FRAME_KEY}: expected a frame name or null, got {reprlib.repr(given)}"
            )
            raise CalibrationError(msg)
        return given or None
    instrument = doc.get("instrument")
    if frame == ROVER_FRAME and isinstance(instrument, str) and instrument.startswith("HELI"):
        return None
    return frame


def parse_m2020_metadata(
    text: str, *, source: str, frame: str | None = ROVER_FRAME
) -> M2020Metadata:
    """Read the camera model and the published geometry of a Mars 2020 metadata JSON.

    Parameters
    ----------
    text : str
        The JSON text.
    source : str
        Name of the file, for error messages.
    frame : str or None
        Frame to give the model (see the module docstring); a
        ``reference_coord_system_name`` key in the file takes precedence.

    Raises
    ------
    CalibrationError
        Naming the file and the key for invalid JSON, a missing or malformed key, an
        unknown model type or a degenerate model.
    """
    doc = _load(text, source=source)
    model = _model(doc, source=source, frame=_frame(doc, frame, source=source))
    rect = None
    if doc.get("subframe_rect") is not None:
        r = _tuple_numbers(doc["subframe_rect"], 4, source=source, key="subframe_rect")
        rect = (r[0], r[1], r[2], r[3])

    def angle(key: str) -> float | None:
        if doc.get(key) is None:
            return None
        (deg,) = _tuple_numbers(doc[key], 1, source=source, key=key)
        return math.radians(deg)

    def vector(key: str) -> FloatArray | None:
        if doc.get(key) is None:
            return None
        v = np.array(_tuple_numbers(doc[key], 3, source=source, key=key))
        v.setflags(write=False)
        return v

    def text_of(key: str) -> str | None:
        v = doc.get(key)
        return None if v is None else str(v)

    sol = doc.get("sol")
    return M2020Metadata(
        model=model,
        image_size=model.image_size,
        subframe_rect=rect,
        scale_factor=_scale(doc, source=source),
        mast_az_rad=angle("mast_az"),
        mast_el_rad=angle("mast_el"),
        camera_vector=vector("camera_vector"),
        camera_position=vector("camera_position"),
        instrument=text_of("instrument"),
        image_id=text_of("imageid"),
        sol=sol if isinstance(sol, int) and not isinstance(sol, bool) else None,
    )


def parse_m2020_json(text: str, *, source: str) -> CameraModel:
    """The camera model of a Mars 2020 metadata JSON, for the delivered image.

    Examples
    --------
    >>> text = '''{"camera_model_type": "CAHV", "dimension": "(640,480)",
    ...   "camera_model_component_list": "(0,0,0);(0,0,1);(500,0,319.5);(0,500,239.5)"}'''
    >>> cam = parse_m2020_json(text, source="x-metadata.json")
    >>> cam.kind, cam.image_size, cam.frame
    ('CAHV', (640, 480), 'ROVER_NAV_FRAME')
    """
    return parse_m2020_metadata(text, source=source).model


def full_frame_model(meta: M2020Metadata, *, sensor_size: tuple[int, int]) -> CameraModel:
    """The same camera in full-sensor pixels (undoing ``subframe_rect`` and ``scale_factor``).

    A delivered pixel ``(u, v)`` covers full-frame pixels ``x0 - 1 + s u ... + s - 1`` (``s``
    the scale, ``x0`` the 1-based first sample), so its centre is at ``s u + x0 - 1 + (s -
    1) / 2``; for the CAHV family this is ``H_full = s H + (x0 - 1 + (s - 1) / 2) A``, and
    likewise for V. O, R, E do not depend on the pixel grid.

    Parameters
    ----------
    meta : M2020Metadata
    sensor_size : (int, int)
        Full frame (width, height), e.g. ``(5120, 3840)`` for the Mars 2020 Navcams.

    Raises
    ------
    CalibrationError
        If the metadata has no ``subframe_rect``.
    """
    if meta.subframe_rect is None:
        msg = "full_frame_model: the metadata has no subframe_rect"
        raise CalibrationError(msg)
    s = float(meta.scale_factor)
    du = meta.subframe_rect[0] - 1.0 + (s - 1.0) / 2.0
    dv = meta.subframe_rect[1] - 1.0 + (s - 1.0) / 2.0
    model = meta.model
    kind = jpl_kind(model)
    assert kind is not None
    vec = dict(jpl_vectors(model))
    a = vec["A"]
    vec["H"] = s * vec["H"] + du * a
    vec["V"] = s * vec["V"] + dv * a
    return build_jpl_model(
        kind,
        {k: list(v) for k, v in vec.items()},
        width=sensor_size[0],
        height=sensor_size[1],
        frame=model.frame,
        model_type=getattr(model, "model_type", None),
        linearity=getattr(model, "linearity", None),
        source="full_frame_model",
    )


def format_m2020_json(model: CameraModel) -> str:
    """A Mars 2020-style metadata JSON holding ``model`` (CAHV, CAHVOR or CAHVORE).

    Only the camera keys are written: ``camera_model_type``,
    ``camera_model_component_list`` (numbers with ``repr``, so they read back exactly),
    ``dimension``, ``subframe_rect`` / ``scale_factor`` for a full, undownsampled image,
    and ``reference_coord_system_name`` (the model's frame, null for none).

    Raises
    ------
    CalibrationError
        For a model these files cannot hold (a pinhole with distortion, ...).
    """
    kind = jpl_kind(model)
    if kind is None:
        model = pinhole_as_cahv(model, target="Mars 2020 metadata JSON")
        kind = "CAHV"
    vec = jpl_vectors(model)
    parts = ["(" + ",".join(fmt_float(x) for x in vec[k]) + ")" for k in kind]
    if kind == "CAHVORE":
        parts.append(str(int(model.model_type)))  # type: ignore[attr-defined]
        parts.append(fmt_float(model.linearity))  # type: ignore[attr-defined]
    doc: dict[str, Any] = {
        "camera_model_type": kind,
        _KEY: ";".join(parts),
        "dimension": f"({model.width},{model.height})",
        "subframe_rect": [1.0, 1.0, float(model.width), float(model.height)],
        "scale_factor": 1,
    }
    doc[_FRAME_KEY] = None if model.frame is None else str(model.frame)
    return json.dumps(doc, indent=2) + "\n"
