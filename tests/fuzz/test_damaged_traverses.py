"""A table of damaged traverses and output folders, each through the readers and the CLI.

Each damage is applied to a copy of the small traverse (tests/datasets). For every case:
``open_traverse`` returns or raises a RovertrackError; ``validate_traverse`` never raises and
names the expected problem (or is ok); ``rovertrack validate`` exits 0, 1 or 2 with no
traceback. Nothing may hang: FIFOs stand in for files, and each call runs under
:func:`tests.fuzz.bounded`. The output-folder cases give the writing commands an output
path they cannot write to and expect one ``error:`` line and exit 2.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.datasets.images import write_image
from rovertrack.errors import RovertrackError
from tests.datasets import HEIGHT, WIDTH, write_small_traverse
from tests.fuzz import bounded

CSV, YAML = "captures.csv", "traverse.yaml"
IMAGE, DEPTH = "images/mast_left/000000.png", "depth/mast_left/000000.tif"
MODEL = "cameras/mast_left.cahvor"


@pytest.fixture(scope="module")
def source() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield write_small_traverse(Path(tmp) / "t", frames=2)


def _replace(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, count))


def _cell(t: Path, line: int, column: str, value: str) -> None:
    lines = (t / CSV).read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    (t / CSV).write_text("\n".join(lines) + "\n")


def _repeat_row(t: Path, k: int) -> None:
    text = (t / CSV).read_text()
    (t / CSV).write_text(text + text.splitlines()[k] + "\n")


def _link(t: Path, rel: str, to: Path) -> None:
    (t / rel).unlink()
    (t / rel).symlink_to(to)


def _fifo(t: Path, rel: str) -> None:
    (t / rel).unlink()
    os.mkfifo(t / rel)


def _folder(t: Path, rel: str) -> None:
    (t / rel).unlink()
    (t / rel).mkdir()


def _truncate(t: Path, rel: str, keep: int = 40) -> None:
    (t / rel).write_bytes((t / rel).read_bytes()[:keep])


def _huge_label(t: Path) -> None:
    label = "PDS_VERSION_ID = PDS3\r\nRECORD_TYPE = FIXED_LENGTH\r\nRECORD_BYTES = 64\r\n"
    label += "^IMAGE = 3\r\nOBJECT = IMAGE\r\nLINES = 99999999999\r\nLINE_SAMPLES = 64\r\n"
    label += "SAMPLE_TYPE = MSB_UNSIGNED_INTEGER\r\nSAMPLE_BITS = 16\r\nBANDS = 1\r\n"
    label += "END_OBJECT = IMAGE\r\nEND\r\n"
    (t / "images/mast_left/big.IMG").write_bytes(label.encode().ljust(128) + bytes(64 * 2 * 8))
    _cell(t, 2, "image", "images/mast_left/big.IMG")


Damage = Callable[[Path], object]  # what it returns is ignored
# name, damage, what validate must say (None: ok), whether open_traverse must refuse it.
CASES: list[tuple[str, Damage, str | None, bool]] = [
    ("manifest missing", lambda t: (t / YAML).unlink(), "missing", True),
    ("manifest empty", lambda t: (t / YAML).write_text(""), YAML, True),
    ("manifest a FIFO", lambda t: _fifo(t, YAML), "named pipe", True),
    ("manifest a folder", lambda t: _folder(t, YAML), "cannot read", True),
    ("manifest a list", lambda t: (t / YAML).write_text("- 1\n- 2\n"), "expected a mapping", True),
    ("manifest bad YAML", lambda t: (t / YAML).write_text("a: [1\n"), "invalid YAML", True),
    ("manifest bits 99", lambda t: _replace(t / YAML, "bits: 12", "bits: 99"), "bits", True),
    ("table missing", lambda t: (t / CSV).unlink(), CSV, True),
    ("table a FIFO", lambda t: _fifo(t, CSV), "named pipe", True),
    ("table a folder", lambda t: _folder(t, CSV), CSV, True),
    ("table empty", lambda t: (t / CSV).write_text(""), "header", True),
    ("table not UTF-8", lambda t: (t / CSV).write_bytes(b"\xff\xfe\x00junk"), "cannot read", True),
    ("table cut mid-row", lambda t: _truncate(t, CSV, 900), "cells", True),
    ("table CRLF and BOM", lambda t: (t / CSV).write_bytes(
        b"\xef\xbb\xbf" + (t / CSV).read_bytes().replace(b"\n", b"\r\n")), None, False),
    ("repeated row", lambda t: _repeat_row(t, 1), "repeats line", True),
    ("40-digit frame", lambda t: _cell(t, 2, "frame", "9" * 40), "frame", True),
    ("frame 1e3", lambda t: _cell(t, 2, "frame", "1e3"), "frame", True),
    ("huge cell", lambda t: _cell(t, 2, "camera", "x" * 200_000), "field limit", True),
    ("times decrease", lambda t: _cell(t, 5, "time_ns", "-1"), "must increase", False),
    ("visible at u=9999", lambda t: _cell(t, 2, "target_u", "9999"), "outside the image", False),
    ("camera model a FIFO", lambda t: _fifo(t, MODEL), "named pipe", True),
    ("camera model missing", lambda t: (t / MODEL).unlink(), "mast_left.cahvor", True),
    ("camera model cut", lambda t: _truncate(t, MODEL, 60), "mast_left.cahvor", True),
    ("image missing", lambda t: (t / IMAGE).unlink(), "000000.png", False),
    ("image a FIFO", lambda t: _fifo(t, IMAGE), "not a regular file", False),
    ("image a folder", lambda t: _folder(t, IMAGE), "000000.png", False),
    ("image cut", lambda t: _truncate(t, IMAGE), "000000.png", False),
    ("image 8-bit for 12", lambda t: write_image(
        t / IMAGE, np.zeros((HEIGHT, WIDTH), np.uint8)), "too small", False),
    ("image over 12 bits", lambda t: write_image(
        t / IMAGE, np.full((HEIGHT, WIDTH), 65535, np.uint16)), "outside 0..4095", False),
    ("image wrong size", lambda t: write_image(
        t / IMAGE, np.zeros((5, 7), np.uint16)), "7x5 px", False),
    ("image label claims 1e11 lines", _huge_label, "big.IMG", False),
    ("image symlink loop", lambda t: _link(t, IMAGE, t / IMAGE), "cannot resolve", True),
    ("image symlink out", lambda t: _link(t, IMAGE, Path("/etc/hostname")),
     "outside the traverse folder", True),
    ("image path ..", lambda t: _cell(t, 2, "image", "../x.png"), "'..' is not allowed", True),
    ("depth cut", lambda t: _truncate(t, DEPTH), "000000.tif", False),
    ("depth a FIFO", lambda t: _fifo(t, DEPTH), "not a regular file", False),
    ("designation frame gone", lambda t: _replace(t / YAML, "frame: 0", "frame: 7"),
     "designation", True),
]  # fmt: skip


@pytest.mark.parametrize(
    ("name", "damage", "expected", "refused"), CASES, ids=[c[0] for c in CASES]
)
def test_damaged_traverse(
    source: Path,
    tmp_path: Path,
    name: str,
    damage: Damage,
    expected: str | None,
    refused: bool,
) -> None:
    t = Path(shutil.copytree(source, tmp_path / "t"))
    damage(t)
    try:
        opened: object = bounded(lambda: open_traverse(t))
    except RovertrackError as err:
        opened = err
        assert "\n" not in str(err), str(err)
    assert isinstance(opened, RovertrackError) == refused, f"{name}: {opened}"
    report = bounded(lambda: validate_traverse(t))
    text = report.format()
    if expected is None:
        assert report.ok, text
    else:
        assert not report.ok and expected in text, text
    res = bounded(lambda: CliRunner().invoke(cli, ["validate", str(t)]))
    assert res.exit_code in (1, 2) if expected else res.exit_code == 0, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.output
    assert "Traceback" not in res.output


# ------------------------------------------------------------------------------ output folders
def _a_folder(tmp: Path) -> Path:
    (tmp / "dir.csv").mkdir()
    (tmp / "dir.cahvor").mkdir()  # what convert is given
    return tmp / "dir.csv"


def _under_a_file(tmp: Path) -> Path:
    (tmp / "afile").write_text("x")
    return tmp / "afile" / "out.csv"


OUTPUTS: list[tuple[str, Callable[[Path], Path]]] = [
    ("output under a file", _under_a_file),
    ("output in a missing folder", lambda tmp: tmp / "no" / "such" / "out.csv"),
    ("output is a folder", _a_folder),
]


@pytest.mark.parametrize(("name", "where"), OUTPUTS, ids=[o[0] for o in OUTPUTS])
@pytest.mark.parametrize("command", ["convert", "project", "unproject"])
def test_unwritable_outputs(
    source: Path, tmp_path: Path, name: str, where: Callable[[Path], Path], command: str
) -> None:
    out = where(tmp_path)
    model = str(source / MODEL)
    (tmp_path / "p.csv").write_text("x,y,z\n0.5,0.2,3.0\n")
    (tmp_path / "px.csv").write_text("u,v\n10,12\n")
    points, pixels = str(tmp_path / "p.csv"), str(tmp_path / "px.csv")
    args = {
        "convert": ["calib", "convert", model, str(out.with_suffix(".cahvor"))],
        "project": ["calib", "project", model, "--points", points, "--out", str(out)],
        "unproject": ["calib", "unproject", model, "--pixels", pixels, "--out", str(out)],
    }[command]
    if name == "output in a missing folder" and command == "convert":
        pytest.skip("convert makes missing folders")
    res = bounded(lambda: CliRunner().invoke(cli, args))
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    # Ours: one "error:" line; click's own (a folder where --out wants a file): usage + Error.
    assert (len(lines) == 1 and lines[0].startswith("error: ")) or (
        lines[0].startswith("Usage:") and lines[-1].startswith("Error: ")
    ), res.output
    assert "Traceback" not in res.output


def _name_taken(tmp: Path) -> Path:
    (tmp / "out").mkdir()
    (tmp / "out" / "t").write_text("x")  # where the traverse's folder would go
    return tmp / "out"


RUN_OUTPUTS: list[tuple[str, Callable[[Path], Path], str]] = [
    ("OUT a file", lambda tmp: _under_a_file(tmp).parent, "is a file"),
    ("OUT under a file", lambda tmp: _under_a_file(tmp).parent / "sub", "not a folder"),
    ("OUT/NAME a file", _name_taken, "in the way"),
]


@pytest.mark.parametrize(("name", "where", "says"), RUN_OUTPUTS, ids=[o[0] for o in RUN_OUTPUTS])
def test_run_into_unwritable_outputs(
    source: Path, tmp_path: Path, name: str, where: Callable[[Path], Path], says: str
) -> None:
    import subprocess
    import sys

    t = Path(shutil.copytree(source, tmp_path / "t"))
    out = where(tmp_path)
    cmd = [sys.executable, "-m", "rovertrack.cli.main", "run", str(t), "-o", str(out), "--quiet"]
    repo = Path(__file__).resolve().parents[2]
    # TimeoutExpired here is a hang (a guard, not a speed measurement).
    res = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and says in res.stderr, res.stderr
    assert res.stderr.strip().splitlines()[-1].lower().startswith("error: "), res.stderr
