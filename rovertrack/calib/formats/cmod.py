"""JPL cmod / mrcal camera-model text files: ``.cahv``, ``.cahvor``, ``.cahvore``.

The layout is the one JPL's cmod library (``cmod_cahv_write``, ``cmod_cahvor_write2``,
``cmod_cahvore_write``) and mrcal (``mrcal/cahvor.py``) write::

    # comment
    Model = CAHVOR = perspective, distortion
    Dimensions = 1024 1024
    C = x y z                   (metres)
    A = ...                     (unit axis)
    H = ...    V = ...          (pixels)
    O = ...    R = r0 r1 r2     (CAHVOR, CAHVORE)
    E = e0 e1 e2                (CAHVORE)
    S =                         (covariance: n x n numbers on the following lines)
    Hs    = ...  Hc    = ...  Vs    = ...  Vc    = ...  Theta = t (deg)
    S internal =                (5 x 5 numbers)

``Model`` is ``CAHV = perspective, linear``, ``CAHVOR = perspective, distortion``,
``CAHVORE1 = perspective, distortion, pupil`` (linearity 1), ``CAHVORE2 = fish-eye``
(linearity 0) or ``CAHVORE3,<linearity> = general``. A file without ``Model`` is CAHVOR
when it has O and R, else CAHV. ``S``, ``S internal``, ``Hs``, ``Hc``, ``Vs``, ``Vc`` and
``Theta`` are derived or statistical values: they are checked to be numbers and otherwise
ignored on reading. mrcal's extra keys are understood: ``LENSMODEL_OPENCV4/5/8/12`` (or
``DISTORTION_OPENCV*``) next to a CAHV model make a distorted
:class:`~rovertrack.calib.pinhole.PinholeModel`; ``VALID_INTRINSICS_REGION`` is ignored.
Other unknown keys are ignored too.

The writer follows cmod's key order (so cmod's sequential scanners read it), writes every
number with ``repr`` (exact round trips), zero covariance blocks (cmod's convention for "no
covariance"), and one extension, ``Frame = <name>`` as the last line, which keeps
``model.frame`` (cmod and mrcal ignore the key). Note that mrcal reads CAHVORE only as
``CAHVORE3,<linearity>``; models of types 1 and 2 are written as JPL writes them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from rovertrack.calib.base import CameraModel
from rovertrack.calib.formats import (
    build_jpl_model,
    construct,
    fmt_float,
    jpl_kind,
    jpl_vectors,
    pinhole_as_cahv,
)
from rovertrack.errors import CalibrationError

__all__ = ["format_cmod", "looks_like_cmod", "parse_cmod"]

_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_KEY_LINE = re.compile(r"^\s*([A-Za-z_]\w*(?:[ \t]+[A-Za-z_]\w*)?)\s*=\s*(.*?)\s*$")
_MODEL = re.compile(
    r"^(?P<name>[A-Za-z]+)(?P<type>[0-9]{1,4})?(?:\s*,\s*(?P<param>\S+?))?\s*(?:=.*)?$",
    re.DOTALL,
)
_OPENCV_KEY = re.compile(r"^(?:LENSMODEL|DISTORTION)_OPENCV(\d+)$")
_OPENCV_SIZES = (4, 5, 8, 12)
# Covariance blocks and their sizes: S is 12, 18 or 21 square (CAHV, CAHVOR, CAHVORE).
_BLOCK_SIZES = {"S": (12, 18, 21), "S internal": (5,)}
_BLOCK_KEYS = tuple(_BLOCK_SIZES)
# The vectors each kind needs (the kind's name spells them).
_VECTORS = {"CAHV": "CAHV", "CAHVOR": "CAHVOR", "CAHVORE": "CAHVORE"}
_CAHVORE_NAMES = {1: "perspective, distortion, pupil", 2: "fish-eye", 3: "general"}
_IMPLIED_LINEARITY = {1: 1.0, 2: 0.0}


@dataclass
class _Value:
    text: str
    line: int
    block: list[str]  # numbers of the lines that follow (S, S internal)


def looks_like_cmod(text: str) -> bool:
    """True when ``text`` looks like a cmod / mrcal ``.cahv``-family file.

    >>> looks_like_cmod("Model = CAHV = perspective, linear\\nC = 0 0 0\\n")
    True
    >>> looks_like_cmod("%YAML:1.0\\ncamera_matrix: !!opencv-matrix\\n")
    False
    """
    head = text[:200_000]
    keys = set(re.findall(r"(?m)^[ \t]*([A-Za-z]\w*)[ \t]*=", head))
    if {"C", "A", "H", "V"} <= keys:
        return True
    return re.search(r"(?m)^[ \t]*Model[ \t]*=[ \t]*CAHV", head) is not None


def _shown(text: str) -> str:
    """``repr`` of a value for a message, cut to a readable length."""
    return repr(text if len(text) <= 60 else text[:57] + "...")


def _where(key: str, value: _Value) -> str:
    return f"line {value.line} ({key})"


def _numbers(source: str, key: str, value: _Value, count: int | None) -> list[float]:
    tokens = value.text.split()
    bad = [t for t in tokens if not _NUMBER.fullmatch(t)]
    if bad:
        msg = f"{source}: {_where(key, value)}: expected numbers, got {_shown(bad[0])}"
        raise CalibrationError(msg)
    if count is not None and len(tokens) != count:
        msg = f"{source}: {_where(key, value)}: expected {count} numbers, got {len(tokens)}"
        raise CalibrationError(msg)
    numbers = [float(t) for t in tokens]
    if not all(math.isfinite(x) for x in numbers):
        msg = f"{source}: {_where(key, value)}: expected finite numbers, got {_shown(value.text)}"
        raise CalibrationError(msg)
    return numbers


def _scan(text: str, *, source: str) -> dict[str, _Value]:
    """Split the file into ``key -> value`` (with line numbers), checking the syntax."""
    values: dict[str, _Value] = {}
    block: _Value | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _KEY_LINE.match(line)
        if m is None:
            tokens = line.split()
            if block is not None and all(_NUMBER.fullmatch(t) for t in tokens):
                block.block.extend(tokens)
                continue
            msg = f"{source}: line {number}: expected 'key = value', got {line[:60]!r}"
            raise CalibrationError(msg)
        key = " ".join(m.group(1).split())
        if key in values:
            first = values[key].line
            msg = f"{source}: line {number} ({key}): given twice (first on line {first})"
            raise CalibrationError(msg)
        values[key] = _Value(m.group(2), number, [])
        block = values[key] if key in _BLOCK_KEYS else None
    if not values:
        msg = f"{source}: no 'key = value' lines (empty file?)"
        raise CalibrationError(msg)
    return values


def _check_blocks(values: dict[str, _Value], *, source: str) -> None:
    for key in _BLOCK_KEYS:
        if key not in values:
            continue
        value = values[key]
        tokens = value.text.split() + value.block
        joined = _Value(" ".join(tokens), value.line, [])
        n = len(_numbers(source, key, joined, None))
        sizes = _BLOCK_SIZES[key]
        if n not in [k * k for k in sizes]:
            shapes = " or ".join(f"{k}x{k}" for k in sizes)
            msg = f"{source}: {_where(key, value)}: expected {shapes} numbers, got {n}"
            raise CalibrationError(msg)
    for key in ("Hs", "Hc", "Vs", "Vc"):
        if key in values:
            _numbers(source, key, values[key], 1)
    if "Theta" in values:  # "Theta = -1.570796 (-90.000000 deg)": the first number counts
        theta = values["Theta"]
        _numbers(source, "Theta", _Value(theta.text.split("(")[0], theta.line, []), 1)


def _model_kind(values: dict[str, _Value], *, source: str) -> tuple[str, int | None, float | None]:
    """``(kind, cahvore type, linearity)`` from the Model line (or the keys present)."""
    if "Model" not in values:
        if "E" in values:
            msg = (
                f"{source}: {_where('E', values['E'])}: an E vector but no 'Model' line "
                "to say which CAHVORE type (CAHVORE1, CAHVORE2 or CAHVORE3,<linearity>)"
            )
            raise CalibrationError(msg)
        return ("CAHVOR" if "O" in values or "R" in values else "CAHV"), None, None
    value = values["Model"]
    where = _where("Model", value)
    known = "known: CAHV, CAHVOR, CAHVORE1, CAHVORE2, CAHVORE3,<linearity>"
    m = _MODEL.match(value.text)
    if m is None or m.group("name").upper() not in _VECTORS:
        msg = f"{source}: {where}: unknown model type {_shown(value.text)} ({known})"
        raise CalibrationError(msg)
    name = m.group("name").upper()
    if name != "CAHVORE":
        if m.group("type") or m.group("param"):
            msg = f"{source}: {where}: unknown model type {_shown(value.text)} ({known})"
            raise CalibrationError(msg)
        return name, None, None
    if m.group("type") is None:
        msg = f"{source}: {where}: CAHVORE needs a type ({known})"
        raise CalibrationError(msg)
    mtype = int(m.group("type"))
    if mtype not in _CAHVORE_NAMES:
        msg = f"{source}: {where}: unknown CAHVORE type {mtype} ({known})"
        raise CalibrationError(msg)
    param = m.group("param")
    linearity: float | None = None
    if param is not None:
        if not _NUMBER.fullmatch(param) or not math.isfinite(float(param)):
            msg = f"{source}: {where}: expected a number for the linearity, got {_shown(param)}"
            raise CalibrationError(msg)
        linearity = float(param)
    if mtype == 3 and linearity is None:
        msg = f"{source}: {where}: CAHVORE3 needs its linearity (CAHVORE3,<linearity>)"
        raise CalibrationError(msg)
    if mtype in _IMPLIED_LINEARITY:
        implied = _IMPLIED_LINEARITY[mtype]
        if linearity is not None and linearity != implied:
            msg = (
                f"{source}: {where}: CAHVORE{mtype} has linearity {implied!r}, "
                f"the file says {linearity!r}"
            )
            raise CalibrationError(msg)
        linearity = implied
    return "CAHVORE", mtype, linearity


def _dimensions(values: dict[str, _Value], *, source: str) -> tuple[int, int]:
    if "Dimensions" not in values:
        msg = f"{source}: missing key 'Dimensions' (the image size, 'Dimensions = W H')"
        raise CalibrationError(msg)
    value = values["Dimensions"]
    w, h = _numbers(source, "Dimensions", value, 2)
    if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
        msg = (
            f"{source}: {_where('Dimensions', value)}: expected two positive integers, "
            f"got {_shown(value.text)}"
        )
        raise CalibrationError(msg)
    return int(w), int(h)


def parse_cmod(text: str, *, source: str) -> CameraModel:
    """Read a ``.cahv`` / ``.cahvor`` / ``.cahvore`` text.

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Name of the file, for error messages.

    Returns
    -------
    CameraModel
        A :class:`~rovertrack.calib.cahv.CAHV`, ``CAHVOR`` or ``CAHVORE`` (or a
        ``PinholeModel`` for mrcal's CAHV + ``LENSMODEL_OPENCV*`` files), with the file's
        vectors unchanged.

    Raises
    ------
    CalibrationError
        Naming the file and the line, e.g. ``"m.cahvor: line 5 (H): expected 3 numbers,
        got 2"``.

    Examples
    --------
    >>> text = '''Model = CAHV = perspective, linear
    ... Dimensions = 640 480
    ... C = 0 0 0
    ... A = 0 0 1
    ... H = 500 0 319.5
    ... V = 0 500 239.5
    ... '''
    >>> cam = parse_cmod(text, source="m.cahv")
    >>> cam.kind, cam.image_size, cam.hc
    ('CAHV', (640, 480), 319.5)
    """
    values = _scan(text, source=source)
    kind, mtype, linearity = _model_kind(values, source=source)
    for key in "ORE":
        if key in values and key not in _VECTORS[kind]:
            msg = f"{source}: {_where(key, values[key])}: a {kind} model has no {key} vector"
            raise CalibrationError(msg)
    # Errors in the order of the file: the values given first, then what is missing.
    given = sorted((v.line, k) for k, v in values.items() if k in _VECTORS[kind])
    vectors = {k: _numbers(source, k, values[k], 3) for _, k in given}
    _check_blocks(values, source=source)
    for key in _VECTORS[kind]:
        if key not in values:
            need = ", ".join(_VECTORS[kind])
            msg = f"{source}: missing key {key!r} ({kind} models need {need})"
            raise CalibrationError(msg)
    width, height = _dimensions(values, source=source)
    frame = values["Frame"].text if "Frame" in values and values["Frame"].text else None

    def locate(head: str) -> str | None:
        if head in values:
            return f"line {values[head].line}"
        if head == "image size":
            return f"line {values['Dimensions'].line}"
        return None

    opencv = [k for k in values if _OPENCV_KEY.match(k)]
    if opencv:
        return _opencv_pinhole(values, opencv, vectors, kind, width, height, frame, source)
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


def _opencv_pinhole(
    values: dict[str, _Value],
    keys: list[str],
    vectors: dict[str, list[float]],
    kind: str,
    width: int,
    height: int,
    frame: str | None,
    source: str,
) -> CameraModel:
    """mrcal's way to store an OpenCV pinhole: CAHV plus ``LENSMODEL_OPENCV<n> = ...``."""
    key = keys[0]
    if len(keys) > 1 or kind != "CAHV":
        msg = (
            f"{source}: {_where(key, values[key])}: OpenCV distortion goes with one CAHV "
            f"model only (got {kind} with {', '.join(keys)})"
        )
        raise CalibrationError(msg)
    m = _OPENCV_KEY.match(key)
    assert m is not None
    n = int(m.group(1))
    if n not in _OPENCV_SIZES:
        msg = f"{source}: {_where(key, values[key])}: unknown lens model OPENCV{n}"
        raise CalibrationError(msg)
    distortion = _numbers(source, key, values[key], n)
    cahv = build_jpl_model("CAHV", vectors, width=width, height=height, frame=frame, source=source)
    K, T = cahv.intrinsics()  # type: ignore[attr-defined]
    args = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    kwargs = {
        "skew": float(K[0, 1]),
        "distortion": tuple(distortion),
        "width": width,
        "height": height,
        "T_frame_from_cam": T,
        "frame": frame,
    }
    return construct("PINHOLE", args, kwargs, source=source)


# ----------------------------------------------------------------------------- writing
def _vector_line(key: str, vec: np.ndarray) -> str:
    return f"{key} = " + " ".join(fmt_float(x) for x in vec)


def _zeros_block(key: str, n: int) -> list[str]:
    row = " " + " ".join(["0.0"] * n)
    return [f"{key} =", *([row] * n)]


def format_cmod(model: CameraModel, *, comment: str | None = None) -> str:
    """The ``.cahv`` / ``.cahvor`` / ``.cahvore`` text of a JPL model.

    A distortion-free pinhole model is written as its CAHV equivalent.

    Parameters
    ----------
    model : CameraModel
        A CAHV, CAHVOR or CAHVORE model.
    comment : str, optional
        One line written as the leading ``#`` comment.

    Raises
    ------
    CalibrationError
        For any other model (a pinhole with distortion, ...), saying why.
    """
    kind = jpl_kind(model)
    if kind is None:
        model = pinhole_as_cahv(model, target="cmod text file")
        kind = "CAHV"
    vec = jpl_vectors(model)
    note = " ".join((comment or f"{kind} camera model written by rovertrack").split())
    lines = [f"# {note.replace('=', '-')}", ""]
    if kind == "CAHV":
        lines.append("Model = CAHV = perspective, linear")
    elif kind == "CAHVOR":
        lines.append("Model = CAHVOR = perspective, distortion")
    else:
        mtype = int(model.model_type)  # type: ignore[attr-defined]
        linearity = float(model.linearity)  # type: ignore[attr-defined]
        if mtype == 3:
            lines.append(f"Model = CAHVORE3,{fmt_float(linearity)} = general")
        else:
            lines.append(f"Model = CAHVORE{mtype} = {_CAHVORE_NAMES[mtype]}")
    lines += ["", f"Dimensions = {model.width} {model.height}", ""]
    lines += [_vector_line(k, v) for k, v in vec.items()]
    lines += ["", *_zeros_block("S", {"CAHV": 12, "CAHVOR": 18, "CAHVORE": 21}[kind]), ""]
    a = vec["A"] / np.linalg.norm(vec["A"])
    hc, vc = float(a @ vec["H"]), float(a @ vec["V"])
    hp, vp = vec["H"] - hc * a, vec["V"] - vc * a
    hs, vs = float(np.linalg.norm(hp)), float(np.linalg.norm(vp))
    # cmod's Theta: the angle from H' to V', -pi/2 for a right-handed, unskewed camera.
    theta = math.atan2(-float(a @ np.cross(hp, vp)), float(hp @ vp))
    lines += [f"Hs    = {fmt_float(hs)}", f"Hc    = {fmt_float(hc)}"]
    lines += [f"Vs    = {fmt_float(vs)}", f"Vc    = {fmt_float(vc)}"]
    lines.append(f"Theta = {fmt_float(theta)} ({fmt_float(math.degrees(theta))} deg)")
    lines += ["", *_zeros_block("S internal", 5), ""]
    if model.frame:
        frame = " ".join(str(model.frame).split())
        if "#" in frame or not frame:
            msg = f"cmod text file: frame name {model.frame!r} cannot be written"
            raise CalibrationError(msg)
        lines.append(f"Frame = {frame}")
    return "\n".join(lines) + "\n"
