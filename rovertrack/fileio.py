"""Small file helpers shared by the edges of the package: atomic writes and numeric CSV tables.

Every output file is written atomically (a temporary file in the same folder, then
``os.replace``) so that an interrupted run never leaves a half-written file that looks complete.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import DatasetError, ShapeError

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "read_csv_columns",
    "read_text",
    "write_csv_columns",
]


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename).

    The file gets the mode an ordinary ``open`` would give it (the old file's mode when it is
    replaced, else ``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if target.exists():
            mode = target.stat().st_mode & 0o7777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def read_text(path: str | os.PathLike[str], *, default_name: str | None = None) -> tuple[Path, str]:
    """The text of a UTF-8 file (a byte-order mark is dropped), and the path it was read from.

    With ``default_name``, a folder stands for the file of that name in it.

    Raises
    ------
    DatasetError
        Naming the file: missing, unreadable or not UTF-8.
    """
    p = Path(path)
    if default_name is not None and p.is_dir():
        p = p / default_name
    try:
        return p, p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        msg = f"{p}: cannot read: {err}"
        raise DatasetError(msg) from err


def read_csv_columns(path: str | os.PathLike[str], columns: Sequence[str]) -> NDArray[np.float64]:
    """Read the named numeric columns of a CSV file with a header row.

    Empty cells read as NaN. Extra columns are ignored.

    Returns
    -------
    (N, len(columns)) ndarray of float64

    Raises
    ------
    DatasetError
        Naming the file, and the line and column of a non-numeric cell, or the missing columns.
    """
    p, text = read_text(path)
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        msg = f"{p}: empty file, expected a header with columns {','.join(columns)}"
        raise DatasetError(msg)
    names = [h.strip() for h in header]
    missing = [c for c in columns if c not in names]
    if missing:
        msg = f"{p}: line 1: missing column(s) {','.join(missing)}; header is {','.join(names)}"
        raise DatasetError(msg)
    idx = [names.index(c) for c in columns]
    rows: list[list[float]] = []
    for lineno, row in enumerate(reader, start=2):
        if not row:  # a blank line; a row of empty cells is a row of missing values
            continue
        values = []
        for name, i in zip(columns, idx, strict=True):
            cell = row[i].strip() if i < len(row) else ""
            try:
                values.append(float(cell) if cell else math.nan)
            except ValueError as err:
                msg = f"{p}: line {lineno}: column {name}: expected a number, got {cell!r}"
                raise DatasetError(msg) from err
        rows.append(values)
    return np.array(rows, dtype=np.float64).reshape(-1, len(columns))


def write_csv_columns(
    path: str | os.PathLike[str], columns: Sequence[str], values: NDArray[np.float64]
) -> None:
    """Write a numeric table with a header atomically; NaN becomes an empty cell.

    Floats are written with ``repr`` so that they read back exactly.
    """
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        msg = f"values: expected shape (N, {len(columns)}), got {arr.shape}"
        raise ShapeError(msg)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in arr.tolist():
        writer.writerow(["" if math.isnan(x) else repr(x) for x in row])
    atomic_write_text(path, buf.getvalue())
