"""Tests of ``rovertrack init``: a traverse template from a rover description."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import TraverseWriter, open_traverse
from rovertrack.sim.rover import default_rig


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args))
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture
def rover_file(tmp_path: Path) -> Path:
    """A traverse (with bits 10) whose manifest serves as the rover description."""
    rig = default_rig(mast_size=(64, 48), haz_size=(64, 48))
    return TraverseWriter(tmp_path / "src", rig, name="src", image_bits=10).close()


def test_init_writes_a_template_that_validates(tmp_path: Path, rover_file: Path) -> None:
    out = tmp_path / "mine"
    code, text, err = run("init", str(out), "--rover", str(rover_file / "traverse.yaml"))
    assert code == 0, err
    assert f"wrote {out}: traverse.yaml, captures.csv (header only)" in text
    assert "mast: mast_left, mast_right" in text and "rovertrack validate" in text
    manifest = yaml.safe_load((out / "traverse.yaml").read_text())
    assert manifest["name"] == "mine"
    assert {c["bits"] for c in manifest["rover"]["cameras"].values()} == {10}  # the rover file's
    code, text, err = run("validate", str(out))
    assert code == 0, text + err
    assert "ok (0 captures" in text


def test_init_name_and_bits(tmp_path: Path, rover_file: Path) -> None:
    out = tmp_path / "t"
    code, _, err = run(
        "init", str(out), "--rover", str(rover_file), "--name", "yard-2", "--bits", "8"
    )
    assert code == 0, err
    with open_traverse(out) as tr:
        assert tr.name == "yard-2"
    manifest = yaml.safe_load((out / "traverse.yaml").read_text())
    assert {c["bits"] for c in manifest["rover"]["cameras"].values()} == {8}


def test_init_refuses_an_occupied_folder_and_a_bad_rover_file(
    tmp_path: Path, rover_file: Path
) -> None:
    code, _, err = run("init", str(rover_file), "--rover", str(rover_file))
    assert code == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    code, _, err = run("init", str(rover_file), "--rover", str(rover_file), "--overwrite")
    assert code == 0, err
    bad = tmp_path / "rover.yaml"
    bad.write_text("rover: {frames: {rover: {parent: null}}}\n")
    code, _, err = run("init", str(tmp_path / "x"), "--rover", str(bad))
    assert code == 2
    assert "rover.yaml: rover.cameras: missing" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
