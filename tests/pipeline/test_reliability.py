"""``rovertrack run`` against damaged inputs and outputs (issue 26): what ``validate`` rejects is
refused with its message or listed with exit 1; resume keyed by content; a failed rerun keeps
the previous complete output; summaries merge; a killed rerun then ``--resume``."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import validate_traverse
from rovertrack.datasets.images import read_image, write_image
from rovertrack.errors import DatasetError
from rovertrack.pipeline.batch import run_batch
from rovertrack.pipeline.outdir import partial_path
from rovertrack.pipeline.traverse_run import run_traverse
from rovertrack.results.frames import read_frames, timing_columns
from tests.pipeline.conftest import copy_traverse, kill_after_overlays

Rows = list[dict[str, str]]


def _edit_captures(tr: Path, edit: Callable[[Rows], None]) -> None:
    text = (tr / "captures.csv").read_text()
    reader = csv.DictReader(io.StringIO(text))
    rows = list(reader)
    edit(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(reader.fieldnames or []), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (tr / "captures.csv").write_text(buf.getvalue())


def _row(rows: Rows, frame: int, camera: str) -> dict[str, str]:
    return next(r for r in rows if r["frame"] == str(frame) and r["camera"] == camera)


def _run(tr: Path, out: Path, *extra: str) -> Any:
    return CliRunner().invoke(cli, ["run", str(tr), "-o", str(out), "-q", *extra])


def _files(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _stable_rows(folder: Path) -> list[dict[str, Any]]:
    drop = set(timing_columns())
    return [{k: v for k, v in r.items() if k not in drop} for r in read_frames(folder)]


@pytest.fixture(scope="module")
def reference(small_traverse: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete run of the small traverse."""
    out = tmp_path_factory.mktemp("reliability") / "small"
    assert run_traverse(small_traverse, out).status == "ok"
    return out


# ------------------------------------------------------------------ refused before any work
def _visible_far_outside(rows: Rows) -> None:
    _row(rows, 3, "mast_left")["target_u"] = "9999"


def _times_decrease(rows: Rows) -> None:
    t1 = int(_row(rows, 1, "mast_left")["time_ns"])
    for r in rows:
        if r["frame"] == "3":
            r["time_ns"] = str(t1 + 1)  # after frame 1, before frame 2


def _no_pan_angle(rows: Rows) -> None:
    _row(rows, 2, "mast_left").update(pan_measured_rad="", pan_commanded_rad="")


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (_visible_far_outside, "'visible' but the target pixel [9999.0"),
        (_times_decrease, "must increase"),
        (_no_pan_angle, "line 6 (frame 2, mast_left): no pan angle"),
    ],
)
def test_run_refuses_what_validate_rejects_with_its_message(
    small_traverse: Path, tmp_path: Path, edit: Callable[[Rows], None], words: str
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "damaged")
    _edit_captures(tr, edit)
    report = validate_traverse(tr)
    assert not report.ok and words in str(report.problems[0])
    out = tmp_path / "out"
    res = _run(tr, out)
    assert res.exit_code == 2, res.output
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {tr}: {report.problems[0]}")
    assert len(res.stderr.strip().splitlines()) == 1  # one line, no traceback
    # Before any work: no traverse folder, partial folder or summary.
    assert not (out / "damaged").exists() and not partial_path(out / "damaged").exists()
    assert not (out / "summary.csv").exists()


# ------------------------------------------------------------------ flagged as images are read
_PNG = "images/mast_left/000003.png"


def _as_8_bit(tr: Path) -> None:
    write_image(tr / _PNG, (read_image(tr / _PNG) >> 4).astype(np.uint8))


def _over_12_bits(tr: Path) -> None:
    img = read_image(tr / _PNG).copy()
    img[0, 0] = 5000  # > 2**12 - 1
    write_image(tr / _PNG, img)


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        (_as_8_bit, "000003.png is uint8, too small"),
        (_over_12_bits, "..5000, outside 0..4095 (rover.cameras.mast_left.bits = 12)"),
    ],
)
def test_an_image_that_does_not_fit_its_bits_is_a_problem_with_exit_1(
    small_traverse: Path, tmp_path: Path, damage: Callable[[Path], None], words: str
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "damaged")
    damage(tr)
    (expected,) = (str(p) for p in validate_traverse(tr).problems)
    assert words in expected
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["run", str(tr), "-o", str(out)])
    assert res.exit_code == 1, res.output
    assert f"damaged: {expected}" in res.stdout  # the summary's problem lines
    metrics = json.loads((out / "damaged/metrics.json").read_text())
    assert expected in metrics["problems"]
    (row,) = csv.DictReader((out / "summary.csv").read_text().splitlines())
    assert row["status"] == "problems" and expected in row["problems"]
    # Resumed, and with metrics.json recomputed from the kept tracking: still listed.
    (out / "damaged/metrics.json").unlink()
    again = _run(tr, out, "--resume")
    assert again.exit_code == 1
    assert expected in json.loads((out / "damaged/metrics.json").read_text())["problems"]


# ------------------------------------------------------------------ resume keyed by content
def test_resume_after_editing_captures_or_an_image_reruns_and_says_why(
    small_traverse: Path, tmp_path: Path
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "t")
    out = tmp_path / "out"
    assert _run(tr, out).exit_code == 0
    _edit_captures(tr, lambda rows: _row(rows, 2, "mast_left").update(target_u="120.5"))
    res = CliRunner().invoke(cli, ["run", str(tr), "-o", str(out), "--resume"])
    assert res.exit_code == 0, res.output
    assert "t: the traverse changed since the earlier run (captures.csv); starting over" in (
        res.stderr
    )
    row = next(r for r in read_frames(out / "t") if (r["frame"], r["camera"]) == (2, "mast_left"))
    assert row["u_true"] == 120.5  # the edited table's truth, not the earlier run's
    png = tr / "images/mast_left/000004.png"
    img = read_image(png)
    write_image(png, np.clip(img.astype(np.int32) + 7, 0, 4095).astype(np.uint16))
    again = run_traverse(tr, out / "t", resume=True)
    assert again.work.tracked_images == 8 and again.work.overlays_kept == 0
    assert again.work.note == (
        "the traverse changed since the earlier run (images/mast_left/000004.png); starting over"
    )
    # Unchanged since: nothing is redone.
    same = run_traverse(tr, out / "t", resume=True)
    assert same.work.tracked_images == 0 and same.work.overlays_drawn == 0 and same.work.note == ""


def test_a_damaged_overlay_is_drawn_again(reference: Path, small_traverse: Path,
                                          tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "small"
    shutil.copytree(reference, out)
    pngs = sorted((out / "overlays").glob("*.png"))
    pngs[1].write_bytes(b"\x89P")  # 2 bytes
    data = bytearray(pngs[4].read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, one byte flipped
    pngs[4].write_bytes(bytes(data))
    res = run_traverse(small_traverse, out, resume=True)
    assert res.work.tracked_images == 0
    assert res.work.overlays_drawn == 2 and res.work.overlays_kept == 6
    assert _files(out / "overlays") == _files(reference / "overlays")


# ------------------------------------------------------------------ a failed rerun
def _failing_after(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    import rovertrack.tracking as tracking

    real = tracking.iter_track_traverse

    def failing(*args: Any, **kwargs: Any) -> Iterator[Any]:
        for i, res in enumerate(real(*args, **kwargs)):
            if i == n:
                msg = "captures.csv: boom"
                raise DatasetError(msg)
            yield res

    monkeypatch.setattr(tracking, "iter_track_traverse", failing)


def test_a_failed_rerun_keeps_the_previous_complete_output(
    reference: Path, small_traverse: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    shutil.copytree(reference, out / "small")
    before = _files(out / "small")
    with monkeypatch.context() as m:
        _failing_after(3, m)
        res = run_batch([small_traverse], out, quiet=True)
    assert res.exit_code == 1 and res.outcomes[0].status == "failed"
    after = _files(out / "small")
    note = after.pop("error.txt").decode()
    assert after == before  # every file of the complete run as it was
    assert "boom" in note and "still holds the previous complete run" in note
    part = partial_path(out / "small")
    assert len(read_frames(part)) == 3 and str(part) in note
    (row,) = csv.DictReader(res.summary_csv.read_text().splitlines())
    assert row["status"] == "failed" and "still holds the previous complete run" in row["problems"]
    # --resume finishes the failed run and swaps it in; the note goes with the old folder.
    done = run_batch([small_traverse], out, quiet=True, resume=True)
    assert done.exit_code == 0 and not part.exists()
    assert not (out / "small/error.txt").exists()
    assert _stable_rows(out / "small") == _stable_rows(reference)


def test_a_failed_first_run_is_marked(small_traverse: Path, tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    _failing_after(2, monkeypatch)
    res = run_batch([small_traverse], tmp_path / "out", quiet=True)
    assert res.exit_code == 1
    assert sorted(_files(tmp_path / "out/small")) == ["error.txt"]
    note = (tmp_path / "out/small/error.txt").read_text()
    assert "boom" in note and "no complete run of this traverse" in note


# ------------------------------------------------------------------ summaries merge
def test_summary_merges_with_the_traverses_already_in_out(
    small_traverse: Path, tmp_path: Path
) -> None:
    other = copy_traverse(small_traverse, tmp_path / "other")
    out = tmp_path / "out"

    def names() -> list[str]:
        rows = csv.DictReader((out / "summary.csv").read_text().splitlines())
        return [r["traverse"] for r in rows]

    run_batch([small_traverse], out, quiet=True)
    run_batch([other], out, quiet=True)
    assert names() == ["small", "other"]
    doc = json.loads((out / "summary.json").read_text())
    assert [t["folder"] for t in doc["traverses"]] == ["small", "other"]
    _edit_captures(other, lambda rows: _row(rows, 2, "mast_left").update(target_u="120.5"))
    run_batch([other], out, quiet=True)  # the newer row replaces the same name's
    assert names() == ["small", "other"]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["traverses"][1]["path"] == str(other)
    shutil.rmtree(out / "small")  # a folder removed by hand: its row goes
    run_batch([other], out, quiet=True, resume=True)
    assert names() == ["other"]


# ------------------------------------------------------------------ SIGKILL in a rerun
_KILLED_RERUN = """
import sys, time
from rovertrack.pipeline.traverse_run import run_traverse
def slow(name, stage, done, total):
    time.sleep(0.4)
run_traverse(sys.argv[1], sys.argv[2], progress=slow)
"""


def test_a_killed_rerun_leaves_the_complete_output_then_resume_finishes(
    reference: Path, small_traverse: Path, tmp_path: Path
) -> None:
    out = tmp_path / "small"
    shutil.copytree(reference, out)
    before = _files(out)
    part = partial_path(out)
    pngs = kill_after_overlays(_KILLED_RERUN, [str(small_traverse), str(out)], part, 3)
    assert _files(out) == before  # the complete run, untouched
    res = run_traverse(small_traverse, out, resume=True)
    # The last PNG's state.json record may not be written when the kill falls between them.
    assert res.work.overlays_kept >= len(pngs) - 1 >= 2 and not part.exists()
    assert _stable_rows(out) == _stable_rows(reference)
    assert _files(out / "overlays") == _files(reference / "overlays")
    m, r = (json.loads((f / "metrics.json").read_text()) for f in (out, reference))
    drop = ("runtime_s", "provenance", "timing")
    assert {k: v for k, v in m.items() if k not in drop} == {
        k: v for k, v in r.items() if k not in drop
    }


# ------------------------------------------------------------------ output folders
def test_an_output_folder_that_cannot_hold_the_run_is_refused_before_any_work(
    small_traverse: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "small").write_text("a file where the traverse's folder goes")
    res = _run(small_traverse, out)
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [
        f"error: {out / 'small'}: a file of that name is in the way (expected the traverse's "
        "folder)"
    ]
    assert sorted(p.name for p in out.iterdir()) == ["small"]
    (tmp_path / "file").write_text("x")
    under = _run(small_traverse, tmp_path / "file" / "out")
    assert under.exit_code == 2 and len(under.stderr.strip().splitlines()) == 1
    assert str(tmp_path / "file") in under.stderr


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in read-only folders")
def test_a_read_only_output_folder_is_refused_before_any_work(
    small_traverse: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    out.chmod(0o555)
    try:
        res = _run(small_traverse, out)
    finally:
        out.chmod(0o755)
    assert res.exit_code == 2 and "cannot write in the folder" in res.stderr
    assert list(out.iterdir()) == []
