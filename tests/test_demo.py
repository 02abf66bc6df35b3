"""The demo runs what exists and reports computed, consistent numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rovertrack.calib.io import read_camera_model
from rovertrack.demo import TARGET_ROVER, main


def test_demo_writes_models_and_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path / "summary.json") in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name, cam in summary["cameras"].items():
        assert read_camera_model(cam["file"]).kind == cam["type"], name
        assert cam["file_round_trip_max_px"] < 1e-9
    d = summary["designation"]
    assert d["triangulation_error_m"] < 1e-6
    expected_range = float(((TARGET_ROVER - [0.58, -0.1, -1.4]) ** 2).sum() ** 0.5)
    assert d["range_m"] == pytest.approx(expected_range, abs=0.1)
    # first-order stereo range error: z^2 sigma_d / (f b), sigma_d = sqrt(2) sigma_px
    f, b = summary["mast_rectification"]["focal_px"], summary["mast_rectification"]["baseline_m"]
    rough = d["range_m"] ** 2 * 2**0.5 * d["match_sigma_px"] / (f * b)
    assert d["range_sigma_m"] == pytest.approx(rough, rel=0.25)
    assert all(uv is not None for uv in summary["hazcam_projection"].values())
