"""Tests of rovertrack.fileio: atomic writes and numeric CSV tables."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from rovertrack.errors import DatasetError, ShapeError
from rovertrack.fileio import atomic_write_text, read_csv_columns, write_csv_columns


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
