"""Tests of rovertrack.fileio: atomic writes, output errors, input opening, numeric CSV tables."""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rovertrack.fileio as fileio
from rovertrack.errors import ConfigError, DatasetError, OutputError, ShapeError
from rovertrack.fileio import (
    atomic_output,
    atomic_write_bytes,
    atomic_write_text,
    ensure_dir,
    open_input,
    read_bytes,
    read_csv_columns,
    read_text,
    write_csv_columns,
)


def test_atomic_write_gives_an_ordinary_mode_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    atomic_write_text(target, "one")
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask
    target.chmod(0o640)
    atomic_write_text(target, "two")
    assert target.read_text() == "two"
    assert target.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    atomic_write_text(target, "old")
    with pytest.raises(ShapeError):
        write_csv_columns(target, ["u", "v"], np.zeros((3, 3)))
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_csv_round_trip_is_exact_with_missing_values(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    values = rng.normal(size=(20, 2)) * 1e3
    values[3] = np.nan
    values[7, 1] = np.nan
    path = tmp_path / "t.csv"
    write_csv_columns(path, ["u", "v"], values)
    back = read_csv_columns(path, ["v", "u"])
    np.testing.assert_array_equal(back[:, ::-1], values)  # exact, NaN rows kept in place


def test_csv_errors_name_file_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("x,y\n1,2\n3,abc\n")
    with pytest.raises(
        DatasetError, match=r"p\.csv: line 3: column y: expected a number, got 'abc'"
    ):
        read_csv_columns(path, ["x", "y"])
    with pytest.raises(DatasetError, match=r"missing column\(s\) z"):
        read_csv_columns(path, ["x", "z"])
    path.write_text("")
    with pytest.raises(DatasetError, match="empty file"):
        read_csv_columns(path, ["x"])
    with pytest.raises(DatasetError, match="cannot read"):
        read_csv_columns(tmp_path / "missing.csv", ["x"])


def test_csv_rows_with_too_few_or_too_many_cells_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("x,y,z\n1,2,3\n4,5\n")  # 2 of 3 cells used to read as (4, 5, NaN)
    with pytest.raises(DatasetError, match=r"p\.csv: line 3: expected 3 cells \(x,y,z\), got 2"):
        read_csv_columns(path, ["x", "y", "z"])
    path.write_text("x,y\n1,2,3\n")
    with pytest.raises(DatasetError, match=r"p\.csv: line 2: expected 2 cells \(x,y\), got 3"):
        read_csv_columns(path, ["x", "y"])
    path.write_text("x,y\n1,2\n\n,\n")  # a blank line is skipped, empty cells are NaN
    np.testing.assert_array_equal(read_csv_columns(path, ["x", "y"]), [[1, 2], [np.nan, np.nan]])
    path.write_text('x,y\n1,2\n"' + "9" * 200_000 + '",1\n')  # over csv's field limit
    with pytest.raises(DatasetError, match=r"p\.csv: line \d+: malformed CSV"):
        read_csv_columns(path, ["x", "y"])


# ------------------------------------------------------------------------------ outputs
def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_missing_folder_or_a_file_in_the_way_names_the_target(tmp_path: Path) -> None:
    with pytest.raises(
        OutputError, match=r"^\S*/no/o\.csv: cannot write the file \(no such folder"
    ):
        atomic_write_text(tmp_path / "no" / "o.csv", "x")
    (tmp_path / "afile").write_text("")
    with pytest.raises(OutputError, match=r"afile/o\.csv: cannot write the file \(\S*afile is not"):
        atomic_write_text(tmp_path / "afile" / "o.csv", "x")
    (tmp_path / "dir.csv").mkdir()
    with pytest.raises(OutputError, match=r"dir\.csv: cannot write the file \(a folder of that"):
        atomic_write_text(tmp_path / "dir.csv", "x")
    with pytest.raises(OutputError, match=r"^/proc/o\.csv: cannot write the file \("):
        atomic_write_text("/proc/o.csv", "x")  # a read-only file system, even for root
    assert _names(tmp_path) == ["afile", "dir.csv"]


@pytest.mark.parametrize(
    ("where", "code", "words"),
    [("fsync", errno.ENOSPC, "No space left on device"), ("replace", errno.EACCES, "Permission")],
)
def test_a_full_disk_or_a_refused_rename_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str, code: int, words: str
) -> None:
    target = tmp_path / "o.csv"
    atomic_write_text(target, "old")

    def broken(*args: Any) -> None:
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(fileio.os, where, broken)
    with pytest.raises(OutputError, match=rf"^{tmp_path}/o\.csv: cannot write the file \({words}"):
        atomic_write_bytes(target, b"new")
    monkeypatch.undo()
    assert target.read_text() == "old" and _names(tmp_path) == ["o.csv"]  # no .tmp left


def test_a_read_only_folder_is_refused_up_front(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def read_only(*args: Any, **kwargs: Any) -> None:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    assert ensure_dir(tmp_path / "a" / "b", probe=True) == tmp_path / "a" / "b"
    assert _names(tmp_path / "a" / "b") == []  # the probe leaves nothing
    monkeypatch.setattr(fileio.tempfile, "mkstemp", read_only)
    with pytest.raises(OutputError, match=r"a/b: cannot write in the folder \(Read-only file"):
        ensure_dir(tmp_path / "a" / "b", probe=True)
    with pytest.raises(OutputError, match=r"o\.csv: cannot write the file \(Read-only file"):
        atomic_write_text(tmp_path / "o.csv", "x")


def test_ensure_dir_names_what_is_in_the_way(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match=r"/f: cannot create the folder \(a file of that name"):
        ensure_dir(tmp_path / "f")
    with pytest.raises(OutputError, match=r"f/out: cannot create the folder \(\S*/f is not a"):
        ensure_dir(tmp_path / "f" / "out")
    atomic_write_text(tmp_path / "new" / "deep" / "o.txt", "x", make_parents=True)
    assert (tmp_path / "new" / "deep" / "o.txt").read_text() == "x"


def test_atomic_output_removes_its_temporary_on_any_exit(tmp_path: Path) -> None:
    target = tmp_path / "v.mp4"
    with atomic_output(target, suffix=".mp4") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".v.mp4.")
        tmp.write_bytes(b"video")
    assert target.read_bytes() == b"video" and _names(tmp_path) == ["v.mp4"]
    for exc in (KeyboardInterrupt, SystemExit, RuntimeError):
        with pytest.raises(exc), atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            raise exc
        assert target.read_bytes() == b"video" and _names(tmp_path) == ["v.mp4"]
    broken = pytest.raises(OutputError, match=r"v\.mp4: cannot write the file \(Broken pipe\)")
    with broken, atomic_output(target):  # an encoder's own OSError (ffmpeg's pipe closed)
        raise BrokenPipeError(errno.EPIPE, "Broken pipe\n\nFFMPEG COMMAND: ...")


# ------------------------------------------------------------------------------ inputs
def _without_hanging(fn: Callable[[], Any], fifo: Path) -> Any:
    """``fn()``, failing (not hanging) if it blocks on ``fifo``: after 10 s a writer opens and
    closes the FIFO, which releases a blocked reader with end-of-file."""
    out: dict[str, Any] = {}

    def call() -> None:
        try:
            out["value"] = fn()
        except BaseException as err:
            out["error"] = err

    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(10)
    if t.is_alive():
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        t.join(10)
        pytest.fail(f"blocked on the FIFO {fifo}")
    if "error" in out:
        raise out["error"]
    return out.get("value")


def test_fifos_devices_and_folders_are_refused_before_reading(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match=r"not a regular file: a named pipe \(FIFO\)"):
        _without_hanging(lambda: open_input(fifo), fifo)
    with pytest.raises(DatasetError, match=r"pipe\.yaml: cannot read the file \(not a regular"):
        _without_hanging(lambda: read_bytes(fifo), fifo)
    with pytest.raises(ConfigError, match=r"pipe\.yaml: cannot read the parameter file \(not a"):
        _without_hanging(
            lambda: read_text(fifo, error=ConfigError, what="the parameter file"), fifo
        )
    with pytest.raises(
        DatasetError, match=r"null: cannot read the file \(not a regular file: a char"
    ):
        read_bytes("/dev/null")
    with pytest.raises(DatasetError, match=r"cannot read the file \(not a regular file: a folder"):
        read_bytes(tmp_path)
    with pytest.raises(DatasetError, match=r"missing: cannot read the file \(No such file"):
        read_bytes(tmp_path / "missing")


def test_regular_files_are_read_whole_or_up_to_a_limit(tmp_path: Path) -> None:
    path = tmp_path / "t.txt"
    path.write_bytes("\ufeffcafé".encode())
    assert read_text(path) == (path, "café")  # the byte-order mark is dropped
    assert read_text(tmp_path, default_name="t.txt")[1] == "café"
    assert read_bytes(path, limit=100) == path.read_bytes()
    with pytest.raises(DatasetError, match=r"t\.txt: more than the 3 bytes the file may have"):
        read_bytes(path, limit=3)
    path.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(DatasetError, match=r"t\.txt: cannot read the file \(not UTF-8 text"):
        read_text(path)
    with open_input(path) as fh:
        assert fh.read() == b"\xff\xfe\x00"  # an ordinary blocking file object
