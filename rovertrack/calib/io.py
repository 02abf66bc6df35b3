"""Read and write camera-model files: the one reader that picks the format by content.

:func:`read_camera_model` reads only what it needs (a binary product's label: an attached
PDS3 label up to its ``END`` line, a VICAR label of ``LBLSIZE`` bytes plus its end-of-file
label when ``EOL = 1``), asks every known format whether the text looks like it, and
parses it with the one that does; the file's extension only breaks ties.
:func:`write_camera_model` picks the format by extension (or ``format=``), refuses models
the format cannot hold (saying why), and writes atomically: a temporary file in the same
folder, then :func:`os.replace`.

=============  ======================================  =======================  ========
format         what                                    extensions               writes
=============  ======================================  =======================  ========
cahv           JPL cmod / mrcal CAHV text              .cahv                    CAHV
cahvor         ... CAHVOR text                         .cahvor                  CAHV(OR)
cahvore        ... CAHVORE text                        .cahvore                 CAHVORE
pds3           PDS3 label (attached or detached)       .lbl, .img               JPL
vicar          VICAR label                             .vic                     no
m2020_json     Mars 2020 raw-image metadata JSON       .json                    JPL
opencv_yaml    OpenCV FileStorage YAML                 .yaml, .yml              pinhole, fisheye
ros_yaml       ROS camera_info YAML                    .yaml, .yml              pinhole, fisheye
=============  ======================================  =======================  ========

"JPL" is CAHV, CAHVOR and CAHVORE; a distortion-free pinhole is written to the JPL
formats as its CAHV equivalent, and a CAHV to the YAML formats as its pinhole equivalent.
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from rovertrack.calib.base import CameraModel
from rovertrack.calib.formats import jpl_kind
from rovertrack.calib.formats.pds3 import looks_like_pds3, parse_vicar_label
from rovertrack.errors import CalibrationError, OutputError
from rovertrack.fileio import atomic_write_text, open_input

__all__ = ["FORMATS", "detect_format", "read_camera_model", "write_camera_model"]

_PROBE = 64 * 1024
_MAX_BYTES = 64 * 2**20  # no camera-model text or label is anywhere near this
_END_LINE = re.compile(r"(?m)^[ \t]*END[ \t]*\r?$")


@dataclass(frozen=True)
class _Format:
    name: str
    what: str
    extensions: tuple[str, ...]
    module: str
    looks_like: str
    parse: str
    format: str | None
    holds: tuple[str, ...]  # model kinds it writes


_PKG = "rovertrack.calib.formats"
_JPL = ("CAHV", "CAHVOR", "CAHVORE")
_ALL = (
    _Format("cahv", "CAHV text (JPL cmod / mrcal)", (".cahv",), f"{_PKG}.cmod",
            "looks_like_cmod", "parse_cmod", "format_cmod", ("CAHV",)),
    _Format("cahvor", "CAHVOR text (JPL cmod / mrcal)", (".cahvor",), f"{_PKG}.cmod",
            "looks_like_cmod", "parse_cmod", "format_cmod", ("CAHV", "CAHVOR")),
    _Format("cahvore", "CAHVORE text (JPL cmod)", (".cahvore",), f"{_PKG}.cmod",
            "looks_like_cmod", "parse_cmod", "format_cmod", ("CAHVORE",)),
    _Format("pds3", "PDS3 label", (".lbl", ".img"), f"{_PKG}.pds3",
            "looks_like_pds3", "parse_pds3", "format_pds3_label", _JPL),
    _Format("vicar", "VICAR label", (".vic",), f"{_PKG}.pds3",
            "looks_like_vicar", "parse_vicar", None, ()),
    _Format("m2020_json", "Mars 2020 raw-image metadata JSON", (".json",),
            f"{_PKG}.m2020_json", "looks_like_m2020_json", "parse_m2020_json",
            "format_m2020_json", _JPL),
    _Format("opencv_yaml", "OpenCV FileStorage YAML", (".yaml", ".yml"),
            f"{_PKG}.opencv_yaml", "looks_like_opencv_yaml", "parse_opencv_yaml",
            "format_opencv_yaml", ("PINHOLE", "FISHEYE")),
    _Format("ros_yaml", "ROS camera_info YAML", (".yaml", ".yml"), f"{_PKG}.ros_yaml",
            "looks_like_ros_camera_info", "parse_ros_camera_info",
            "format_ros_camera_info", ("PINHOLE", "FISHEYE")),
)  # fmt: skip

#: The formats by name.
FORMATS: dict[str, _Format] = {f.name: f for f in _ALL}


def _function(fmt: _Format, attr: str) -> Callable[..., Any] | None:
    """A format module's function, or None when the module is not available."""
    try:
        module = importlib.import_module(fmt.module)
    except ModuleNotFoundError as err:
        if err.name != fmt.module:
            raise
        return None
    fn: Callable[..., Any] = getattr(module, attr)
    return fn


def _known() -> str:
    return ", ".join(f"{f.name} ({f.what})" for f in _ALL)


# ------------------------------------------------------------------------ reading
def _read_vicar(f: BinaryIO, head: bytes, path: Path) -> str:
    m = re.match(rb"LBLSIZE\s*=\s*([0-9]{1,12})", head)
    assert m is not None
    size = int(m.group(1))
    if not 0 < size <= _MAX_BYTES:
        msg = f"{path}: byte 0: LBLSIZE = {size} is not a label size"
        raise CalibrationError(msg)
    f.seek(0)
    data = f.read(size)
    if len(data) < size:
        msg = f"{path}: truncated VICAR label: LBLSIZE = {size}, the file has {len(data)} bytes"
        raise CalibrationError(msg)
    text = data.decode("latin-1")
    label = parse_vicar_label(text, source=str(path))
    if label.get("EOL") != 1:
        return text
    # An end-of-file label follows the binary header and the image records.
    sizes = {k: label.get(k) for k in ("RECSIZE", "NLB", "N2", "N3")}
    if not all(isinstance(v, int) and v >= 0 for v in sizes.values()):
        msg = f"{path}: EOL = 1 but RECSIZE, NLB, N2, N3 do not locate the end-of-file label"
        raise CalibrationError(msg)
    offset = size + sizes["RECSIZE"] * (sizes["NLB"] + sizes["N2"] * sizes["N3"])
    f.seek(offset)
    eol_head = f.read(_PROBE)
    m = re.match(rb"LBLSIZE\s*=\s*([0-9]{1,12})", eol_head)
    if m is None:
        msg = f"{path}: EOL = 1 but there is no end-of-file label at byte {offset}"
        raise CalibrationError(msg)
    f.seek(offset)
    eol = f.read(min(int(m.group(1)), _MAX_BYTES)).decode("latin-1")
    return text + " " + eol


def _read_pds3(f: BinaryIO, head: bytes) -> str:
    """Bytes up to the ``END`` line (or all, for the parser to report a missing END)."""
    buf = head
    eof = len(head) < _PROBE
    while True:
        text = buf.decode("latin-1")
        for m in _END_LINE.finditer(text):
            if m.end() < len(text) or eof:  # not a line cut by the chunk's end
                return text[: m.end()]
        if eof or len(buf) > _MAX_BYTES:
            return text
        more = f.read(_PROBE)
        eof = len(more) < _PROBE
        buf += more


def _read_text(path: Path) -> str:
    with open_input(path) as f:  # a FIFO or a device is refused, not waited on
        head = f.read(_PROBE)
        if not head.strip(b" \t\r\n\x00"):
            msg = f"{path}: empty file"
            raise CalibrationError(msg)
        if re.match(rb"LBLSIZE\s*=\s*[0-9]", head):
            return _read_vicar(f, head, path)
        if looks_like_pds3(head.decode("latin-1")):
            return _read_pds3(f, head)
        data = head + f.read(_MAX_BYTES)
    if len(data) > _MAX_BYTES:
        msg = f"{path}: {len(data)} bytes: too big for a camera-model file"
        raise CalibrationError(msg)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def detect_format(text: str, path: str | os.PathLike[str] = "") -> str | None:
    """The name of the format ``text`` looks like, or None.

    Several formats can claim a text (two YAML flavours, ``.cahv`` / ``.cahvor`` /
    ``.cahvore`` share one parser); the extension of ``path`` then decides, else the
    order of :data:`FORMATS`.
    """
    suffix = Path(path).suffix.lower()
    hits: list[_Format] = []
    for fmt in _ALL:
        looks = _function(fmt, fmt.looks_like)
        if looks is not None and looks(text):
            hits.append(fmt)
    if not hits:
        return None
    for fmt in hits:
        if suffix in fmt.extensions:
            return fmt.name
    if hits[0].module.endswith(".cmod"):  # one parser for three names: name it by content
        if re.search(r"(?m)^[ \t]*Model[ \t]*=[ \t]*CAHVORE", text):
            return "cahvore"
        if re.search(r"(?m)^[ \t]*(?:O|R)[ \t]*=", text):
            return "cahvor"
    return hits[0].name


def read_camera_model(path: str | os.PathLike[str]) -> CameraModel:
    """Read a camera model from any file format rovertrack knows, chosen by content.

    Parameters
    ----------
    path : str or path-like
        A ``.cahv`` / ``.cahvor`` / ``.cahvore`` text, a PDS3 ``.LBL`` or ``.IMG``, a VICAR
        ``.VIC``, a Mars 2020 ``-metadata.json``, an OpenCV or ROS YAML file.

    Returns
    -------
    CameraModel

    Raises
    ------
    CalibrationError
        If the file cannot be read, is empty, matches no known format (the message lists
        them), or its format's parser rejects it (naming the file and the key or line).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = pathlib.Path(tmp) / "cam.txt"
    ...     _ = path.write_text("Model = CAHV = perspective, linear\\nDimensions = 64 48\\n"
    ...                         "C = 0 0 0\\nA = 0 0 1\\nH = 50 0 31.5\\nV = 0 50 23.5\\n")
    ...     read_camera_model(path)
    <CAHV 64x48 frame=None>
    """
    p = Path(path)
    try:
        text = _read_text(p)
    except OSError as err:
        msg = f"{p}: cannot read the file ({err.strerror or err})"
        raise CalibrationError(msg) from err
    name = detect_format(text, p)
    if name is not None:
        fmt = FORMATS[name]
        parse = _function(fmt, fmt.parse)
        assert parse is not None
        model: CameraModel = parse(text, source=str(p))
        return model
    msg = f"{p}: not a camera-model file rovertrack knows (known formats: {_known()})"
    by_ext = [f for f in _ALL if p.suffix.lower() in f.extensions]
    parse = _function(by_ext[0], by_ext[0].parse) if len(by_ext) == 1 else None
    if parse is None:
        raise CalibrationError(msg)
    try:  # the content matches nothing: the extension's parser may say what is wrong
        model = parse(text, source=str(p))
    except CalibrationError as err:
        msg = f"{msg}; read as {by_ext[0].what}: {err}"
        raise CalibrationError(msg) from err
    return model


# ------------------------------------------------------------------------ writing
def _kind(model: CameraModel) -> str:
    return jpl_kind(model) or str(getattr(type(model), "kind", type(model).__name__))


def _refusal(fmt: _Format, model: CameraModel) -> str | None:
    """Why ``fmt`` cannot hold ``model`` (None when it can)."""
    kind = _kind(model)
    if kind in fmt.holds:
        return None
    if kind == "PINHOLE" and "CAHV" in fmt.holds:
        return None  # written as its CAHV equivalent if it has no distortion (checked then)
    if kind == "CAHV" and "PINHOLE" in fmt.holds:
        return None  # written as its pinhole equivalent
    if fmt.format is None:
        return f"{fmt.what} is not written by rovertrack (write a detached .LBL instead)"
    reasons = {
        "cahv": "a .cahv file holds only linear CAHV models",
        "cahvor": "a .cahvor file holds only CAHV and CAHVOR models",
        "cahvore": "a .cahvore file holds only CAHVORE models",
    }
    why = reasons.get(fmt.name, f"{fmt.what} holds only {', '.join(fmt.holds)} models")
    has = {
        "CAHVOR": "a CAHVOR model has radial distortion (O, R): write a .cahvor file",
        "CAHVORE": "a CAHVORE model has a pupil term (E) and a type: write a .cahvore file",
        "CAHV": "a CAHV model is linear: write a .cahv file",
    }
    if fmt.name in reasons and kind in has:
        return f"{why}; {has[kind]}"
    if "PINHOLE" in fmt.holds and kind in _JPL:
        return f"{why}; a {kind} model's distortion has no OpenCV equivalent"
    return f"{why}, not a {kind} model"


def _pinhole_of(model: CameraModel) -> CameraModel:
    from rovertrack.calib.pinhole import PinholeModel

    K, T = model.intrinsics()  # type: ignore[attr-defined]
    return PinholeModel(
        float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), skew=float(K[0, 1]),
        width=model.width, height=model.height, T_frame_from_cam=T, frame=model.frame,
    )  # fmt: skip


def _format_for(path: Path, format: str | None) -> _Format:
    if format is not None:
        if format not in FORMATS:
            msg = f"{path}: unknown format {format!r} (known formats: {_known()})"
            raise CalibrationError(msg)
        return FORMATS[format]
    suffix = path.suffix.lower()
    matches = [f for f in _ALL if suffix in f.extensions]
    if suffix in (".img", ".vic"):
        msg = (
            f"{path}: {suffix} products hold image data and are not written by rovertrack; "
            "write the camera model to a detached .LBL label"
        )
        raise CalibrationError(msg)
    if len(matches) != 1:
        names = " or ".join(repr(f.name) for f in matches)
        why = f"is ambiguous (format={names})" if matches else "names no format"
        msg = f"{path}: the extension {suffix or '(none)'!r} {why}; pass format= ({_known()})"
        raise CalibrationError(msg)
    return matches[0]


def write_camera_model(
    model: CameraModel, path: str | os.PathLike[str], *, format: str | None = None
) -> Path:
    """Write ``model`` to ``path`` in the format its extension (or ``format``) names.

    Parameters
    ----------
    model : CameraModel
    path : str or path-like
        Target file; its folder must exist.
    format : str, optional
        One of :data:`FORMATS` (needed for ``.yaml`` / ``.yml``, which two formats use).

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    CalibrationError
        If the format is unknown or ambiguous, cannot hold the model (e.g. a CAHVOR into a
        ``.cahv``, a CAHVORE into a ``.cahvor``, a distorted pinhole into a JPL format; the
        message says why), or the file cannot be written.
    """
    p = Path(path)
    fmt = _format_for(p, format)
    why = _refusal(fmt, model)
    if why is not None:
        msg = f"{p}: {why}"
        raise CalibrationError(msg)
    if "PINHOLE" in fmt.holds and _kind(model) == "CAHV":
        model = _pinhole_of(model)
    assert fmt.format is not None
    formatter = _function(fmt, fmt.format)
    if formatter is None:
        msg = f"{p}: the {fmt.name} writer ({fmt.module}) is not installed"
        raise CalibrationError(msg)
    try:
        text: str = formatter(model)
    except CalibrationError as err:
        msg = f"{p}: {err}"
        raise CalibrationError(msg) from err
    try:
        atomic_write_text(p, text)
    except OutputError as err:  # "<p>: cannot write the file (<reason>)"
        raise CalibrationError(str(err)) from err
    return p
