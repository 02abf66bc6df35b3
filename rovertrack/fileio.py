"""Small file helpers shared by the edges of the package: outputs, inputs and numeric CSV tables.

Every output file is written atomically (a temporary file in the same folder, then
``os.replace``) so that an interrupted run never leaves a half-written file that looks complete;
an operating-system error (a missing or read-only folder, a full disk) becomes an
:class:`~rovertrack.errors.OutputError` naming the file meant (never the temporary one) and why.
Every input is opened through :func:`open_input`, which refuses what is not a regular file (a
FIFO, a device, a folder) before reading, so that no command waits forever on a named pipe.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import math
import os
import stat
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import DatasetError, OutputError, RovertrackError, ShapeError

__all__ = [
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "ensure_dir",
    "open_input",
    "read_bytes",
    "read_csv_columns",
    "read_text",
    "reason",
    "write_csv_columns",
]

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a named pipe (FIFO)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def reason(err: OSError) -> str:
    """The operating system's words for ``err`` (``strerror``), without the file name."""
    return err.strerror or str(err)


def _kind(mode: int) -> str:
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


# ------------------------------------------------------------------------------ outputs
def _output_reason(target: Path, err: OSError) -> str:
    """Why ``target`` cannot be written, in words that name the folder when it is at fault."""
    parent = target.parent
    if isinstance(err, FileNotFoundError | NotADirectoryError):
        for folder in (parent, *parent.parents):
            if folder.is_dir():
                if folder != parent:
                    return f"no such folder {parent}"
                break
            if folder.exists() or folder.is_symlink():
                return f"{folder} is not a folder"
    if isinstance(err, IsADirectoryError) or target.is_dir():
        return "a folder of that name is in the way"
    return reason(err)


def ensure_dir(path: str | os.PathLike[str], *, probe: bool = False) -> Path:
    """Create the folder ``path`` (and its parents) if missing; with ``probe``, check that a
    file can be created in it (a read-only folder or file system fails here, before any work).

    Raises
    ------
    OutputError
        ``"<path>: cannot create the folder (<reason>)"`` or ``"<path>: cannot write in the
        folder (<reason>)"``.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError as err:  # exist_ok only forgives a folder
        msg = f"{p}: cannot create the folder (a file of that name is in the way)"
        raise OutputError(msg) from err
    except OSError as err:
        why = _output_reason(p / "x", err) if isinstance(err, NotADirectoryError) else reason(err)
        msg = f"{p}: cannot create the folder ({why})"
        raise OutputError(msg) from err
    if probe:
        try:
            fd, tmp = tempfile.mkstemp(prefix=".rovertrack-probe.", suffix=".tmp", dir=p)
            os.close(fd)
            os.unlink(tmp)
        except OSError as err:
            msg = f"{p}: cannot write in the folder ({reason(err)})"
            raise OutputError(msg) from err
    return p


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str], *, suffix: str = ".tmp", make_parents: bool = False
) -> Iterator[Path]:
    """A temporary file beside ``path`` to write (by name: an encoder such as ffmpeg), which
    becomes ``path`` when the block ends without an error and is removed otherwise.

    The file gets the mode an ordinary ``open`` would give it (the old file's mode when it is
    replaced, else ``0o666`` less the umask), not ``mkstemp``'s private ``0o600``. The
    temporary file is removed whatever stops the block (an error, Ctrl-C, SIGTERM through the
    command line's handler). ``make_parents`` creates missing folders first.

    Raises
    ------
    OutputError
        ``"<path>: cannot write the file (<reason>)"`` for an :class:`OSError` in the block or
        in the rename: a missing or read-only folder, a full disk, a folder in the way; the
        old file, if any, is left as it was.
    """
    target = Path(path)
    if make_parents:
        ensure_dir(target.parent)
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
        os.close(fd)
        yield Path(tmp)
        if target.exists():
            mode = target.stat().st_mode & 0o7777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, target)
        tmp = None
    except OSError as err:
        why = _output_reason(target, err).strip().splitlines()[0]
        msg = f"{target}: cannot write the file ({why})"
        raise OutputError(msg) from err
    finally:  # also on KeyboardInterrupt / SystemExit
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, make_parents: bool = False
) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, synced, then
    renamed: :func:`atomic_output`).

    Raises
    ------
    OutputError
        ``"<path>: cannot write the file (<reason>)"``; the old file, if any, is kept.
    """
    with atomic_output(path, make_parents=make_parents) as tmp, tmp.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(
    path: str | os.PathLike[str], text: str, *, make_parents: bool = False
) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"), make_parents=make_parents)


# ------------------------------------------------------------------------------ inputs
def open_input(path: str | os.PathLike[str]) -> BinaryIO:
    """Open a regular file for binary reading; refuse anything else before reading a byte.

    The file is opened without blocking (a FIFO with no writer would otherwise wait forever)
    and checked with ``fstat`` on the open descriptor, so nothing can be swapped in between.

    Raises
    ------
    OSError
        As ``open`` raises it (missing, unreadable), or with ``strerror`` ``"not a regular
        file: a named pipe (FIFO)"`` (a device, a socket; ``EISDIR`` for a folder), so that
        callers keep turning it into their own one-line error.
    """
    p = os.fspath(path)
    nonblock = getattr(os, "O_NONBLOCK", 0)  # POSIX; elsewhere the fstat check still refuses
    fd = os.open(
        p, os.O_RDONLY | nonblock | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    )
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            code = errno.EISDIR if stat.S_ISDIR(mode) else errno.EINVAL
            raise OSError(code, f"not a regular file: {_kind(mode)}", p)
        if nonblock:
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(
    path: str | os.PathLike[str],
    *,
    limit: int | None = None,
    error: type[RovertrackError] = DatasetError,
    what: str = "the file",
) -> bytes:
    """The bytes of a regular file (:func:`open_input`), at most ``limit`` of them.

    Raises
    ------
    RovertrackError
        Of class ``error``: ``"<path>: cannot read <what> (<reason>)"``, or ``"<path>: <n>
        bytes: more than the <limit> bytes <what> may have"``.
    """
    try:
        with open_input(path) as fh:
            data = fh.read() if limit is None else fh.read(limit + 1)
    except OSError as err:
        msg = f"{path}: cannot read {what} ({reason(err)})"
        raise error(msg) from err
    if limit is not None and len(data) > limit:
        msg = f"{path}: more than the {limit} bytes {what} may have"
        raise error(msg)
    return data


def read_text(
    path: str | os.PathLike[str],
    *,
    default_name: str | None = None,
    error: type[RovertrackError] = DatasetError,
    what: str = "the file",
) -> tuple[Path, str]:
    """The text of a UTF-8 file (a byte-order mark is dropped), and the path it was read from.

    With ``default_name``, a folder stands for the file of that name in it. Only a regular
    file is read (:func:`open_input`).

    Raises
    ------
    RovertrackError
        Of class ``error`` (:class:`DatasetError` by default), naming the file: missing,
        not a regular file, unreadable or not UTF-8.
    """
    p = Path(path)
    if default_name is not None and p.is_dir():
        p = p / default_name
    data = read_bytes(p, error=error, what=what)
    try:
        return p, data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        msg = f"{p}: cannot read {what} (not UTF-8 text: byte {err.start})"
        raise error(msg) from err


def read_csv_columns(path: str | os.PathLike[str], columns: Sequence[str]) -> NDArray[np.float64]:
    """Read the named numeric columns of a CSV file with a header row.

    Empty cells read as NaN. Extra columns are ignored; every row has as many cells as the
    header (a short or long row is refused, not padded).

    Returns
    -------
    (N, len(columns)) ndarray of float64

    Raises
    ------
    DatasetError
        Naming the file, and the line and column of a non-numeric cell, the line of a row
        with too few or too many cells, or the missing columns.
    """
    p, text = read_text(path)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        return _csv_rows(p, reader, columns)
    except csv.Error as err:
        msg = f"{p}: line {reader.line_num}: malformed CSV: {err}"
        raise DatasetError(msg) from err


def _csv_rows(p: Path, reader: Any, columns: Sequence[str]) -> NDArray[np.float64]:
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
    for row in reader:
        lineno = reader.line_num
        if not row or (len(row) == 1 and not row[0].strip() and len(names) > 1):
            continue  # a blank line; a row of empty cells is a row of missing values
        if len(row) != len(names):
            what = f"{len(names)} cells ({','.join(names)})"
            msg = f"{p}: line {lineno}: expected {what}, got {len(row)}"
            raise DatasetError(msg)
        values = []
        for name, i in zip(columns, idx, strict=True):
            cell = row[i].strip()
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
