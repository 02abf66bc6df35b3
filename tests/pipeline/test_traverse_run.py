"""Tests of rovertrack.pipeline.traverse_run: outputs, --resume after an interruption (injected
and a real SIGKILL), atomic outputs, and a missing / corrupt image in mid-traverse."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from rovertrack.pipeline.outdir import partial_path
from rovertrack.pipeline.traverse_run import run_traverse
from rovertrack.results.frames import FRAME_COLUMNS, read_frames, timing_columns
from tests.pipeline.conftest import copy_traverse, kill_after_overlays

VOLATILE = ("runtime_s", "provenance", "timing")


class InterruptionError(Exception):
    """Stands for a Ctrl-C or a crash in the middle of a run."""


def _stable_rows(folder: Path) -> list[dict[str, Any]]:
    drop = set(timing_columns())
    return [{k: v for k, v in r.items() if k not in drop} for r in read_frames(folder)]


def _stable_metrics(folder: Path) -> dict[str, Any]:
    m = json.loads((folder / "metrics.json").read_text())
    return {k: v for k, v in m.items() if k not in VOLATILE}


def _pngs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "overlays").glob("*.png"))}


@pytest.fixture(scope="module")
def reference(small_traverse: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted run."""
    out = tmp_path_factory.mktemp("ref") / "small"
    res = run_traverse(small_traverse, out)
    assert res.status == "ok" and res.work.tracked_images == 8 and res.work.overlays_drawn == 8
    return out


def test_outputs_of_a_run(reference: Path, small_traverse: Path) -> None:
    rows = read_frames(reference)
    assert len(rows) == 8 and rows[0]["reason"] == "designated"
    assert {r["camera"] for r in rows} == {"mast_left", "hazcam_front_left"}
    # The truth columns agree with the answer: err_px is the distance to (u_true, v_true).
    for r in rows:
        if np.isfinite(r["err_px"]):
            d = np.hypot(r["u"] - r["u_true"], r["v"] - r["v_true"])
            assert abs(d - r["err_px"]) < 1e-9  # px
    m = json.loads((reference / "metrics.json").read_text())
    keys = ("frames", "tracked", "lost", "median_err_px", "p95_err_px", "max_err_px",
            "final_err_px", "handoff_err_px", "target_err_m", "runtime_s", "params")  # fmt: skip
    assert set(keys) <= set(m)
    assert m["frames"] == 8 and m["tracked"] + m["fallback"] + m["lost"] == 8
    assert m["target_err_m"] is not None and m["target_err_m"] < 0.2  # m, 256 px images
    assert m["median_err_px"] < 5.0  # px
    assert set(m["provenance"]) >= {"version", "git_revision", "command"}
    assert sorted(_pngs(reference)) == sorted(Path(r["overlay"]).name for r in rows)
    for data in _pngs(reference).values():
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[1] >= 512  # enlarged from 256 px


def test_resume_after_an_interruption_in_tracking(
    reference: Path, small_traverse: Path, tmp_path: Path
) -> None:
    out = tmp_path / "small"
    calls = 0

    def crash(name: str, stage: str, done: int, total: int) -> None:
        nonlocal calls
        calls += 1
        if calls == 3:
            raise InterruptionError

    with pytest.raises(InterruptionError):
        run_traverse(small_traverse, out, progress=crash)
    # Streamed into OUT/.NAME.partial: the images done so far, complete rows; no OUT/NAME yet.
    part = partial_path(out)
    assert len(read_frames(part)) == 3 and not out.exists()
    assert not (part / "metrics.json").exists()
    kept = {p.name: p.stat().st_mtime_ns for p in (part / "overlays").glob("*.png")}
    assert len(kept) == 3
    res = run_traverse(small_traverse, out, resume=True)
    # Tracking restarts from the first image (cheap, deterministic); finished overlays stay.
    assert res.work.tracked_images == 8
    assert res.work.overlays_kept == 3 and res.work.overlays_drawn == 5
    assert res.work.metrics_written and not part.exists()
    assert {n: (out / "overlays" / n).stat().st_mtime_ns for n in kept} == kept
    assert _stable_rows(out) == _stable_rows(reference)
    assert _stable_metrics(out) == _stable_metrics(reference)
    assert _pngs(out) == _pngs(reference)
    # Everything finished: a second resume redoes nothing.
    before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    again = run_traverse(small_traverse, out, resume=True)
    assert again.work.tracked_images == 0 and again.work.overlays_drawn == 0
    assert not again.work.metrics_written
    assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before


def test_resume_redoes_only_what_is_missing(reference: Path, small_traverse: Path,
                                            tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "small"
    run_traverse(small_traverse, out)
    gone = sorted((out / "overlays").glob("*.png"))[2:4]
    for p in gone:
        p.unlink()
    (out / "metrics.json").unlink()
    res = run_traverse(small_traverse, out, resume=True)
    assert res.work.tracked_images == 0 and res.work.overlays_drawn == 2
    assert res.work.metrics_written and _pngs(out) == _pngs(reference)
    # Other parameters: a resumed run starts over.
    from rovertrack.tracking.params import TrackerParams

    other = run_traverse(small_traverse, out, resume=True, params=TrackerParams(ncc_min_score=0.7))
    assert other.work.tracked_images == 8 and other.work.overlays_kept == 0
    assert "other inputs or parameters" in other.work.note


_KILLED_RUN = """
import sys, time
from rovertrack.pipeline.traverse_run import run_traverse
def slow(name, stage, done, total):
    time.sleep(0.4)
run_traverse(sys.argv[1], sys.argv[2], progress=slow)
"""


def test_a_killed_run_leaves_only_complete_files(
    reference: Path, small_traverse: Path, tmp_path: Path
) -> None:
    out = tmp_path / "small"
    part = partial_path(out)  # where the run streams until it is complete
    pngs = kill_after_overlays(_KILLED_RUN, [str(small_traverse), str(out)], part, 3)
    # Every file that looks complete is: frames.csv parses to whole rows, PNGs decode.
    rows = read_frames(part)
    assert 3 <= len(rows) < 8 and not out.exists()
    assert all(len(r) == len(FRAME_COLUMNS) for r in rows)
    for p in pngs:
        assert cv2.imread(str(p)) is not None, p
    json.loads((part / "state.json").read_text())
    assert not (part / "metrics.json").exists()
    res = run_traverse(small_traverse, out, resume=True)
    # An overlay is recorded in state.json just after its PNG is written: the kill may fall
    # between the two for the last one, which is then drawn again.
    assert res.work.overlays_kept >= len(pngs) - 1 >= 2
    assert not list(out.rglob(".*.tmp")) and not part.exists()
    assert _stable_rows(out) == _stable_rows(reference)
    assert _stable_metrics(out) == _stable_metrics(reference)
    assert _pngs(out) == _pngs(reference)


def test_missing_and_corrupt_images(small_traverse: Path, tmp_path: Path) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "damaged")
    (tr / "images/mast_left/000002.png").unlink()
    (tr / "images/hazcam_front_left/000006.png").write_bytes(b"not a png at all")
    res = run_traverse(tr, tmp_path / "out")
    assert res.status == "problems"
    rows = {(r["frame"], r["camera"]): r for r in read_frames(tmp_path / "out")}
    assert len(rows) == 8  # the run completed
    for key, name in (((2, "mast_left"), "000002.png"), ((6, "hazcam_front_left"), "000006.png")):
        assert rows[key]["status"] == "missing_image"
        assert name in rows[key]["reason"]
        assert (tmp_path / "out" / rows[key]["overlay"]).is_file()
    assert rows[(3, "mast_left")]["status"] != "missing_image"  # the next image goes on
    assert res.metrics is not None
    assert res.metrics["missing_image"] == 2 and len(res.metrics["problems"]) == 2
    assert "000002.png" in res.metrics["problems"][0]
