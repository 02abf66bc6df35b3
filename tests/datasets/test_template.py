"""Tests of rovertrack.datasets.template: the traverse template ``rovertrack init`` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.datasets.images import write_picture
from rovertrack.datasets.rover_file import read_rover_file
from rovertrack.datasets.schema import COLUMNS
from rovertrack.datasets.template import next_steps, rover_file_bits, write_template
from rovertrack.errors import DatasetError
from rovertrack.sim.rover import default_rig


@pytest.fixture(scope="module")
def rig():
    return default_rig(mast_size=(64, 48), haz_size=(64, 48))


def test_template_is_a_valid_empty_traverse(tmp_path: Path, rig) -> None:
    folder = write_template(
        tmp_path / "t", rig, name="yard-1", image_bits={c: 8 for c in rig.cameras}
    )
    report = validate_traverse(folder)
    assert report.ok, report.format()
    assert (folder / "captures.csv").read_text() == ",".join(COLUMNS) + "\n"
    assert sorted(p.name for p in (folder / "images").iterdir()) == sorted(rig.cameras)
    with open_traverse(folder) as tr:
        assert tr.name == "yard-1" and len(tr.captures) == 0
        assert set(tr.rig.cameras) == set(rig.cameras)
        assert tr.rig.stereo_pairs == rig.stereo_pairs
        T = tr.rig.T_from_camera("mast_left", "rover", {"pan": 0.3, "tilt": -0.2})
        np.testing.assert_allclose(
            T, rig.T_from_camera("mast_left", "rover", {"pan": 0.3, "tilt": -0.2}), atol=1e-12
        )
    assert rover_file_bits(folder) == dict.fromkeys(rig.cameras, 8)


def test_the_example_row_of_next_steps_validates(tmp_path: Path, rig) -> None:
    folder = write_template(tmp_path / "t", rig, name="x", image_bits=8)
    lines = next_steps(folder, rig)
    assert lines[-1] == f"  4. rovertrack validate {folder}"
    row = next(line.strip() for line in lines if line.strip().startswith("1000000000,"))
    assert len(row.split(",")) == len(COLUMNS)
    write_picture(folder / "images/mast_left/000000.png", np.full((48, 64), 7, np.uint8))
    with (folder / "captures.csv").open("a") as f:
        f.write(row + "\n")
    report = validate_traverse(folder)
    assert report.ok, report.format()
    with open_traverse(folder) as tr:
        (cap,) = tr.captures
        assert cap.camera == "mast_left" and cap.stage == "panorama"


def test_template_refuses_a_non_empty_folder_and_bad_bits(tmp_path: Path, rig) -> None:
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="busy"):
        write_template(tmp_path / "busy", rig, name="x")
    assert (tmp_path / "busy" / "notes.txt").read_text() == "mine"
    with pytest.raises(DatasetError, match=r"image_bits\['mast_left'\]: expected an integer 1..16"):
        write_template(tmp_path / "t", rig, name="x", image_bits=17)


def test_rover_file_bits_of_files_without_any(tmp_path: Path) -> None:
    (tmp_path / "r.yaml").write_text(
        "rover: {cameras: {a: {model: a.cahv}, b: {model: b.cahv, bits: 10}}}\n"
    )
    assert rover_file_bits(tmp_path / "r.yaml") == {"b": 10}
    (tmp_path / "bad.yaml").write_text("rover: [\n")
    assert rover_file_bits(tmp_path / "bad.yaml") == {}
    assert rover_file_bits(tmp_path / "missing.yaml") == {}


def test_template_of_a_rover_without_a_mast(tmp_path: Path, rig) -> None:
    src = write_template(tmp_path / "src", rig, name="src", image_bits=8)
    manifest = yaml.safe_load((src / "traverse.yaml").read_text())
    rover = manifest["rover"]
    gone = {"pan", "tilt", "mast_left", "mast_right"}
    rover["frames"] = {k: v for k, v in rover["frames"].items() if k not in gone}
    rover["cameras"] = {k: v for k, v in rover["cameras"].items() if k not in gone}
    rover["stereo_pairs"] = {k: v for k, v in rover["stereo_pairs"].items() if not set(v) & gone}
    rover["mast"] = None
    (src / "traverse.yaml").write_text(yaml.safe_dump(manifest))
    body_rig = read_rover_file(src)
    folder = write_template(tmp_path / "t", body_rig, name="body", image_bits=8)
    lines = next_steps(folder, body_rig)
    assert "(mast: none; body: hazcam_front_left, hazcam_front_right)" in lines[1]
    row = next(line.strip() for line in lines if line.strip().startswith("1000000000,"))
    assert (
        row.split(",")[4:10]
        == ["hazcam_front_left", "images/hazcam_front_left/000000.png"] + [""] * 4
    )
    write_picture(folder / "images/hazcam_front_left/000000.png", np.zeros((48, 64), np.uint8))
    with (folder / "captures.csv").open("a") as f:
        f.write(row + "\n")
    report = validate_traverse(folder)
    assert report.ok, report.format()
