"""Tests of ``rovertrack validate``: exit codes, one problem per line, JSON."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from rovertrack.cli.main import cli
from tests.datasets import write_small_traverse


def test_ok_traverse_exits_0(tmp_path: Path) -> None:
    t = write_small_traverse(tmp_path / "t", frames=2)
    result = CliRunner().invoke(cli, ["validate", str(t)])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == (
        f"{t}: ok (6 captures, 2 frames, cameras mast_left, mast_right, hazcam_front_left)"
    )


def test_problems_exit_1_one_per_line(tmp_path: Path) -> None:
    t = write_small_traverse(tmp_path / "t", frames=2)
    (t / "images" / "mast_left" / "000001.png").unlink()
    (t / "images" / "mast_right" / "000000.png").write_bytes(b"\x89PNG broken")
    text = (t / "traverse.yaml").read_text().replace("version: 1", "version: 3")
    (t / "traverse.yaml").write_text(text)
    result = CliRunner().invoke(cli, ["validate", str(t)])
    assert result.exit_code == 1
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 3, result.stdout
    assert lines[0] == "traverse.yaml: version: 3 is not one of [1, 2]"
    assert "images/mast_right/000000.png: cannot be decoded" in lines[1]
    assert (
        "line 5 (frame 1, mast_left): image: images/mast_left/000001.png: no such file" in lines[2]
    )
    assert "3 problem(s)" in result.stderr


def test_json_report(tmp_path: Path) -> None:
    t = write_small_traverse(tmp_path / "t", frames=1)
    result = CliRunner().invoke(cli, ["validate", "--json", str(t / "traverse.yaml")])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["ok"] is True
    assert report["n_captures"] == 3
    assert report["problems"] == []
    (t / "captures.csv").write_text("time_ns\n")
    result = CliRunner().invoke(cli, ["validate", "--json", str(t)])
    assert result.exit_code == 1
    report = json.loads(result.stdout)
    assert report["ok"] is False
    assert report["problems"][0]["where"] == "captures.csv: line 1"
    assert "missing frame" in report["problems"][0]["message"]


def test_bad_usage_exits_2(tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["validate", str(tmp_path / "none")])
    assert result.exit_code == 2
    assert "does not exist" in result.output
    result = CliRunner().invoke(cli, ["validate", str(tmp_path)])
    assert result.exit_code == 2
    assert f"error: {tmp_path}: not a traverse (no traverse.yaml in it)" in result.stderr
    result = CliRunner().invoke(cli, ["validate"])
    assert result.exit_code == 2
