"""PDS3 ODL labels and VICAR labels, and the JPL camera model they carry.

Two label syntaxes, one tree (:class:`Label`) with the line (PDS3) or byte offset (VICAR)
of every value, so that errors say where the problem is:

* PDS3 / ODL (``.LBL`` detached labels, ``.IMG`` products with an attached label, which
  ends at the ``END`` line): ``KEY = value`` statements, ``GROUP`` / ``OBJECT`` blocks,
  quoted strings over several lines, sequences ``(a, b, c)`` over several lines, units
  ``300 <s>``, ``/* comments */``, pointers ``^IMAGE = 25``. Our own small parser, not a
  general PVL library: it reads what rover products contain and names the line of any
  error.
* VICAR (``.VIC``, and the VICAR header embedded in many ``.IMG``): ``KEY=value`` pairs
  after ``LBLSIZE=``; ``PROPERTY='NAME'`` starts a property section (a child
  :class:`Label` of kind ``"PROPERTY"``), ``TASK='NAME'`` a history section.

The camera model is read from ``GROUP = GEOMETRIC_CAMERA_MODEL`` (or
``GEOMETRIC_CAMERA_MODEL_PARMS``, or the VICAR property of that name): ``MODEL_TYPE`` (CAHV,
CAHVOR, CAHVORE), ``MODEL_COMPONENT_1..6`` = C, A, H, V, O, R, and for CAHVORE ``_7`` = E,
``_8`` = model type, ``_9`` = linearity (used for type 3 only; types 1 and 2 imply 1 and 0).
When ``MODEL_COMPONENT_ID`` is present (``("C","A","H","V","O","R","E","T","P")``) the
components are looked up by their ids rather than assumed in that order.
``REFERENCE_COORD_SYSTEM_NAME`` becomes ``model.frame``; the image size comes from the
``IMAGE`` object (``LINE_SAMPLES`` x ``LINES``) or VICAR's ``NS`` x ``NL``.

:func:`coordinate_system` and :func:`articulation_state` expose the rover pose
(``ROVER_COORDINATE_SYSTEM``, quaternion w first) and the mast angles
(``RSM_ARTICULATION_STATE``) for the PDS importer; they are not part of the camera model.
"""

from __future__ import annotations

import bisect
import math
import re
import reprlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.formats import build_jpl_model, fmt_float, jpl_kind, jpl_vectors
from rovertrack.calib.formats import pinhole_as_cahv as _pinhole_as_cahv
from rovertrack.errors import CalibrationError

__all__ = [
    "ArticulationState",
    "CoordinateSystemState",
    "Label",
    "LabelEntry",
    "articulation_state",
    "camera_model_from_label",
    "coordinate_system",
    "format_pds3_label",
    "image_size_from_label",
    "looks_like_pds3",
    "looks_like_vicar",
    "parse_pds3",
    "parse_pds3_label",
    "parse_vicar",
    "parse_vicar_label",
    "unit_of",
]

MODEL_GROUPS = ("GEOMETRIC_CAMERA_MODEL", "GEOMETRIC_CAMERA_MODEL_PARMS")

_INT = re.compile(r"[-+]?[0-9]{1,30}")
_REAL = re.compile(r"[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)(?:[eE][-+]?[0-9]+)?")
_RADIX = re.compile(r"([0-9]{1,2})#([-+]?[0-9A-Fa-f]{1,64})#")
_ODL_KEY = re.compile(r"\^?[A-Za-z][A-Za-z0-9_:]*")
_VICAR_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_BARE_ODL = re.compile(r"[^\s\x00,(){}<>\"']+")
_BARE_VICAR = re.compile(r"[^\s\x00,()']+")
_BLOCK_OPEN = {"GROUP": "GROUP", "BEGIN_GROUP": "GROUP", "OBJECT": "OBJECT"}
_BLOCK_OPEN["BEGIN_OBJECT"] = "OBJECT"
_BLOCK_CLOSE = {"END_GROUP": "GROUP", "END_OBJECT": "OBJECT"}
_MAX_DEPTH = 32  # ODL sequences are 2-D at most; deeper nesting is garbage


# ------------------------------------------------------------------------ the tree
@dataclass(frozen=True, eq=False)
class LabelEntry:
    """One ``KEY = value`` of a label.

    Attributes
    ----------
    key : str
        Upper-case keyword (``"MODEL_COMPONENT_1"``, ``"^IMAGE"``).
    value : str, int, float or tuple
        Numbers are ``int`` / ``float``, quoted and symbolic values ``str``, sequences
        (nested) tuples.
    unit : str, tuple or None
        ``"rad"`` for ``2.9 <rad>``; for a sequence, a tuple with one unit (or None) per
        element.
    line : int
        1-based line of the keyword in the text.
    where : str
        ``"line 120"`` (PDS3) or ``"byte 5321"`` (VICAR), for messages.
    """

    key: str
    value: Any
    unit: Any
    line: int
    where: str


@dataclass(eq=False)
class Label:
    """A label, or one of its groups, objects or VICAR sections.

    Look values up like a dict (``label["LINES"]``, ``label.get("MODEL_TYPE")``), sections
    with :meth:`child` / :meth:`find`, and where a value came from with :meth:`entry`.
    """

    name: str
    kind: str  # "ROOT", "GROUP", "OBJECT", "PROPERTY", "TASK"
    where: str
    syntax: str = "pds3"  # or "vicar"
    entries: dict[str, LabelEntry] = field(default_factory=dict)
    children: list[Label] = field(default_factory=list)

    def __getitem__(self, key: str) -> Any:
        return self.entries[key.upper()].value

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key.upper() in self.entries

    def get(self, key: str, default: Any = None) -> Any:
        """The value of ``key`` in this section, or ``default``."""
        e = self.entries.get(key.upper())
        return default if e is None else e.value

    def entry(self, key: str) -> LabelEntry | None:
        """The :class:`LabelEntry` of ``key`` (value, unit, line), or None."""
        return self.entries.get(key.upper())

    def walk(self) -> Iterator[Label]:
        """This section and all sections below it, depth first."""
        yield self
        for c in self.children:
            yield from c.walk()

    def find(self, *names: str, kind: str | None = None) -> Label | None:
        """The first section (depth first, this one excluded) named one of ``names``."""
        wanted = {n.upper() for n in names}
        for s in self.walk():
            if s is not self and s.name.upper() in wanted and kind in (None, s.kind):
                return s
        return None

    def child(self, name: str, kind: str | None = None) -> Label | None:
        """The first direct child section called ``name``."""
        for c in self.children:
            if c.name.upper() == name.upper() and kind in (None, c.kind):
                return c
        return None

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dicts: values by key, sections by name (a list when repeated)."""
        out: dict[str, Any] = {k: e.value for k, e in self.entries.items()}
        for c in self.children:
            d = c.to_dict()
            if c.name in out:
                prev = out[c.name]
                out[c.name] = [*prev, d] if isinstance(prev, list) else [prev, d]
            else:
                out[c.name] = d
        return out


def _convert(text: str) -> Any:
    """ODL / VICAR scalar text to int, float or str."""
    if _INT.fullmatch(text):
        return int(text)
    if _REAL.fullmatch(text):
        return float(text)
    m = _RADIX.fullmatch(text)
    if m and 2 <= int(m.group(1)) <= 16:
        try:
            return int(m.group(2), int(m.group(1)))
        except ValueError:
            return text
    return text


class _Scanner:
    """Position, line numbers and errors over a label's text."""

    def __init__(self, text: str, source: str, *, by_byte: bool) -> None:
        self.text = text
        self.pos = 0
        self.source = source
        self.by_byte = by_byte
        self.starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def line(self, pos: int) -> int:
        return bisect.bisect_right(self.starts, pos)

    def where(self, pos: int) -> str:
        return f"byte {pos}" if self.by_byte else f"line {self.line(pos)}"

    def fail(self, pos: int, message: str) -> CalibrationError:
        return CalibrationError(f"{self.source}: {self.where(pos)}: {message}")

    def peek(self) -> str:
        return self.text[self.pos] if self.pos < len(self.text) else ""

    def skip(self, *, newlines: bool = True, comments: bool = True) -> None:
        text, n = self.text, len(self.text)
        while self.pos < n:
            c = text[self.pos]
            if c in " \t\r\x00\x0c" or (newlines and c == "\n"):
                self.pos += 1
            elif comments and text.startswith("/*", self.pos):
                end = text.find("*/", self.pos + 2)
                if end < 0:
                    raise self.fail(self.pos, "unterminated /* comment")
                self.pos = end + 2
            else:
                break

    def quoted(self, quote: str, *, doubled: bool) -> str:
        """A quoted string at ``pos``; ``doubled`` allows ``''`` for a quote (VICAR)."""
        start = self.pos
        self.pos += 1
        parts = []
        while True:
            end = self.text.find(quote, self.pos)
            if end < 0:
                raise self.fail(start, f"unterminated {quote}string{quote}")
            parts.append(self.text[self.pos : end])
            self.pos = end + 1
            if doubled and self.peek() == quote:
                parts.append(quote)
                self.pos += 1
                continue
            return re.sub(r"\s*\n\s*", " ", "".join(parts))


# ---------------------------------------------------------------------------- ODL
def looks_like_pds3(text: str) -> bool:
    """True when ``text`` starts like a PDS3 / ODL label.

    >>> looks_like_pds3("PDS_VERSION_ID = PDS3\\r\\n"), looks_like_pds3("C = 0 0 0")
    (True, False)
    """
    head = re.sub(r"/\*.*?\*/", " ", text[:4096], flags=re.DOTALL).lstrip(" \t\r\n\x00")
    if head.startswith("CCSD"):  # an SFDU wrapper line comes first in some products
        head = head.split("\n", 1)[-1].lstrip()
    return re.match(r"(?:PDS_VERSION_ID|ODL_VERSION_ID)\s*=", head) is not None


def _odl_sequence(
    sc: _Scanner, key: str, depth: int = 0
) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    closing = ")" if sc.peek() == "(" else "}"
    start = sc.pos
    if depth > _MAX_DEPTH:
        raise sc.fail(start, f"{key}: sequences nested more than {_MAX_DEPTH} deep")
    sc.pos += 1
    values: list[Any] = []
    units: list[Any] = []
    value: Any
    unit: Any
    while True:
        sc.skip()
        c = sc.peek()
        if not c:
            raise sc.fail(start, f"{key}: unterminated sequence (truncated label?)")
        if c == closing and not values:
            sc.pos += 1
            return (), ()
        if c in "({":
            value, unit = _odl_sequence(sc, key, depth + 1)
        elif c in "\"'":
            value, unit = sc.quoted(c, doubled=False), None
        else:
            m = _BARE_ODL.match(sc.text, sc.pos)
            if m is None:
                raise sc.fail(sc.pos, f"{key}: unexpected {c!r} in a sequence")
            value, unit = _convert(m.group()), None
            sc.pos = m.end()
        sc.skip()
        if sc.peek() == "<":
            end = sc.text.find(">", sc.pos)
            if end < 0 or "\n" in sc.text[sc.pos : end]:
                raise sc.fail(sc.pos, f"{key}: unterminated unit <...>")
            unit = sc.text[sc.pos + 1 : end].strip()
            sc.pos = end + 1
            sc.skip()
        values.append(value)
        units.append(unit)
        c = sc.peek()
        if c == ",":
            sc.pos += 1
        elif c == closing:
            sc.pos += 1
            return tuple(values), tuple(units)
        else:
            got = repr(c) if c else "the end of the text"
            raise sc.fail(sc.pos, f"{key}: expected ',' or {closing!r} in a sequence, got {got}")


def _odl_value(sc: _Scanner, key: str) -> tuple[Any, Any]:
    sc.skip(newlines=False)  # the value starts on the keyword's line
    c = sc.peek()
    if c in ("(", "{"):
        return _odl_sequence(sc, key)
    if c and c in "\"'":
        return sc.quoted(c, doubled=False), None
    eol = sc.text.find("\n", sc.pos)
    eol = len(sc.text) if eol < 0 else eol
    raw = sc.text[sc.pos : eol]
    sc.pos = eol
    raw = re.sub(r"/\*.*?(\*/|$)", " ", raw).strip()
    if not raw:
        raise sc.fail(sc.pos - 1, f"{key}: missing value")
    m = re.fullmatch(r"(.*?)\s*<([^<>]*)>", raw)
    if m and m.group(1):
        return _convert(m.group(1)), m.group(2).strip()
    return _convert(raw), None


def _add(sc: _Scanner, section: Label, key: str, pos: int, value: Any, unit: Any) -> None:
    if key in section.entries:
        first = section.entries[key].where
        raise sc.fail(pos, f"{key}: given twice in {section.name or 'the label'} ({first})")
    section.entries[key] = LabelEntry(key, value, unit, sc.line(pos), sc.where(pos))


def parse_pds3_label(text: str, *, source: str) -> Label:
    """Parse a PDS3 (ODL) label, up to its ``END`` line.

    Parameters
    ----------
    text : str
        The label text (for an attached label, the file's bytes up to ``END``, as latin-1).
    source : str
        Name of the file, for error messages.

    Returns
    -------
    Label
        The root section; groups and objects are its children (nested).

    Raises
    ------
    CalibrationError
        On a syntax error or a missing ``END``, naming the file and the line.

    Examples
    --------
    >>> lbl = parse_pds3_label('''PDS_VERSION_ID = PDS3
    ... GROUP = RSM_ARTICULATION_STATE
    ...   ARTICULATION_DEVICE_ANGLE = (2.9 <rad>,
    ...                                0.7 <rad>)
    ... END_GROUP = RSM_ARTICULATION_STATE
    ... END''', source="x.LBL")
    >>> rsm = lbl.child("RSM_ARTICULATION_STATE")
    >>> rsm["ARTICULATION_DEVICE_ANGLE"], rsm.entry("ARTICULATION_DEVICE_ANGLE").unit
    ((2.9, 0.7), ('rad', 'rad'))
    """
    sc = _Scanner(text, source, by_byte=False)
    root = Label("", "ROOT", "line 1", "pds3")
    stack = [root]
    while True:
        sc.skip()
        pos = sc.pos
        if pos >= len(text):
            raise sc.fail(max(pos - 1, 0), "no END line (truncated label?)")
        m = _ODL_KEY.match(text, pos)
        if m is None:
            raise sc.fail(pos, f"expected a keyword, got {text[pos : pos + 20]!r}")
        key = m.group().upper()
        sc.pos = m.end()
        if key == "END":
            break
        sc.skip(newlines=False)
        if key in _BLOCK_CLOSE:
            name = None
            if sc.peek() == "=":
                sc.pos += 1
                name, _ = _odl_value(sc, key)
            top = stack[-1]
            if len(stack) == 1 or top.kind != _BLOCK_CLOSE[key]:
                raise sc.fail(pos, f"{key} without a matching {_BLOCK_CLOSE[key]}")
            if name is not None and str(name).upper() != top.name.upper():
                raise sc.fail(pos, f"{key} = {name} closes {top.kind} {top.name} ({top.where})")
            stack.pop()
            continue
        if sc.peek() != "=":
            raise sc.fail(pos, f"{key}: expected '=' after the keyword")
        sc.pos += 1
        value, unit = _odl_value(sc, key)
        if key in _BLOCK_OPEN:
            if not isinstance(value, str) or not value:
                raise sc.fail(pos, f"{key}: expected a name, got {value!r}")
            section = Label(value.upper(), _BLOCK_OPEN[key], sc.where(pos), "pds3")
            stack[-1].children.append(section)
            stack.append(section)
        else:
            _add(sc, stack[-1], key, pos, value, unit)
    if len(stack) > 1:
        top = stack[-1]
        raise sc.fail(sc.pos, f"{top.kind} {top.name} ({top.where}) is not closed before END")
    return root


# -------------------------------------------------------------------------- VICAR
def looks_like_vicar(text: str) -> bool:
    """True when ``text`` starts like a VICAR label (``LBLSIZE=<n>``)."""
    return re.match(r"LBLSIZE\s*=\s*[0-9]+", text) is not None


def _vicar_scalar(sc: _Scanner, key: str) -> Any:
    c = sc.peek()
    if c == "'":
        return sc.quoted("'", doubled=True)
    m = _BARE_VICAR.match(sc.text, sc.pos)
    if m is None:
        got = repr(c) if c else "the end of the label"
        raise sc.fail(sc.pos, f"{key}: expected a value, got {got}")
    sc.pos = m.end()
    return _convert(m.group())


def _vicar_value(sc: _Scanner, key: str) -> Any:
    sc.skip(newlines=True, comments=False)
    if sc.peek() != "(":
        return _vicar_scalar(sc, key)
    start = sc.pos
    sc.pos += 1
    values = []
    while True:
        sc.skip(comments=False)
        values.append(_vicar_scalar(sc, key))
        sc.skip(comments=False)
        c = sc.peek()
        sc.pos += 1
        if c == ")":
            return tuple(values)
        if c != ",":
            raise sc.fail(start, f"{key}: unterminated (...) value")


def parse_vicar_label(text: str, *, source: str) -> Label:
    """Parse a VICAR label (the first ``LBLSIZE`` bytes of the file, NULs allowed).

    System items (``LBLSIZE``, ``NL``, ``NS``, ...) are the root's entries; every
    ``PROPERTY='NAME'`` and ``TASK='NAME'`` starts a child section. ``KEY__UNIT`` items are
    kept as they are (see :func:`unit_of`). A second ``LBLSIZE`` (an end-of-file label
    appended by the reader) continues the current section.

    Raises
    ------
    CalibrationError
        Naming the file and the byte offset of the error.
    """
    sc = _Scanner(text, source, by_byte=True)
    root = Label("", "ROOT", "byte 0", "vicar")
    current = root
    while True:
        sc.skip(comments=False)
        pos = sc.pos
        if pos >= len(text):
            break
        m = _VICAR_KEY.match(text, pos)
        if m is None:
            raise sc.fail(pos, f"expected a keyword, got {text[pos : pos + 20]!r}")
        key = m.group().upper()
        sc.pos = m.end()
        sc.skip(comments=False)
        if sc.peek() != "=":
            raise sc.fail(pos, f"{key}: expected '=' after the keyword")
        sc.pos += 1
        value = _vicar_value(sc, key)
        if key in ("PROPERTY", "TASK"):
            if not isinstance(value, str) or not value:
                raise sc.fail(pos, f"{key}: expected a name, got {value!r}")
            current = Label(value.upper(), key, sc.where(pos), "vicar")
            root.children.append(current)
        elif key == "LBLSIZE" and root.entries:
            continue
        else:
            _add(sc, current, key, pos, value, None)
    if "LBLSIZE" not in root.entries:
        msg = f"{source}: byte 0: not a VICAR label (no LBLSIZE)"
        raise CalibrationError(msg)
    return root


def unit_of(section: Label, key: str) -> Any:
    """The unit of ``key``: its ``<unit>`` (PDS3) or the ``KEY__UNIT`` item (VICAR)."""
    e = section.entry(key)
    if e is not None and e.unit is not None:
        return e.unit
    return section.get(f"{key}__UNIT")


# -------------------------------------------------------------------- camera model
def _numbers(value: Any, count: int, *, source: str, where: str, what: str) -> list[float]:
    items = value if isinstance(value, tuple) else (value,)
    if len(items) != count or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in items
    ):
        shown = reprlib.repr(value)
        msg = f"{source}: {where}: expected {count} numbers for {what}, got {shown}"
        raise CalibrationError(msg)
    out = [float(x) for x in items]
    if not all(math.isfinite(x) for x in out):
        msg = f"{source}: {where}: expected finite numbers for {what}, got {reprlib.repr(value)}"
        raise CalibrationError(msg)
    return out


# No camera has an image side of a million pixels (HiRISE's longest strips are ~120 000 lines);
# a label claiming more (LINES = 99999999999) is refused rather than believed.
MAX_IMAGE_SIDE_PX = 2**20


def _positive_int(section: Label, key: str, *, source: str, maximum: int | None = None) -> int:
    e = section.entry(key)
    if e is None:
        msg = f"{source}: {section.name or 'label'} ({section.where}): missing key {key}"
        raise CalibrationError(msg)
    if not isinstance(e.value, int) or isinstance(e.value, bool) or e.value <= 0:
        msg = f"{source}: {key} ({e.where}): expected a positive integer, got {e.value!r}"
        raise CalibrationError(msg)
    if maximum is not None and e.value > maximum:
        msg = f"{source}: {key} ({e.where}): expected at most {maximum} pixels, got {e.value}"
        raise CalibrationError(msg)
    return e.value


def image_size_from_label(label: Label, *, source: str) -> tuple[int, int]:
    """``(width, height)`` in pixels from the IMAGE object or VICAR's NS / NL.

    Raises
    ------
    CalibrationError
        If neither is there, or a size is not a positive integer.
    """
    return _image_size(label, source=source)[0]


def _image_size(label: Label, *, source: str) -> tuple[tuple[int, int], str]:
    """``((width, height), where)``: the size and where the label gives it."""
    image = label.find("IMAGE", kind="OBJECT")
    if image is not None:
        w = _positive_int(image, "LINE_SAMPLES", source=source, maximum=MAX_IMAGE_SIDE_PX)
        h = _positive_int(image, "LINES", source=source, maximum=MAX_IMAGE_SIDE_PX)
        return (w, h), f"IMAGE object ({image.where})"
    if label.syntax == "vicar" or "NL" in label:
        w = _positive_int(label, "NS", source=source, maximum=MAX_IMAGE_SIDE_PX)
        h = _positive_int(label, "NL", source=source, maximum=MAX_IMAGE_SIDE_PX)
        return (w, h), f"NS, NL ({label.entries['NS'].where})"
    msg = (
        f"{source}: no image size in the label (an IMAGE object with LINES and "
        "LINE_SAMPLES, or VICAR NL and NS)"
    )
    raise CalibrationError(msg)


def camera_model_from_label(label: Label, *, source: str) -> CameraModel:
    """The CAHV / CAHVOR / CAHVORE model of a parsed PDS3 or VICAR label.

    Raises
    ------
    CalibrationError
        Naming the file, the key and its line (or byte) for a missing group or key, a
        component that is not 3 numbers, an unknown model type or a degenerate model.
    """
    group = label.find(*MODEL_GROUPS)
    if group is None:
        msg = f"{source}: no GEOMETRIC_CAMERA_MODEL (or _PARMS) group in the label"
        raise CalibrationError(msg)
    gname = f"{group.name} ({group.where})"
    mtype_entry = group.entry("MODEL_TYPE")
    if mtype_entry is None:
        msg = f"{source}: {gname}: missing key MODEL_TYPE"
        raise CalibrationError(msg)
    kind = str(mtype_entry.value).upper()
    if kind not in ("CAHV", "CAHVOR", "CAHVORE"):
        msg = (
            f"{source}: MODEL_TYPE ({mtype_entry.where}): unknown model type "
            f"{mtype_entry.value!r} (known: CAHV, CAHVOR, CAHVORE)"
        )
        raise CalibrationError(msg)
    wanted = kind + ("TP" if kind == "CAHVORE" else "")
    ids_entry = group.entry("MODEL_COMPONENT_ID")
    index = {k: i + 1 for i, k in enumerate(wanted)}
    if ids_entry is not None:
        ids = ids_entry.value if isinstance(ids_entry.value, tuple) else (ids_entry.value,)
        given = {str(x).upper(): i + 1 for i, x in enumerate(ids)}
        for k in kind:  # the vectors must be named; T and P may be left out
            if k not in given:
                msg = (
                    f"{source}: MODEL_COMPONENT_ID ({ids_entry.where}): no {k!r} "
                    f"component in {ids} for a {kind} model"
                )
                raise CalibrationError(msg)
        index.update({k: given[k] for k in wanted if k in given})

    def component(letter: str, count: int) -> tuple[list[float], str]:
        key = f"MODEL_COMPONENT_{index[letter]}"
        e = group.entry(key)
        if e is None:
            msg = f"{source}: {gname}: missing key {key} ({letter} of the {kind} model)"
            raise CalibrationError(msg)
        where = f"{key} ({e.where})"
        return _numbers(e.value, count, source=source, where=where, what=letter), where

    vectors: dict[str, list[float]] = {}
    places: dict[str, str] = {}
    for letter in kind:
        vectors[letter], places[letter] = component(letter, 3)
    mtype: int | None = None
    linearity: float | None = None
    if kind == "CAHVORE":
        (t,), t_where = component("T", 1)
        if t not in (1.0, 2.0, 3.0):
            msg = f"{source}: {t_where}: unknown CAHVORE type {t!r} (known: 1, 2, 3)"
            raise CalibrationError(msg)
        mtype = int(t)
        if mtype == 3:
            (linearity,), _ = component("P", 1)
        else:
            linearity = 1.0 if mtype == 1 else 0.0
    (width, height), size_where = _image_size(label, source=source)
    frame = group.get("REFERENCE_COORD_SYSTEM_NAME")
    frame = str(frame) if frame not in (None, "") else None

    def locate(head: str) -> str | None:
        return size_where if head == "image size" else places.get(head)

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


def parse_pds3(text: str, *, source: str) -> CameraModel:
    """The camera model of a PDS3 label text (see :func:`camera_model_from_label`)."""
    return camera_model_from_label(parse_pds3_label(text, source=source), source=source)


def parse_vicar(text: str, *, source: str) -> CameraModel:
    """The camera model of a VICAR label text (see :func:`camera_model_from_label`)."""
    return camera_model_from_label(parse_vicar_label(text, source=source), source=source)


# ------------------------------------------------------------- pose and mast state
@dataclass(frozen=True, eq=False)
class CoordinateSystemState:
    """A ``*_COORDINATE_SYSTEM`` group: where a frame is, relative to its reference.

    Attributes
    ----------
    name, reference_name : str or None
        ``COORDINATE_SYSTEM_NAME`` (e.g. ``"ROVER_NAV_FRAME"``) and
        ``REFERENCE_COORD_SYSTEM_NAME`` (e.g. ``"SITE_FRAME"``).
    index, reference_index : tuple of int or None
        The motion-counter indices of both frames.
    origin_offset : (3,) ndarray of float64, metres
        ``ORIGIN_OFFSET_VECTOR``: the frame's origin in the reference frame.
    q_wxyz : (4,) ndarray of float64
        ``ORIGIN_ROTATION_QUATERNION`` as given (w first): rotates frame vectors into the
        reference frame.
    """

    name: str | None
    index: tuple[int, ...] | None
    reference_name: str | None
    reference_index: tuple[int, ...] | None
    origin_offset: FloatArray
    q_wxyz: FloatArray
    solution_id: str | None

    def T_reference_from_frame(self) -> FloatArray:
        """The 4x4 transform ``[R(q) | origin_offset]`` (quaternion normalised)."""
        w, x, y, z = self.q_wxyz / np.linalg.norm(self.q_wxyz)
        T = np.eye(4)
        T[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
        T[:3, 3] = self.origin_offset
        return T


def _section(label: Label, name: str, *, source: str) -> Label:
    group = label.find(name)
    if group is None:
        msg = f"{source}: no {name} group in the label"
        raise CalibrationError(msg)
    return group


def _index(value: Any) -> tuple[int, ...] | None:
    if value is None:
        return None
    items = value if isinstance(value, tuple) else (value,)
    ok = all(isinstance(i, int) and not isinstance(i, bool) for i in items)
    return tuple(items) if ok else None


def coordinate_system(
    label: Label, name: str = "ROVER_COORDINATE_SYSTEM", *, source: str
) -> CoordinateSystemState:
    """Read a coordinate-system group (``ROVER_COORDINATE_SYSTEM``, ``SITE_...``, ...).

    Raises
    ------
    CalibrationError
        If the group, its offset or its quaternion is missing or malformed.
    """
    g = _section(label, name, source=source)
    vecs = []
    for key, n in (("ORIGIN_OFFSET_VECTOR", 3), ("ORIGIN_ROTATION_QUATERNION", 4)):
        e = g.entry(key)
        if e is None:
            msg = f"{source}: {name} ({g.where}): missing key {key}"
            raise CalibrationError(msg)
        where = f"{key} ({e.where})"
        vecs.append(np.array(_numbers(e.value, n, source=source, where=where, what=key)))
    if not np.linalg.norm(vecs[1]) > 0:
        e = g.entry("ORIGIN_ROTATION_QUATERNION")
        msg = f"{source}: ORIGIN_ROTATION_QUATERNION ({e.where if e else g.where}): zero"
        raise CalibrationError(msg)
    for v in vecs:
        v.setflags(write=False)

    def text(key: str) -> str | None:
        v = g.get(key)
        return None if v is None else str(v)

    return CoordinateSystemState(
        name=text("COORDINATE_SYSTEM_NAME"),
        index=_index(g.get("COORDINATE_SYSTEM_INDEX")),
        reference_name=text("REFERENCE_COORD_SYSTEM_NAME"),
        reference_index=_index(g.get("REFERENCE_COORD_SYSTEM_INDEX")),
        origin_offset=vecs[0],
        q_wxyz=vecs[1],
        solution_id=text("SOLUTION_ID"),
    )


@dataclass(frozen=True, eq=False)
class ArticulationState:
    """An ``*_ARTICULATION_STATE`` group (e.g. the mast, ``RSM_ARTICULATION_STATE``).

    Attributes
    ----------
    angles_rad : dict of str to float
        ``ARTICULATION_DEVICE_ANGLE`` by ``ARTICULATION_DEVICE_ANGLE_NAME``
        (``"AZIMUTH-MEASURED"``, ...), converted to radians from the units the label gives
        (radians when it gives none).
    """

    device_id: str | None
    device_name: str | None
    mode: str | None
    angles_rad: dict[str, float]


_ANGLE_UNITS = {"RAD": 1.0, "RADIAN": 1.0, "RADIANS": 1.0, "DEG": math.pi / 180}
_ANGLE_UNITS |= {"DEGREE": math.pi / 180, "DEGREES": math.pi / 180}


def articulation_state(
    label: Label, name: str = "RSM_ARTICULATION_STATE", *, source: str
) -> ArticulationState:
    """Read an articulation-state group: the device's angles by name, in radians.

    Raises
    ------
    CalibrationError
        If the group is missing, the names and angles differ in number, or a unit is not
        an angle.
    """
    g = _section(label, name, source=source)
    e = g.entry("ARTICULATION_DEVICE_ANGLE")
    if e is None:
        msg = f"{source}: {name} ({g.where}): missing ARTICULATION_DEVICE_ANGLE"
        raise CalibrationError(msg)
    angles = e.value if isinstance(e.value, tuple) else (e.value,)
    where = f"ARTICULATION_DEVICE_ANGLE ({e.where})"
    values = _numbers(angles, len(angles), source=source, where=where, what="the angles")
    names = g.get("ARTICULATION_DEVICE_ANGLE_NAME", ())
    names = names if isinstance(names, tuple) else (names,)
    if len(names) != len(values):
        msg = f"{source}: {where}: {len(values)} angles but {len(names)} names"
        raise CalibrationError(msg)
    units = unit_of(g, "ARTICULATION_DEVICE_ANGLE")
    units = units if isinstance(units, tuple) else (units,) * len(values)
    if len(units) != len(values):
        msg = f"{source}: {where}: {len(values)} angles but {len(units)} units"
        raise CalibrationError(msg)
    out = {}
    for n, v, u in zip(names, values, units, strict=True):
        scale = 1.0 if u is None else _ANGLE_UNITS.get(str(u).upper())
        if scale is None:
            msg = f"{source}: {where}: {u!r} is not an angle unit"
            raise CalibrationError(msg)
        out[str(n)] = v * scale

    def text(key: str) -> str | None:
        v = g.get(key)
        return None if v is None else str(v)

    return ArticulationState(
        text("ARTICULATION_DEVICE_ID"), text("ARTICULATION_DEVICE_NAME"),
        text("ARTICULATION_DEVICE_MODE"), out,
    )  # fmt: skip


# ------------------------------------------------------------------------ writing
_COMPONENT_NAMES = {
    "C": ("CENTER", "METER"),
    "A": ("AXIS", '"N/A"'),
    "H": ("HORIZONTAL", "PIXEL"),
    "V": ("VERTICAL", "PIXEL"),
    "O": ("OPTICAL", '"N/A"'),
    "R": ("RADIAL", '"N/A"'),
    "E": ("ENTRANCE", '"N/A"'),
    "T": ("MTYPE", '"N/A"'),
    "P": ("MPARM", '"N/A"'),
}


def format_pds3_label(model: CameraModel) -> str:
    """A detached PDS3 label holding only the camera model and the image size.

    The text (CRLF line ends, as PDS3 wants) has an ``IMAGE`` object with ``LINES`` and
    ``LINE_SAMPLES`` (no data pointer) and a ``GEOMETRIC_CAMERA_MODEL`` group that
    :func:`parse_pds3` reads back exactly (numbers written with ``repr``).

    Raises
    ------
    CalibrationError
        If the model is not CAHV, CAHVOR or CAHVORE (a pinhole without distortion is
        written as its CAHV equivalent), or its frame name cannot be quoted.
    """
    kind = jpl_kind(model)
    if kind is None:
        model = _pinhole_as_cahv(model, target="PDS3 label")
        kind = "CAHV"
    vec = jpl_vectors(model)
    ids = kind + ("TP" if kind == "CAHVORE" else "")

    def kv(key: str, value: str, indent: int = 2) -> str:
        return f"{' ' * indent}{key:<{32 - indent}}= {value}"

    def seq(items: Any) -> str:
        return "(" + ",".join(items) + ")"

    lines = [
        kv("PDS_VERSION_ID", "PDS3", 0),
        "/* Camera model only, written by rovertrack; no data object is attached. */",
        kv("OBJECT", "IMAGE", 0),
        kv("LINES", str(model.height)),
        kv("LINE_SAMPLES", str(model.width)),
        kv("END_OBJECT", "IMAGE", 0),
        kv("GROUP", "GEOMETRIC_CAMERA_MODEL", 0),
        kv("MODEL_TYPE", kind),
        kv("MODEL_COMPONENT_ID", seq(f'"{k}"' for k in ids)),
        kv("MODEL_COMPONENT_NAME", seq(f'"{_COMPONENT_NAMES[k][0]}"' for k in ids)),
        kv("MODEL_COMPONENT_UNIT", seq(_COMPONENT_NAMES[k][1] for k in ids)),
    ]
    for i, k in enumerate(kind, start=1):
        lines.append(kv(f"MODEL_COMPONENT_{i}", seq(fmt_float(x) for x in vec[k])))
    if kind == "CAHVORE":
        lines.append(kv("MODEL_COMPONENT_8", str(int(model.model_type))))  # type: ignore[attr-defined]
        lines.append(kv("MODEL_COMPONENT_9", fmt_float(model.linearity)))  # type: ignore[attr-defined]
    if model.frame is not None:
        frame = str(model.frame)
        if not frame or any(c in frame for c in '"\r\n'):
            msg = f"PDS3 label: frame name {frame!r} cannot be written as a quoted string"
            raise CalibrationError(msg)
        lines.append(kv("REFERENCE_COORD_SYSTEM_NAME", f'"{frame}"'))
    lines += [kv("END_GROUP", "GEOMETRIC_CAMERA_MODEL", 0), "END", ""]
    return "\r\n".join(lines)
