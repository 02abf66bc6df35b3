"""The demo simulates a traverse, runs the pipeline, writes report and video, says where."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rovertrack.demo import main


def test_demo_on_the_small_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path), "--preset", "small", "-q"]) == 0
    out = capsys.readouterr().out
    run = tmp_path / "run"
    paths = [tmp_path / "summary.json", tmp_path / "contact_sheet.png", run / "report.html",
             run / "demo.mp4", run / "demo" / "frames.csv",
             run / "demo" / "metrics.json"]  # fmt: skip
    for p in paths:
        assert str(p) in out, p
        assert p.stat().st_size > 0
    assert str(run / "demo" / "overlays") in out
    assert len(list((run / "demo" / "overlays").glob("*.png"))) == 8
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["validate"]["ok"] and not s["simulation"]["reused"]
    d = s["designation"]
    assert d["calibrated"]["status"] == "ok" and d["calibrated"]["mahalanobis"] < 4.0
    assert d["onboard"]["status"] == "ok"  # biased by the head's hidden pointing error
    assert s["pointing"]["exact_with_true_pose_px"]["max"] < 1e-3
    p = s["pipeline"]
    assert p["status"] == "ok" and p["video_frames"] == 8
    m = p["metrics"]
    assert m["frames"] == 8 and m["median_err_px"] < 5.0  # px, 256x256 images
    assert "tracking (8 images" in out
    # A second run reuses the traverse it finds with the same parameters.
    assert main([str(tmp_path), "--preset", "small", "-q"]) == 0
    again = json.loads((tmp_path / "summary.json").read_text())
    assert again["simulation"]["reused"]
    assert again["designation"] == d
    assert again["pipeline"]["metrics"]["median_err_px"] == m["median_err_px"]
