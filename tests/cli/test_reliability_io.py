"""Hostile inputs and unusable outputs on the command line: one line and exit 2, never a
traceback, a hang or a silent acceptance (issue 26: FIFOs, read-only or misplaced output
folders, a full disk, SIGTERM mid-write, labels claiming more than their file, numbers)."""

from __future__ import annotations

import csv
import errno
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

import rovertrack.fileio as fileio
from rovertrack.calib.io import read_camera_model, write_camera_model
from rovertrack.cli.main import EXIT_TERMINATED, cli
from rovertrack.datasets import open_traverse
from rovertrack.datasets.pds3_image import read_pds3_image
from rovertrack.errors import DatasetError
from rovertrack.sim.rover import navcam_model
from tests.datasets.test_pds3_image import write_img

TIMEOUT_S = 10  # every case ends well within this, or it hung


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reliability_io") / "small"
    res = CliRunner().invoke(cli, ["simulate", str(out), "--preset", "small", "-q"])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture
def model(tmp_path: Path) -> Path:
    path = tmp_path / "navcam.cahvor"
    write_camera_model(navcam_model(), path)
    return path


def one_error_line(res: Result, *parts: str) -> str:
    """The single ``error: ...`` line of an exit-2 result, containing every part."""
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.output and ".tmp" not in lines[0]
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


def rovertrack(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """The real command line in a child process, killed (and the test failed) if it hangs."""
    cmd = [sys.executable, "-m", "rovertrack.cli.main", *map(str, args)]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, cwd=cwd)
    except subprocess.TimeoutExpired:
        pytest.fail(f"hung for {TIMEOUT_S} s: rovertrack {' '.join(map(str, args))}")


def fifo_in_place_of(path: Path) -> Path:
    path.unlink(missing_ok=True)
    os.mkfifo(path)
    return path


# ------------------------------------------------------------------------------ outputs
@pytest.mark.parametrize("command", ["project", "unproject"])
def test_calib_outputs_that_cannot_be_written(model: Path, tmp_path: Path, command: str) -> None:
    table = tmp_path / "in.csv"
    table.write_text("x,y,z\n0.1,0.2,3\n" if command == "project" else "u,v\n10,20\n")
    opt = "--points" if command == "project" else "--pixels"
    (tmp_path / "afile").write_text("")
    for out, why in [
        (tmp_path / "missing" / "o.csv", f"(no such folder {tmp_path / 'missing'})"),
        (tmp_path / "afile" / "o.csv", f"({tmp_path / 'afile'} is not a folder)"),
        (Path("/proc/o.csv"), "cannot write the file ("),
    ]:
        args = ["calib", command, str(model), opt, str(table), "--out", str(out)]
        res = CliRunner().invoke(cli, args)
        one_error_line(res, f"{out}: cannot write the file", why)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "in.csv", "navcam.cahvor"]


def test_a_full_disk_is_one_line_and_leaves_nothing(
    model: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "p.csv").write_text("x,y,z\n0.1,0.2,3\n")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fileio.os, "fsync", full)
    out = tmp_path / "o.csv"
    args = ["calib", "project", str(model), "--points", str(tmp_path / "p.csv"), "--out", str(out)]
    res = CliRunner().invoke(cli, args)
    one_error_line(res, f"{out}: cannot write the file (No space left on device)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["navcam.cahvor", "p.csv"]


def test_run_refuses_an_unusable_output_folder_before_any_work(
    traverse: Path, tmp_path: Path
) -> None:
    (tmp_path / "afile").write_text("")
    res = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(tmp_path / "afile" / "o")])
    one_error_line(res, "afile/o: cannot create the folder", "afile is not a folder")
    res = CliRunner().invoke(cli, ["run", str(traverse), "-o", "/proc/rovertrack-out"])
    one_error_line(res, "/proc/rovertrack-out")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "small").write_text("")  # OUT/NAME is a file
    res = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(tmp_path / "out"), "-q"])
    one_error_line(res, f"{tmp_path / 'out' / 'small'}: a file of that name is in the way")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["small"]  # no work done


def test_track_refuses_an_unusable_output_folder_before_any_work(
    traverse: Path, tmp_path: Path
) -> None:
    (tmp_path / "afile").write_text("")
    res = CliRunner().invoke(cli, ["track", str(traverse), "-o", str(tmp_path / "afile" / "x")])
    one_error_line(res, "afile/x: cannot create the folder", "is not a folder")
    res = CliRunner().invoke(cli, ["simulate", str(tmp_path / "afile" / "t"), "--preset", "small"])
    one_error_line(res, "afile/t: cannot create the folder")


def test_sigterm_mid_write_removes_the_temporary_file(model: Path, tmp_path: Path) -> None:
    """The CLI entry turns SIGTERM into SystemExit(143), so the writer's cleanup runs."""
    (tmp_path / "p.csv").write_text("x,y,z\n0.1,0.2,3\n")
    out = tmp_path / "o.csv"
    script = textwrap.dedent(
        f"""
        import os, signal, sys
        real_fsync = os.fsync
        def fsync_then_sigterm(fd):  # the signal arrives while the temporary file is open
            os.kill(os.getpid(), signal.SIGTERM)
            real_fsync(fd)
        os.fsync = fsync_then_sigterm
        sys.argv = ["rovertrack", "calib", "project", {str(model)!r}, "--points",
                    {str(tmp_path / "p.csv")!r}, "--out", {str(out)!r}]
        from rovertrack.cli.main import main
        main()
        """
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=30
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the child did not end after SIGTERM")
    assert proc.returncode == EXIT_TERMINATED, proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["navcam.cahvor", "p.csv"]


# ------------------------------------------------------------------------------ inputs
def test_fifos_are_refused_not_waited_on(traverse: Path, tmp_path: Path) -> None:
    show = rovertrack("calib", "show", fifo_in_place_of(tmp_path / "cam.cahvor"))
    assert show.returncode == 2 and "not a regular file: a named pipe" in show.stderr
    params = rovertrack("track", traverse, "-o", tmp_path / "o", "--params", show.args[-1])
    assert params.returncode == 2 and "parameter file (not a regular file" in params.stderr
    for rel, words in [
        ("captures.csv", "captures.csv: cannot read the file (not a regular file"),
        ("cameras/mast_left.cahvor", "mast_left.cahvor: cannot read the file (not a regular"),
        ("traverse.yaml", "not a traverse (traverse.yaml is not a regular file)"),
    ]:
        copy = tmp_path / rel.replace("/", "_")
        shutil.copytree(traverse, copy)
        fifo_in_place_of(copy / rel)
        res = rovertrack("validate", copy)
        assert res.returncode in (1, 2) and words in res.stdout + res.stderr, res
        assert "Traceback" not in res.stderr


def test_a_calib_row_with_missing_cells_is_refused(model: Path, tmp_path: Path) -> None:
    (tmp_path / "p.csv").write_text("x,y,z\n0.1,0.2,3\n0.1,0.2\n")
    out = tmp_path / "o.csv"
    args = ["calib", "project", str(model), "--points", str(tmp_path / "p.csv"), "--out", str(out)]
    one_error_line(CliRunner().invoke(cli, args), "p.csv: line 3: expected 3 cells", "got 2")
    assert not out.exists()


def _edit_cell(path: Path, line: int, column: str, value: str) -> None:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    rows[line - 1][rows[0].index(column)] = value
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def test_a_frame_number_beyond_int64_is_refused(traverse: Path, tmp_path: Path) -> None:
    copy = tmp_path / "t"
    shutil.copytree(traverse, copy)
    _edit_cell(copy / "captures.csv", 4, "frame", "1" * 40)
    res = CliRunner().invoke(cli, ["validate", str(copy)])
    assert res.exit_code == 1
    assert "captures.csv: line 4: frame: expected an integer in [-2**63, 2**63 - 1]" in res.stdout
    with pytest.raises(DatasetError, match=rf"^{copy}/captures\.csv: line 4: frame: expected"):
        open_traverse(copy)  # the message names the traverse (a run may open several)


def test_labels_claiming_more_than_their_file_holds(tmp_path: Path) -> None:
    img = write_img(tmp_path / "big.IMG", np.zeros((1, 4, 4)), "UNSIGNED_INTEGER", 8)
    for key in ("LINES", "LINE_SAMPLES", "BANDS"):
        text = img.read_bytes().replace(f"{key} = 4".encode(), f"{key} = 99999999999".encode())
        text = text.replace(b"BANDS = 1", b"BANDS = 99999999999") if key == "BANDS" else text
        bad = tmp_path / f"{key}.IMG"
        bad.write_bytes(text)
        size = bad.stat().st_size
        pattern = rf"{key}\.IMG: {key} \(line \d+\): 99999999999 is more than the file can hold"
        with pytest.raises(DatasetError, match=pattern + rf" \({key}\.IMG holds {size} bytes\)"):
            read_pds3_image(bad)
    # a camera model's label claiming an absurd image size
    lbl = tmp_path / "m.LBL"
    write_camera_model(navcam_model(), lbl)
    label = re.sub(r"(?m)^(\s*LINES\s*=\s*)\d+", r"\g<1>99999999999", lbl.read_text())
    assert "99999999999" in label
    lbl.write_text(label)
    res = CliRunner().invoke(cli, ["calib", "show", str(lbl)])
    one_error_line(res, "m.LBL: LINES", "expected at most 1048576 pixels, got 99999999999")


# ------------------------------------------------------------------------------ messages
def test_numbers_as_python_writes_them_and_ranges_named(traverse: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(
        cli, ["track", str(traverse), "-o", str(tmp_path / "o"), "--set", "ncc_min_score=1e12"]
    )
    one_error_line(res, "ncc_min_score: expected a number in (-1, 1), got 1000000000000.0")
    res = CliRunner().invoke(
        cli,
        ["track", str(traverse), "-o", str(tmp_path / "o"), "--set", "ncc_min_score=6e-1", "-q"],
    )
    assert res.exit_code == 0, res.output
    assert '"ncc_min_score": 0.6' in (tmp_path / "o" / "params.json").read_text()


def test_a_designation_outside_the_image_says_the_pixel_and_the_size(
    traverse: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "t"
    shutil.copytree(traverse, copy)
    text = (copy / "traverse.yaml").read_text()
    start = text.index("  pixel: [", text.index("designation:"))
    end = text.index("\n", start)
    (copy / "traverse.yaml").write_text(text[:start] + "  pixel: [9999.0, 100.0]" + text[end:])
    res = CliRunner().invoke(cli, ["track", str(copy), "-o", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 1
    w, h = read_camera_model(copy / "cameras" / "mast_left.cahvor").image_size
    assert f"(9999, 100) is outside the {w}x{h} image of mast_left" in res.stderr
    assert "designation.pixel" in res.stderr and "designation_failed:none\n" not in res.stderr


def test_no_python_keyword_hints_in_messages(tmp_path: Path, traverse: Path) -> None:
    target = tmp_path / "t"
    target.mkdir()
    (target / "x").write_text("")
    res = CliRunner().invoke(cli, ["simulate", str(target), "--preset", "small", "-q"])
    assert res.exit_code == 2 and "pass overwrite=True" not in res.stderr, res.stderr
    copy = tmp_path / "t2"
    shutil.copytree(traverse, copy)
    res = CliRunner().invoke(cli, ["simulate", str(copy), "--preset", "small", "-q"])
    one_error_line(res, "not empty; --overwrite")


def test_empty_pan_angles_name_the_file_and_line(traverse: Path, tmp_path: Path) -> None:
    copy = tmp_path / "t"
    shutil.copytree(traverse, copy)
    for column in ("pan_measured_rad", "pan_commanded_rad"):
        _edit_cell(copy / "captures.csv", 6, column, "")
    res = CliRunner().invoke(cli, ["track", str(copy), "-o", str(tmp_path / "o"), "-q"])
    one_error_line(res, f"{copy / 'captures.csv'}: line 6 (frame ", "no pan angle")
    assert "joints['pan']" not in res.stderr
