"""The body tracker's start by the image-based handoff (rovertrack/tracking/handoff_start.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.datasets import Traverse, open_traverse
from rovertrack.handoff import handoff as handoff_module
from rovertrack.handoff.calib_error import with_body_extrinsic_error
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate
from rovertrack.tracking import handoff_start
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run import track_traverse

# As tests/tracking/test_run.py: 512x512 mast images, 256x256 hazard images, a 3 m approach.
CLEAR = ["scenario.step_m=0.5", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1",
         "rover.mast_width_px=512", "rover.mast_height_px=512"]  # fmt: skip
PARAMS = TrackerParams(
    lk_template_half_px=(4, 5, 6), lk_levels=1, ncc_level=0, ncc_template_half_px=12
)
BODY = "hazcam_front_left"


@pytest.fixture(scope="module")
def clear(tmp_path_factory: pytest.TempPathFactory) -> Traverse:
    out: Path = tmp_path_factory.mktemp("handoff_start") / "clear"
    simulate(load_config("small", seed=3, overrides=CLEAR), out)
    return open_traverse(out)


def _error(tr: Traverse, r: TrackResult) -> float:
    truth = tr.capture(r.frame, r.camera).target_pixel_true
    assert truth is not None
    return float(np.hypot(*(r.pixel - truth)))


def test_the_body_tracker_starts_at_the_image_handoff_despite_a_calibration_error(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    real = handoff_module.dense_stereo

    def counting(*a: Any, **k: Any) -> Any:
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(handoff_module, "dense_stereo", counting)
    bad = with_body_extrinsic_error(clear, angle_deg=1.0, translation_m=0.02, seed=2)
    results = track_traverse(bad, params=PARAMS)
    body = [r for r in results if r.camera == BODY]
    assert body and body[0].reasons[0] == handoff_start.START_REASON
    assert body[0].status == "tracked", body[0].reason
    assert _error(clear, body[0]) < 1.0  # px; the bare projection is several px off
    pred = body[0].predicted_pixel
    truth = clear.capture(body[0].frame, BODY).target_pixel_true
    assert truth is not None
    assert float(np.hypot(*(pred - truth))) > 2.0
    assert {"handoff_stereo", "handoff_render", "ncc", "check_3d", "total"} <= set(
        body[0].timings_ms
    )
    assert len(calls) == 1  # one SGBM per handoff, cached
    for r in body[1:]:
        assert r.status == "tracked" and _error(clear, r) < 1.5, (r.frame, r.reason)


def test_no_mast_cloud_means_no_start(clear: Traverse, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(
        handoff_start, "mast_cloud", lambda run, params: (None, "no_stereo_partner")
    )
    results = track_traverse(clear, params=PARAMS)
    body = [r for r in results if r.camera == BODY]
    assert body and all(r.status != "tracked" for r in body)
    assert all(r.reason.startswith("handoff_image+no_stereo_partner") for r in body if r.ok)
