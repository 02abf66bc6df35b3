"""The image of a PDS3 or VICAR product: label, layout, samples.

Three kinds of files hold a rover image and its label:

* a PDS3 product with an attached label (``.IMG``): the ODL label up to its ``END`` line, then
  the data; ``^IMAGE = 25`` points at a record (1-based, ``RECORD_BYTES`` each),
  ``^IMAGE = 20481 <BYTES>`` at a byte (1-based);
* a detached PDS3 label (``.LBL``) whose ``^IMAGE = "FILE.IMG"`` or ``("FILE.IMG", 25)`` names
  the data file (looked up beside the label, whatever the case of its name); a data file whose
  label sits beside it under the same stem is read through that label;
* a VICAR file (``.VIC``, or the VICAR header many ``.IMG`` embed): ``LBLSIZE`` bytes of label,
  ``NLB`` binary header records of ``RECSIZE`` bytes, then the image records, each with ``NBB``
  binary prefix bytes.

The ``IMAGE`` object gives ``LINES``, ``LINE_SAMPLES``, ``BANDS``, ``SAMPLE_TYPE``
(``MSB_INTEGER``, ``LSB_UNSIGNED_INTEGER``, ``PC_REAL``, ...), ``SAMPLE_BITS``,
``SAMPLE_BIT_MASK``, ``LINE_PREFIX_BYTES`` / ``LINE_SUFFIX_BYTES`` and ``BAND_STORAGE_TYPE``
(band sequential, line or sample interleaved); VICAR gives ``FORMAT``, ``NL``, ``NS``, ``NB``,
``ORG``, ``INTFMT`` / ``REALFMT``. Samples are returned as stored (no ``SCALING_FACTOR``
applied), in native byte order, masked by ``SAMPLE_BIT_MASK`` when the label gives one; a mask
that clears the sign bit of a signed type makes the values unsigned (MSL's 12-bit data in
``MSB_INTEGER`` 16-bit samples come back as ``uint16``).

Every problem (a pointer past the end of the file, a missing ``LINES``, an unknown
``SAMPLE_TYPE``) is a :class:`~rovertrack.errors.DatasetError` naming the file and the key.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.formats.pds3 import (
    Label,
    looks_like_pds3,
    parse_pds3_label,
    parse_vicar_label,
)
from rovertrack.errors import CalibrationError, DatasetError
from rovertrack.fileio import open_input, reason

__all__ = ["ImageLayout", "image_layout", "read_label", "read_pds3_image"]

_CHUNK = 64 * 1024
_MAX_LABEL = 16 * 2**20  # no label is anywhere near this
_END_LINE = re.compile(r"(?m)^[ \t]*END[ \t]*\r?$")
_VICAR_START = re.compile(rb"LBLSIZE\s*=\s*([0-9]{1,12})")
_RADIX = re.compile(r"([0-9]{1,2})#([0-9A-Fa-f]{1,64})#")

# PDS3 SAMPLE_TYPE -> (numpy kind, byte order); order "" for 1-byte samples is irrelevant.
_BIG, _LITTLE = ">", "<"
_SAMPLE_TYPES: dict[str, tuple[str, str]] = {}
for _names, _kind, _order in (
    (("MSB_INTEGER", "INTEGER", "MAC_INTEGER", "SUN_INTEGER"), "i", _BIG),
    (("MSB_UNSIGNED_INTEGER", "UNSIGNED_INTEGER", "MAC_UNSIGNED_INTEGER",
      "SUN_UNSIGNED_INTEGER"), "u", _BIG),
    (("LSB_INTEGER", "PC_INTEGER", "VAX_INTEGER"), "i", _LITTLE),
    (("LSB_UNSIGNED_INTEGER", "PC_UNSIGNED_INTEGER", "VAX_UNSIGNED_INTEGER"), "u", _LITTLE),
    (("IEEE_REAL", "MAC_REAL", "SUN_REAL", "FLOAT", "REAL"), "f", _BIG),
    (("PC_REAL",), "f", _LITTLE),
):  # fmt: skip
    _SAMPLE_TYPES.update(dict.fromkeys(_names, (_kind, _order)))
_STORAGE = {"BAND_SEQUENTIAL": "BSQ", "LINE_INTERLEAVED": "BIL", "SAMPLE_INTERLEAVED": "BIP"}
# VICAR FORMAT -> (numpy kind, bytes, which of INTFMT / REALFMT gives the byte order)
_VICAR_FORMATS = {
    "BYTE": ("u", 1, "INTFMT"), "HALF": ("i", 2, "INTFMT"), "WORD": ("i", 2, "INTFMT"),
    "FULL": ("i", 4, "INTFMT"), "LONG": ("i", 4, "INTFMT"),
    "REAL": ("f", 4, "REALFMT"), "DOUB": ("f", 8, "REALFMT"),
}  # fmt: skip
_VICAR_ORDER = {"HIGH": _BIG, "LOW": _LITTLE, "IEEE": _BIG, "RIEEE": _LITTLE}


# ------------------------------------------------------------------------ the label
def _read_pds3_text(f: Any, head: bytes, path: Path) -> str:
    buf, eof = head, len(head) < _CHUNK
    while True:
        text = buf.decode("latin-1")
        for m in _END_LINE.finditer(text):
            if m.end() < len(text) or eof:  # not a line cut by the chunk's end
                return text[: m.end()]
        if eof or len(buf) > _MAX_LABEL:
            msg = f"{path}: no END line closes the PDS3 label (truncated file?)"
            raise DatasetError(msg)
        more = f.read(_CHUNK)
        eof = len(more) < _CHUNK
        buf += more


def _lblsize_bytes(f: Any, head: bytes, offset: int, path: Path) -> str:
    m = _VICAR_START.match(head)
    if m is None:
        msg = f"{path}: EOL = 1 but there is no end-of-file label at byte {offset}"
        raise DatasetError(msg)
    size = int(m.group(1))
    f.seek(offset)
    data = f.read(min(size, _MAX_LABEL))
    if not 0 < size <= _MAX_LABEL or len(data) < size:
        msg = f"{path}: LBLSIZE (byte {offset}): {size} bytes of label, the file has {len(data)}"
        raise DatasetError(msg)
    return str(data.decode("latin-1"))


def _read_vicar_text(f: Any, head: bytes, path: Path) -> str:
    """The VICAR label, and its end-of-file label appended when ``EOL = 1``."""
    text = _lblsize_bytes(f, head, 0, path)
    label = parse_vicar_label(text, source=str(path))
    if label.get("EOL") != 1:
        return text
    dims = [label.get(k) for k in ("RECSIZE", "NLB", "N2", "N3")]
    if not all(isinstance(v, int) and v >= 0 for v in dims):
        msg = f"{path}: EOL = 1 but RECSIZE, NLB, N2, N3 do not locate the end-of-file label"
        raise DatasetError(msg)
    offset = len(text) + dims[0] * (dims[1] + dims[2] * dims[3])
    f.seek(offset)
    return text + " " + _lblsize_bytes(f, f.read(_CHUNK), offset, path)


def _sibling_label(path: Path) -> Path | None:
    for suffix in (".LBL", ".lbl", ".Lbl"):
        cand = path.with_suffix(suffix)
        if cand != path and cand.is_file():
            return cand
    return None


def read_label(path: str | os.PathLike[str]) -> tuple[Label, Path]:
    """Read the label of a PDS3 or VICAR product.

    Parameters
    ----------
    path : str or path-like
        A PDS3 product with an attached label, a detached ``.LBL``, a data file with a
        ``.LBL`` of the same stem beside it, or a VICAR file.

    Returns
    -------
    label : Label
        The parsed label (``label.syntax`` is ``"pds3"`` or ``"vicar"``); a VICAR
        end-of-file label (``EOL = 1``) is appended to it.
    label_path : pathlib.Path
        The file that holds the label (``path`` itself, or its sibling ``.LBL``).

    Raises
    ------
    DatasetError
        If the file cannot be read, is neither PDS3 nor VICAR, or its label is malformed
        (the message names the file and the line or byte).
    """
    p = Path(path)
    try:
        with open_input(p) as f:  # a FIFO or a device is refused, not waited on
            head = f.read(_CHUNK)
            try:
                if _VICAR_START.match(head):
                    return parse_vicar_label(_read_vicar_text(f, head, p), source=str(p)), p
                if looks_like_pds3(head.decode("latin-1")):
                    text = _read_pds3_text(f, head, p)
                    return parse_pds3_label(text, source=str(p)), p
            except CalibrationError as err:
                raise DatasetError(str(err)) from err
    except OSError as err:
        msg = f"{p}: cannot read the file ({err.strerror or err})"
        raise DatasetError(msg) from err
    sibling = _sibling_label(p)
    if sibling is not None:
        label, _ = read_label(sibling)
        return label, sibling
    msg = f"{p}: neither a PDS3 product (no PDS_VERSION_ID / ODL_VERSION_ID) nor VICAR (LBLSIZE)"
    raise DatasetError(msg)


# ------------------------------------------------------------------------ the layout
@dataclass(frozen=True)
class ImageLayout:
    """Where and how a product's image samples are stored.

    Attributes
    ----------
    data_path : pathlib.Path
        The file holding the samples.
    offset : int
        Byte offset of the first sample record (its prefix included).
    lines, samples, bands : int
        Image size: rows, columns, bands.
    dtype : numpy.dtype
        Sample type as stored (with its byte order).
    storage : str
        ``"BSQ"`` (band sequential), ``"BIL"`` (line interleaved) or ``"BIP"`` (sample
        interleaved).
    prefix_bytes, suffix_bytes : int
        Bytes before and after the samples of each line (of each band for BSQ / BIL).
    bit_mask : int or None
        ``SAMPLE_BIT_MASK``: the bits of an integer sample that hold data.
    bits : int or None
        Significant bits of an integer sample (from the mask, else the sample size); None
        for real samples.
    source : str
        The label's file, for messages.
    """

    data_path: Path
    offset: int
    lines: int
    samples: int
    bands: int
    dtype: np.dtype[Any]
    storage: str
    prefix_bytes: int
    suffix_bytes: int
    bit_mask: int | None
    bits: int | None
    source: str

    @property
    def record_bytes(self) -> int:
        """Bytes of one line record: prefix, samples (all bands for BIP), suffix."""
        per_line = self.samples * self.dtype.itemsize * (self.bands if self.storage == "BIP" else 1)
        return self.prefix_bytes + per_line + self.suffix_bytes

    @property
    def nbytes(self) -> int:
        """Bytes the image occupies from :attr:`offset`."""
        n_records = self.lines * (1 if self.storage == "BIP" else self.bands)
        return n_records * self.record_bytes

    def read(self) -> NDArray[Any]:
        """The samples: (lines, samples) for one band, else (bands, lines, samples).

        Raises
        ------
        DatasetError
            If the data file is shorter than the layout needs.
        """
        try:
            size = self.data_path.stat().st_size
            if self.offset + self.nbytes > size:
                msg = (
                    f"{self.source}: the image pointer: the image needs bytes {self.offset} to "
                    f"{self.offset + self.nbytes} of {self.data_path.name}, which has {size} "
                    "(pointer past the end, or wrong LINES / LINE_SAMPLES / SAMPLE_BITS?)"
                )
                raise DatasetError(msg)
            raw = np.fromfile(self.data_path, dtype=np.uint8, count=self.nbytes, offset=self.offset)
        except OSError as err:
            msg = f"{self.data_path}: cannot read the image ({err.strerror or err})"
            raise DatasetError(msg) from err
        width = self.record_bytes - self.prefix_bytes - self.suffix_bytes
        rows = raw.reshape(-1, self.record_bytes)[:, self.prefix_bytes : self.prefix_bytes + width]
        values = np.ascontiguousarray(rows).view(self.dtype)
        if self.storage == "BSQ":
            cube = values.reshape(self.bands, self.lines, self.samples)
        elif self.storage == "BIL":
            cube = values.reshape(self.lines, self.bands, self.samples).transpose(1, 0, 2)
        else:
            cube = values.reshape(self.lines, self.samples, self.bands).transpose(2, 0, 1)
        out = np.ascontiguousarray(cube.astype(self.dtype.newbyteorder("=")))
        if self.bit_mask is not None and out.dtype.kind in "iu":
            out &= out.dtype.type(_signed(self.bit_mask, out.dtype))
            sign_bit = 1 << (8 * out.dtype.itemsize - 1)
            if out.dtype.kind == "i" and not self.bit_mask & sign_bit:
                out = out.view(np.dtype(f"u{out.dtype.itemsize}"))
        return out[0] if self.bands == 1 else out


def _signed(mask: int, dtype: np.dtype[Any]) -> int:
    """``mask`` as a value of ``dtype`` (a mask with the sign bit set is negative there)."""
    nbits = 8 * dtype.itemsize
    mask &= (1 << nbits) - 1
    if dtype.kind == "i" and mask >> (nbits - 1):
        return mask - (1 << nbits)
    return mask


def _int(section: Label, key: str, source: str, *, default: int | None = None, low: int = 1) -> int:
    e = section.entry(key)
    if e is None:
        if default is not None:
            return default
        where = section.name or "the label"
        msg = f"{source}: {where} ({section.where}): missing key {key}"
        raise DatasetError(msg)
    if not isinstance(e.value, int) or isinstance(e.value, bool) or e.value < low:
        msg = f"{source}: {key} ({e.where}): expected an integer >= {low}, got {e.value!r}"
        raise DatasetError(msg)
    return e.value


def _choice(
    section: Label, key: str, known: Any, source: str, *, default: str | None = None
) -> str:
    """The value of ``key`` (upper case), which must be one of ``known``."""
    e = section.entry(key)
    if e is None and default is None:
        msg = f"{source}: {section.name or 'the label'} ({section.where}): missing key {key}"
        raise DatasetError(msg)
    value = str(default if e is None else e.value).strip().upper().replace(" ", "_")
    if value not in known:
        where = key if e is None else f"{key} ({e.where})"
        msg = f"{source}: {where}: unknown or unsupported {value!r} (known: {', '.join(known)})"
        raise DatasetError(msg)
    return value


def _mask(value: Any) -> int | None:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    m = _RADIX.fullmatch(str(value).strip()) if isinstance(value, str) else None
    return int(m.group(2), int(m.group(1))) if m and 2 <= int(m.group(1)) <= 16 else None


def _data_file(label_path: Path, name: str, where: str) -> Path:
    cand = label_path.parent / name
    if cand.is_file():
        return cand
    for other in label_path.parent.iterdir():  # PDS names are upper case; disks may differ
        if other.name.lower() == name.lower() and other.is_file():
            return other
    msg = f"{label_path}: {where}: data file {name!r} not found beside the label"
    raise DatasetError(msg)


def _pointer(label: Label, label_path: Path) -> tuple[Path, int]:
    """(data file, byte offset) of the ``^IMAGE`` pointer."""
    source = str(label_path)
    e = label.entry("^IMAGE")
    if e is None:
        msg = f"{source}: missing key ^IMAGE (the pointer to the image object)"
        raise DatasetError(msg)
    where = f"^IMAGE ({e.where})"
    value, unit = e.value, e.unit
    if isinstance(value, tuple):
        units = unit if isinstance(unit, tuple) else (None,) * len(value)
        if len(value) == 2 and isinstance(value[0], str):
            name, value, unit = value[0], value[1], units[1]
        elif len(value) == 1 and isinstance(value[0], str):
            name, value, unit = value[0], 1, None
        else:
            msg = f'{source}: {where}: expected N, N <BYTES>, "FILE" or ("FILE", N), got {value!r}'
            raise DatasetError(msg)
        data = _data_file(label_path, name, where)
    elif isinstance(value, str):
        data, value, unit = _data_file(label_path, value, where), 1, None
    else:
        data = label_path
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        msg = f"{source}: {where}: expected a 1-based record or byte number, got {value!r}"
        raise DatasetError(msg)
    if unit is not None and str(unit).upper() == "BYTES":
        return data, value - 1
    if unit is not None:
        msg = f"{source}: {where}: unknown pointer unit <{unit}> (expected <BYTES> or none)"
        raise DatasetError(msg)
    if value == 1:
        return data, 0
    return data, (value - 1) * _int(label, "RECORD_BYTES", source)


def _pds3_layout(label: Label, label_path: Path) -> ImageLayout:
    source = str(label_path)
    image = label.find("IMAGE", kind="OBJECT")
    if image is None:
        msg = f"{source}: no OBJECT = IMAGE in the label"
        raise DatasetError(msg)
    lines = _int(image, "LINES", source)
    samples = _int(image, "LINE_SAMPLES", source)
    bands = _int(image, "BANDS", source, default=1)
    bits = _int(image, "SAMPLE_BITS", source)
    name = _choice(image, "SAMPLE_TYPE", sorted(_SAMPLE_TYPES), source)
    kind, order = _SAMPLE_TYPES[name]
    sizes = (4, 8) if kind == "f" else (1, 2, 4, 8)
    if bits % 8 or bits // 8 not in sizes:
        e = image.entry("SAMPLE_BITS")
        msg = (
            f"{source}: SAMPLE_BITS ({e.where if e else image.where}): {bits}-bit {name} "
            f"samples are not supported (expected {', '.join(str(8 * s) for s in sizes)})"
        )
        raise DatasetError(msg)
    storage = _choice(image, "BAND_STORAGE_TYPE", _STORAGE, source, default="BAND_SEQUENTIAL")
    data, offset = _pointer(label, label_path)
    mask = _mask(image.get("SAMPLE_BIT_MASK"))
    return ImageLayout(
        data_path=data, offset=offset, lines=lines, samples=samples, bands=bands,
        dtype=np.dtype(f"{order}{kind}{bits // 8}"), storage=_STORAGE[storage],
        prefix_bytes=_int(image, "LINE_PREFIX_BYTES", source, default=0, low=0),
        suffix_bytes=_int(image, "LINE_SUFFIX_BYTES", source, default=0, low=0),
        bit_mask=mask, bits=None if kind == "f" else (mask.bit_length() if mask else bits),
        source=source,
    )  # fmt: skip


def _vicar_layout(label: Label, path: Path) -> ImageLayout:
    source = str(path)
    fmt = _choice(label, "FORMAT", _VICAR_FORMATS, source)
    kind, size, order_key = _VICAR_FORMATS[fmt]
    # VICAR's defaults are the VAX's: LOW integers, VAX reals (which are not supported)
    order_value = _choice(label, order_key, _VICAR_ORDER, source, default="LOW")
    if order_key == "REALFMT":
        order_value = _choice(label, order_key, ("IEEE", "RIEEE"), source, default="VAX")
    _choice(label, "COMPRESS", ("NONE", ""), source, default="NONE")
    org = _choice(label, "ORG", ("BSQ", "BIL", "BIP"), source, default="BSQ")
    lblsize = _int(label, "LBLSIZE", source)
    lines, samples = _int(label, "NL", source), _int(label, "NS", source)
    bands = _int(label, "NB", source, default=1)
    nbb = _int(label, "NBB", source, default=0, low=0)
    n1 = bands if org == "BIP" else samples
    recsize = _int(label, "RECSIZE", source, default=nbb + n1 * size)
    suffix = recsize - nbb - n1 * size
    if suffix < 0:
        msg = f"{source}: RECSIZE: {recsize} bytes cannot hold NBB = {nbb} + {n1} {fmt} samples"
        raise DatasetError(msg)
    if org == "BIP" and (nbb or suffix):
        msg = f"{source}: ORG: BIP records with binary prefixes or padding are not supported"
        raise DatasetError(msg)
    offset = lblsize + recsize * _int(label, "NLB", source, default=0, low=0)
    image_data = label.find("IMAGE_DATA")
    mask = _mask(image_data.get("SAMPLE_BIT_MASK")) if image_data is not None else None
    return ImageLayout(
        data_path=path, offset=offset, lines=lines, samples=samples, bands=bands,
        dtype=np.dtype(f"{_VICAR_ORDER[order_value]}{kind}{size}"), storage=org,
        prefix_bytes=nbb, suffix_bytes=suffix, bit_mask=mask,
        bits=None if kind == "f" else (mask.bit_length() if mask else 8 * size), source=source,
    )  # fmt: skip


def image_layout(label: Label, label_path: str | os.PathLike[str]) -> ImageLayout:
    """The image layout a PDS3 or VICAR label describes.

    Parameters
    ----------
    label : Label
        From :func:`read_label`.
    label_path : str or path-like
        The file holding the label (pointers are resolved from it).

    Raises
    ------
    DatasetError
        If a key is missing or invalid, naming the file and the key.
    """
    p = Path(label_path)
    if label.syntax == "vicar":
        layout, keys = _vicar_layout(label, p), ("NL", "NS", "NB")
    else:
        layout, keys = _pds3_layout(label, p), ("LINES", "LINE_SAMPLES", "BANDS")
    _check_fits(layout, label, keys)
    return layout


def _check_fits(layout: ImageLayout, label: Label, keys: tuple[str, str, str]) -> None:
    """Refuse a layout that claims more bytes than its data file holds, naming the key.

    A label is checked against the file before anything is allocated: ``LINES = 99999999999``
    is refused here, not after an attempt to read 400 GB.
    """
    try:
        size = layout.data_path.stat().st_size
    except OSError as err:
        msg = f"{layout.data_path}: cannot read the file ({reason(err)})"
        raise DatasetError(msg) from err
    if layout.offset + layout.nbytes <= size:
        return
    image = label.find("IMAGE", kind="OBJECT") if label.syntax != "vicar" else None
    section = label if image is None else image
    holds = f"{layout.data_path.name} holds {size} bytes"
    for key, claim in zip(keys, (layout.lines, layout.samples, layout.bands), strict=True):
        if claim > size:  # one key alone claims more than the file: name it
            e = section.entry(key)
            where = f"{key} ({e.where})" if e is not None else key
            msg = f"{layout.source}: {where}: {claim} is more than the file can hold ({holds})"
            raise DatasetError(msg)
    msg = (
        f"{layout.source}: the image pointer: the image needs bytes {layout.offset} to "
        f"{layout.offset + layout.nbytes} of {layout.data_path.name}, which has {size} "
        f"(pointer past the end, or wrong {' / '.join(keys)} / sample size?)"
    )
    raise DatasetError(msg)


def read_pds3_image(path: str | os.PathLike[str]) -> NDArray[Any]:
    """Read the image of a PDS3 product, a detached label's data file or a VICAR file.

    Parameters
    ----------
    path : str or path-like
        ``.IMG`` with an attached label, ``.LBL`` (or its data file), or ``.VIC``.

    Returns
    -------
    ndarray
        (lines, samples) for a one-band image, else (bands, lines, samples), in native
        byte order; integer samples masked by ``SAMPLE_BIT_MASK`` (see the module notes).

    Raises
    ------
    DatasetError
        Naming the file and the key for a malformed label, an unsupported sample type or
        a pointer past the end of the file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> label = ("PDS_VERSION_ID = PDS3\\r\\nRECORD_BYTES = 256\\r\\n^IMAGE = 2\\r\\n"
    ...          "OBJECT = IMAGE\\r\\n LINES = 2\\r\\n LINE_SAMPLES = 3\\r\\n"
    ...          " SAMPLE_TYPE = MSB_UNSIGNED_INTEGER\\r\\n SAMPLE_BITS = 16\\r\\n"
    ...          "END_OBJECT = IMAGE\\r\\nEND\\r\\n")
    >>> data = np.arange(6, dtype=">u2").tobytes()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = pathlib.Path(tmp) / "x.IMG"
    ...     _ = p.write_bytes(label.encode().ljust(256) + data)
    ...     read_pds3_image(p).tolist()
    [[0, 1, 2], [3, 4, 5]]
    """
    label, label_path = read_label(path)
    return image_layout(label, label_path).read()
