"""``rovertrack place`` and the traverse's ``rover.arm`` key."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.errors import DatasetError
from rovertrack.placement.run import PLACEMENT_COLUMNS, place_traverse


def test_place_writes_moves_ik_and_placement_error(arm_run: tuple[Path, Path], tmp_path: Path):
    traverse, run = arm_run
    out = tmp_path / "place"
    res = CliRunner().invoke(cli, ["place", str(traverse), "--run", str(run), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "placement_err_mm" in res.output
    rep = json.loads((out / "placement.json").read_text())
    assert rep["arm"]["mount_frame"] == "arm_base" and len(rep["arm"]["joints"]) == 5
    assert rep["arm"]["urdf"] == "arm/rocky8_arm.urdf"  # as the traverse names it
    stops = rep["stops"]
    assert len(stops) == 2 and all(s["camera"] == "hazcam_front_left" for s in stops)
    for s in stops:
        assert s["status"] == "ok", s["reason"]
        assert len(s["plan"]["move"]) == 3 and s["plan"]["manipulability"] > 0.05
        assert s["plan"]["predicted_err_mm"] > 0 and len(s["plan"]["q"]) == 5
        assert s["surface"]["n_points"] >= 20
        # The body-stereo target lies within a few centimetres of the truth wherever the
        # tracked pixel does (frames.csv err_px < 3 at the first stop).
    first = stops[0]
    truth = np.array(first["deploy"]["true_target_rover_m"])
    assert np.linalg.norm(np.array(first["surface"]["position_m"]) - truth) < 0.05
    # placement_err_mm: the deployed tool tip (FK of the IK answer) against the true target.
    last = stops[-1]
    tip, true_last = np.array(last["deploy"]["tool_rover_m"]), last["deploy"]["true_target_rover_m"]
    err = rep["metrics"]["placement_err_mm"]
    assert err == pytest.approx(1e3 * np.linalg.norm(tip - np.array(true_last)), rel=1e-9)
    assert rep["metrics"]["final_stop"] == last["stop"] and rep["metrics"]["planned"] == 2
    rows = (out / "placement.csv").read_text().splitlines()
    assert rows[0].split(",") == list(PLACEMENT_COLUMNS) and len(rows) == 3
    assert rep["provenance"]["command"][0] == "rovertrack" and "git_revision" in rep["provenance"]


def test_without_an_arm_key_the_packaged_arm_is_mounted_on_arm_base(
    arm_run: tuple[Path, Path], tmp_path: Path
) -> None:
    traverse, run = arm_run
    copy = tmp_path / "small"
    shutil.copytree(traverse, copy)
    text = (copy / "traverse.yaml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("  arm: {urdf")]
    (copy / "traverse.yaml").write_text("\n".join(lines) + "\n")
    assert open_traverse(copy).rig.arm is None
    rep = place_traverse(copy, run)
    assert rep["arm"]["urdf"] == "rovertrack/placement/data/rocky8_arm.urdf"
    assert math.isfinite(rep["metrics"]["placement_err_mm"])


def _with_arm(traverse: Path, tmp_path: Path, arm_line: str) -> Path:
    copy = tmp_path / "t"
    shutil.copytree(traverse, copy)
    text = (copy / "traverse.yaml").read_text()
    lines = [arm_line if ln.startswith("  arm: {urdf") else ln for ln in text.splitlines()]
    (copy / "traverse.yaml").write_text("\n".join(lines) + "\n")
    return copy


@pytest.mark.parametrize(
    ("arm_line", "message"),
    [
        (
            "  arm: {urdf: arm/none.urdf, tool_frame: tool}",
            "traverse.yaml: rover.arm.urdf: ",
        ),
        (
            "  arm: {urdf: arm/rocky8_arm.urdf, tool_frame: probe}",
            "rover.arm.urdf (arm/rocky8_arm.urdf): tool_frame 'probe' is not a link",
        ),
        (
            "  arm: {urdf: arm/rocky8_arm.urdf, base_frame: shoulder}",
            "rover: arm.base_frame 'shoulder' is not a frame",
        ),
        ("  arm: {urdf: arm/rocky8_arm.urdf, reach: 2}", "rover.arm"),
    ],
)
def test_bad_arm_key_is_one_line_naming_the_key(
    arm_run: tuple[Path, Path], tmp_path: Path, arm_line: str, message: str
) -> None:
    traverse, run = arm_run
    copy = _with_arm(traverse, tmp_path, arm_line)
    with pytest.raises(DatasetError, match=None) as err:
        open_traverse(copy)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert any(message in p for p in map(str, validate_traverse(copy).problems))
    res = CliRunner().invoke(cli, ["place", str(copy), "--run", str(run)])
    assert res.exit_code == 2 and message in res.output


def test_missing_joint_in_the_traverse_urdf(arm_run: tuple[Path, Path], tmp_path: Path) -> None:
    traverse, _ = arm_run
    copy = _with_arm(traverse, tmp_path, "  arm: {urdf: arm/rocky8_arm.urdf, tool_frame: tool}")
    urdf = copy / "arm" / "rocky8_arm.urdf"
    text = urdf.read_text()
    start = text.index('<joint name="wrist_pitch"')
    urdf.write_text(text[:start] + text[text.index("</joint>", start) + 8 :])
    with pytest.raises(DatasetError, match=r"rover\.arm\.urdf .*expected one root link"):
        open_traverse(copy)


def test_bad_input_exits_2(arm_run: tuple[Path, Path], tmp_path: Path) -> None:
    traverse, run = arm_run
    empty = tmp_path / "empty"
    empty.mkdir()
    res = CliRunner().invoke(cli, ["place", str(traverse), "--run", str(empty)])
    assert res.exit_code == 2 and "no frames.csv of traverse 'small'" in res.output
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/></robot>")
    res = CliRunner().invoke(cli, ["place", str(traverse), "--run", str(run), "--arm", str(bad)])
    assert res.exit_code == 2 and "bad.urdf: no revolute or prismatic joint" in res.output
    assert res.output.count("\n") == 1


def test_the_arm_key_is_off_and_silent_in_the_presets(arm_run: tuple[Path, Path]) -> None:
    from rovertrack.sim.config import load_config, to_dict
    from rovertrack.sim.rover import default_rig

    for preset in ("demo", "small"):
        assert "arm" not in to_dict(load_config(preset))["rover"]  # provenance unchanged
    assert to_dict(load_config("small", overrides=["rover.arm=true"]))["rover"]["arm"] is True
    assert "arm" not in default_rig(mast_size=(8, 6), haz_size=(8, 6)).to_dict(
        dict.fromkeys(["mast_left", "mast_right", "hazcam_front_left", "hazcam_front_right"], "m")
    )
    traverse, _ = arm_run
    text = (traverse / "traverse.yaml").read_text()
    assert "  arm: {urdf: arm/rocky8_arm.urdf, base_frame: arm_base, tool_frame: tool}" in text
    rig = open_traverse(traverse).rig
    assert rig.arm is not None and Path(rig.arm.urdf).is_file()
