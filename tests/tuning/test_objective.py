"""Trial scores: error lists, penalties, objectives (rovertrack/tuning/objective.py)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rovertrack.datasets import Traverse, open_traverse
from rovertrack.errors import ConfigError
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate
from rovertrack.tracking.params import TrackerParams
from rovertrack.tuning.objective import PENALTY_PX, evaluate, score_rows

SMALL = ["scenario.step_m=1.0", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1"]
PARAMS = TrackerParams(
    lk_template_half_px=(4, 5, 6), lk_levels=1, ncc_level=0, ncc_template_half_px=12
)


def row(frame: int, status: str, error: float, **kw: Any) -> dict[str, Any]:
    out = {
        "camera": "mast_left",
        "frame": frame,
        "stage": "approach",
        "status": status,
        "reason": "",
        "visible": True,
        "error_px": error,
    }
    out.update(kw)
    return out


def test_errors_and_penalties_are_pooled() -> None:
    rng = np.random.default_rng(0)
    errors = rng.uniform(0.0, 3.0, size=12)
    rows = [row(0, "tracked", 0.0, reason="designated")]
    rows += [row(i + 1, "tracked", float(e)) for i, e in enumerate(errors)]
    rows += [
        row(20, "fallback", 4.0),  # counted at its own error
        row(21, "lost", math.nan),  # visible and lost: the penalty
        row(22, "tracked", math.nan, visible=False),  # claimed a hidden target: the penalty
        row(23, "lost", math.nan, visible=False),  # hidden and lost: right, not counted
        row(24, "missing_image", math.nan),  # the file failed, not the tracker
        row(25, "tracked", 1.0, camera="hazcam_front_left", stage="base_placement"),
    ]
    want = np.concatenate([errors, [4.0, PENALTY_PX, PENALTY_PX, 1.0]])
    ev = score_rows([rows], objective="p95")
    assert ev.value == pytest.approx(np.percentile(want, 95))  # px
    assert ev.median_px == pytest.approx(np.median(want))
    assert (ev.images, ev.lost, ev.hidden_tracked, ev.fallback) == (16, 1, 1, 1)
    # The last mast image of the approach with a visible target and a file: frame 21, lost.
    assert ev.final_px == PENALTY_PX
    mast = score_rows([rows], objective="median", cameras="mast")
    assert mast.images == 15 and mast.value == pytest.approx(np.median(want[:-1]))


def test_losing_a_hard_frame_does_not_pay() -> None:
    easy = [row(i, "tracked", 0.3) for i in range(19)]
    answered = score_rows([[*easy, row(19, "tracked", 6.0)]], objective="p95").value
    given_up = score_rows([[*easy, row(19, "lost", math.nan)]], objective="p95").value
    assert given_up > answered
    # ... but a flagged loss is still better than a silent answer far off.
    far = score_rows([[*easy, row(19, "tracked", 80.0)]], objective="p95").value
    assert given_up < far


def test_final_is_the_mean_over_traverses_with_penalty() -> None:
    a = [
        row(1, "tracked", 1.0),
        row(2, "tracked", 3.0, stage="handoff"),
        row(3, "tracked", 9.0, camera="hazcam_front_left", stage="handoff"),
    ]
    b = [row(1, "tracked", 0.5), row(2, "lost", math.nan, stage="handoff")]
    ev = score_rows([a, b], objective="final", penalty_px=10.0)
    assert ev.value == pytest.approx((3.0 + 10.0) / 2)  # px


def test_empty_error_list_scores_the_penalty() -> None:
    ev = score_rows([[row(0, "tracked", 0.0, reason="designated")]], objective="median")
    assert ev.images == 0 and ev.value == PENALTY_PX


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"objective": "mean"}, r"objective: expected one of median, p95, final, got 'mean'"),
        ({"penalty_px": 0.0}, r"penalty_px: expected a number > 0"),
        ({"penalty_px": math.inf}, r"penalty_px: expected a number > 0"),
        ({"cameras": "body"}, r"cameras: expected one of all, mast"),
    ],
)
def test_bad_options(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        score_rows([[row(1, "tracked", 1.0)]], **kwargs)


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Traverse:
    path = tmp_path_factory.mktemp("objective") / "small"
    simulate(load_config("small", seed=3, overrides=SMALL), path)
    return open_traverse(path)


def test_evaluate_tracks_and_scores_a_traverse(traverse: Traverse) -> None:
    ev = evaluate(PARAMS, [traverse], objective="median")
    assert ev.images >= 4 and ev.lost == 0
    assert ev.value == ev.median_px and ev.value < 2.0  # px, small-image params
    assert ev.p95_px >= ev.median_px and math.isfinite(ev.final_px)
    assert ev.seconds > 0
    # Two copies of the same traverse pool twice the errors, same statistics.
    twice = evaluate(PARAMS, [traverse, traverse], objective="median")
    assert twice.images == 2 * ev.images
    assert twice.median_px == pytest.approx(ev.median_px)


def test_evaluate_needs_ground_truth(tmp_path: Path) -> None:
    blind = SimpleNamespace(path=tmp_path / "t", captures=[SimpleNamespace(target_pixel_true=None)])
    with pytest.raises(ConfigError, match=r"t: the traverse has no ground truth"):
        evaluate(PARAMS, [blind])  # type: ignore[list-item]
