"""``rovertrack handoff``: outputs and exit codes (rovertrack/cli/handoff.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli import main as cli_main
from rovertrack.cli.main import cli

FAST = ["--preset", "small", "--set", "scenario.target_range_m=2", "--set",
        "scenario.base_placement_moves=1"]  # fmt: skip


def test_handoff_is_registered() -> None:
    assert "handoff" in cli_main._COMMANDS


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("handoff_cli") / "trav"
    res = CliRunner().invoke(cli, ["simulate", str(out), *FAST, "-q"])
    assert res.exit_code == 0, res.output
    return out


def test_image_handoff_writes_its_files(traverse: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = CliRunner().invoke(cli, ["handoff", str(traverse), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "hazcam_front_left frame" in res.output and "image handoff ok" in res.output
    assert res.output.strip().splitlines()[-1] == str(out / "handoff.json")
    names = {p.name for p in out.iterdir()}
    assert names == {"handoff.json", "synthetic.png", "synthetic_mask.png", "overlay.png"}
    doc = json.loads((out / "handoff.json").read_text())
    assert doc["status"] == "ok" and doc["method"] == "image" and doc["error_px"] < 1.0
    assert doc["notes"] == "mast_pixel=truth" and "version" in doc["provenance"]
    import cv2

    syn = cv2.imread(str(out / "synthetic.png"), cv2.IMREAD_UNCHANGED)
    assert syn is not None and syn.shape == (256, 256) and syn.dtype == np.uint8 and syn.max() > 0


def test_geometric_handoff_has_no_synthetic_image(traverse: Path, tmp_path: Path) -> None:
    out = tmp_path / "g"
    res = CliRunner().invoke(cli, ["handoff", str(traverse), "-o", str(out), "--method",
                                   "geometric", "-q"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert res.output.strip() == str(out / "handoff.json")
    assert {p.name for p in out.iterdir()} == {"handoff.json", "overlay.png"}


def test_a_failed_handoff_exits_1_with_its_reason(
    traverse: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rovertrack.handoff import handoff as handoff_module

    real = handoff_module.handoff

    def failing(*a: Any, **k: Any) -> Any:
        import dataclasses

        r = real(*a, **{**k, "method": "geometric"})
        return dataclasses.replace(r, status="failed", reason="match:ncc_below_threshold",
                                   pixel=np.full(2, np.nan))  # fmt: skip

    monkeypatch.setattr(handoff_module, "handoff", failing)
    out = tmp_path / "f"
    res = CliRunner().invoke(cli, ["handoff", str(traverse), "-o", str(out)])
    assert res.exit_code == 1
    assert "error: handoff failed: match:ncc_below_threshold" in res.output
    assert json.loads((out / "handoff.json").read_text())["reason"] == "match:ncc_below_threshold"


def test_bad_input_exits_2(traverse: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["handoff", str(traverse), "-o", str(tmp_path / "x"),
                                   "--stop", "999"])  # fmt: skip
    assert res.exit_code == 2 and "no captures at stop 999" in res.output
    res = CliRunner().invoke(cli, ["handoff", str(traverse), "-o", str(tmp_path / "x"),
                                   "--camera", "mast_left"])  # fmt: skip
    assert res.exit_code == 2 and "expected a body camera" in res.output
    res = CliRunner().invoke(cli, ["handoff", str(tmp_path), "-o", str(tmp_path / "x")])
    assert res.exit_code == 2
