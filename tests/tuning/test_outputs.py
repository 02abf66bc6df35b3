"""best_params.yaml, trials.csv and report.html from a study (rovertrack/tuning/outputs.py,
rovertrack/tuning/report.py)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import optuna
import pytest

from rovertrack.tracking.params import load_params
from rovertrack.tuning.outputs import (
    EVALUATION_COLUMNS,
    best_trial,
    provenance,
    write_best_params,
    write_trials_csv,
)
from rovertrack.tuning.report import importances, write_report
from rovertrack.tuning.space import parse_space

SPACE = parse_space(
    {
        "lk_levels": 1,
        "ncc_min_score": {"type": "float", "low": 0.3, "high": 0.9},
        "n_sigma": {"type": "float", "low": 1.0, "high": 5.0},
        "lk_template_half_px": {"type": "int", "low": 3, "high": 9, "scales": [1.0, 1.5]},
        "lk_combine": {"type": "categorical", "choices": ["median", "largest"]},
    },
    "test",
)
ABOUT = {
    "rovertrack_version": "0",
    "git_revision": None,
    "generated_utc": "now",
    "command": "rovertrack tune x",
}
IDENTITY = {"objective": "p95", "penalty_px": 20.0, "cameras": "all", "traverses": ["a", "b"]}


def make_study(n: int, seed: int = 0) -> optuna.Study:
    """A study whose objective is a known function of the parameters (no tracking)."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))

    def objective(trial: optuna.Trial) -> float:
        p = SPACE.params_for(SPACE.suggest(trial))
        value = 10 * (p.ncc_min_score - 0.7) ** 2 + 0.01 * p.n_sigma + 0.1 * len(p.lk_combine)
        trial.set_user_attr(
            "evaluation",
            {
                "objective": "p95",
                "value": value,
                "median_px": 0.5,
                "p95_px": value,
                "final_px": 1.0,
                "images": 9,
                "lost": 1,
            },
        )
        return value

    study.optimize(objective, n_trials=n)
    return study


def test_best_params_file_is_a_params_file(tmp_path: Path) -> None:
    study = make_study(12)
    best = best_trial(study)
    assert best is not None and best.value == min(float(t.value or 0) for t in study.trials)
    params = write_best_params(study, SPACE, tmp_path / "best.yaml", about=ABOUT)
    assert params == SPACE.params_for(best.params)
    loaded = load_params(tmp_path / "best.yaml")  # what `rovertrack track --params` reads
    assert loaded == params and loaded.lk_levels == 1
    assert isinstance(loaded.lk_template_half_px, tuple)
    text = (tmp_path / "best.yaml").read_text()
    assert text.startswith("# rovertrack tracker parameters")
    assert f"trial {best.number}" in text and "rovertrack tune x" in text


def test_no_completed_trial_writes_no_best(tmp_path: Path) -> None:
    study = optuna.create_study()
    assert write_best_params(study, SPACE, tmp_path / "b.yaml", about=ABOUT) is None
    assert not (tmp_path / "b.yaml").exists()


def test_trials_csv_has_every_trial_decoded(tmp_path: Path) -> None:
    study = make_study(5)
    study.add_trial(optuna.trial.create_trial(state=optuna.trial.TrialState.FAIL))
    write_trials_csv(study, SPACE, tmp_path / "trials.csv")
    with (tmp_path / "trials.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    assert [r["state"] for r in rows] == ["COMPLETE"] * 5 + ["FAIL"]
    assert set(EVALUATION_COLUMNS) | set(SPACE.names) <= set(rows[0])
    for r, t in zip(rows[:5], study.trials[:5], strict=True):
        assert float(r["value"]) == t.value  # read back exactly
        sizes = tuple(int(v) for v in r["lk_template_half_px"].split())
        assert sizes == SPACE.decode(t.params)["lk_template_half_px"]
        assert float(r["duration_s"]) >= 0 and r["lost"] == "1"
    assert rows[5]["value"] == "" and rows[5]["ncc_min_score"] == ""


def test_importances_rank_the_parameter_that_matters() -> None:
    values, why = importances(make_study(40, seed=1))
    assert why == "" and set(values) == set(SPACE.names)
    assert max(values, key=lambda k: values[k]) == "ncc_min_score"
    assert math.isclose(sum(values.values()), 1.0, rel_tol=1e-6)
    few, why = importances(make_study(2))
    assert few == {} and "at least" in why


@pytest.mark.parametrize("n", [0, 2, 12])
def test_report_is_self_contained(tmp_path: Path, n: int) -> None:
    study = make_study(n)
    path = write_report(study, SPACE, tmp_path / "r.html", about=ABOUT, identity=IDENTITY)
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert "http://" not in text and "https://" not in text and "<script" not in text
    pngs = text.count("src='data:image/png;base64,")
    assert pngs == {0: 0, 2: 1, 12: 2}[n]  # history from one trial on, importances from four
    if n:
        assert "Best parameters" in text and "ncc_min_score" in text
    assert text.count("<tr>") == n + 1 + (len(SPACE.names) + 1 if n else 0)


def test_provenance_names_version_and_command() -> None:
    about: dict[str, Any] = provenance(["rovertrack", "tune", "t"])
    assert about["command"] == "rovertrack tune t"
    assert about["rovertrack_version"] and len(str(about["generated_utc"])) == 19
