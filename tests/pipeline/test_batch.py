"""Tests of rovertrack.pipeline.batch: parallel traverses, the summary, a failing traverse, the
default traverse's cache and bad inputs."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from rovertrack.errors import DatasetError, RovertrackError
from rovertrack.pipeline import batch
from rovertrack.pipeline.batch import default_traverse, format_summary, run_batch
from rovertrack.results.frames import read_frames


def test_two_traverses_in_parallel(small_traverse: Path, tmp_path: Path) -> None:
    copy = tmp_path / "again" / "small"
    import shutil

    shutil.copytree(small_traverse, copy)
    res = run_batch([small_traverse, copy], tmp_path / "out", jobs=2, quiet=True)
    assert res.exit_code == 0
    assert [o.name for o in res.outcomes] == ["small", "small_2"]
    a, b = (read_frames(tmp_path / "out" / n) for n in ("small", "small_2"))
    assert [r["u"] for r in a] == [r["u"] for r in b]  # same traverse, same answers
    rows = list(csv.DictReader(res.summary_csv.read_text().splitlines()))
    assert [r["traverse"] for r in rows] == ["small", "small_2"]
    assert rows[0]["status"] == "ok" and int(rows[0]["frames"]) == 8
    doc = json.loads(res.summary_json.read_text())
    assert [t["folder"] for t in doc["traverses"]] == ["small", "small_2"]
    table = format_summary(res.outcomes)
    assert table.splitlines()[0].split()[:3] == ["traverse", "status", "frames"]


def test_a_failing_traverse_is_recorded_and_the_others_go_on(
    small_traverse: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = batch.run_traverse
    calls: list[str] = []

    def flaky(traverse: Any, out_dir: Any, **kw: Any) -> Any:
        calls.append(kw["name"])
        if kw["name"] == "small":
            msg = "traverse.yaml: boom"
            raise RovertrackError(msg)
        return real(traverse, out_dir, **kw)

    monkeypatch.setattr(batch, "run_traverse", flaky)
    copy = tmp_path / "b" / "small"
    import shutil

    shutil.copytree(small_traverse, copy)
    res = run_batch([small_traverse, copy], tmp_path / "out", quiet=True)
    assert calls == ["small", "small_2"] and res.exit_code == 1
    assert [o.status for o in res.outcomes] == ["failed", "ok"]
    assert "boom" in (tmp_path / "out" / "small" / "error.txt").read_text()
    rows = list(csv.DictReader(res.summary_csv.read_text().splitlines()))
    assert rows[0]["status"] == "failed" and "boom" in rows[0]["problems"]


def test_bad_inputs_fail_before_any_work(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"traverse\.yaml"):
        run_batch([tmp_path / "empty"], tmp_path / "out", quiet=True)
    assert not (tmp_path / "out").exists()
    with pytest.raises(DatasetError, match="at least one traverse"):
        run_batch([], tmp_path / "out", quiet=True)


def test_default_traverse_is_simulated_once(
    small_traverse: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    import rovertrack.sim.scenario as scenario

    made: list[Path] = []

    def fake_simulate(cfg: Any, out: Any, **kw: Any) -> None:  # the fixture's, not 5 s again
        made.append(Path(out))
        shutil.copytree(small_traverse, out, dirs_exist_ok=True)

    monkeypatch.setattr(scenario, "simulate", fake_simulate)
    said: list[str] = []
    path = default_traverse(tmp_path, preset="small", say=said.append)
    assert made == [tmp_path / "small"] and path == made[0] and len(said) == 1
    # The copy was simulated with the "small" preset's configuration: it is reused.
    assert default_traverse(tmp_path, preset="small", say=said.append) == path
    assert len(made) == 1 and len(said) == 1
    # A traverse made with another configuration is simulated again.
    made.clear()
    default_traverse(tmp_path, preset="demo")
    assert made == [tmp_path / "demo"]
