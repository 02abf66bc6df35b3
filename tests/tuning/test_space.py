"""Search-space files: format, encoding of tuples, validation (rovertrack/tuning/space.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.errors import ConfigError
from rovertrack.tracking.params import TrackerParams
from rovertrack.tuning.space import (
    ParamSpec,
    SearchSpace,
    default_space_path,
    load_space,
    parse_space,
)


class RandomTrial:
    """Stands in for an optuna trial: uniform draws from a seeded generator."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def suggest_float(self, name: str, low: float, high: float, *, step: Any, log: bool) -> float:
        if log:
            return float(np.exp(self.rng.uniform(np.log(low), np.log(high))))
        if step is not None:
            return float(low + step * self.rng.integers(0, round((high - low) / step) + 1))
        return float(self.rng.uniform(low, high))

    def suggest_int(self, name: str, low: int, high: int, *, step: int, log: bool) -> int:
        return int(low + step * self.rng.integers(0, (high - low) // step + 1))

    def suggest_categorical(self, name: str, choices: list[Any]) -> Any:
        return choices[int(self.rng.integers(0, len(choices)))]


def test_default_space_is_shipped_and_valid() -> None:
    assert default_space_path().is_file()
    space = load_space()
    assert space.source == str(default_space_path())
    for name in (
        "ncc_level",
        "ncc_template_half_px",
        "ncc_min_score",
        "lk_template_half_px",
        "lk_step_limit_px",
        "check_3d_max_m",
        "reanchor_scale",
        "lk_combine",
    ):
        assert name in space.names
    assert len(space.fingerprint()) == 16


def test_default_space_holds_the_defaults() -> None:
    # The first trial of a study is the defaults: every searched range must contain them.
    space = load_space()
    raw = space.encode(TrackerParams())
    assert set(raw) == set(space.names)
    assert space.params_for(raw) == TrackerParams()


def test_default_space_samples_are_valid_and_in_range() -> None:
    space = load_space()
    rng = np.random.default_rng(0)
    for _ in range(200):
        raw = space.suggest(RandomTrial(rng))
        params = space.params_for(raw)  # every combination of the default space is feasible
        for spec in space.parameters:
            value = getattr(params, spec.name)
            if spec.kind != "categorical" and spec.scales is None:
                assert spec.low is not None and spec.high is not None
                assert spec.low <= value <= spec.high
            assert spec.encode(value) is not None  # round trip raw -> value -> raw
            assert spec.decode(spec.encode(value)) == value


def test_tuple_encodings() -> None:
    scaled = ParamSpec("lk_template_half_px", "int", 3, 12, scales=(1.0, 1.333, 1.667))
    assert scaled.decode(6) == (6, 8, 10)
    assert scaled.decode(3) == (3, 4, 5)
    assert scaled.encode((6, 8, 10)) == 6
    assert scaled.encode((6, 9)) is None
    dup = ParamSpec("lk_template_half_px", "int", 2, 4, scales=(1.0, 1.2))
    assert dup.decode(2) == (2,)  # round(2.4) == 2: duplicates dropped
    cat = ParamSpec("lk_template_half_px", "categorical", choices=((4, 6), (8,)))
    assert cat.decode("4,6") == (4, 6) and cat.encode((8,)) == "8"
    with pytest.raises(ConfigError, match="not one of the choices"):
        cat.decode("5,7")


def test_fixed_values_and_file_round_trip(tmp_path: Path) -> None:
    text = (
        "lk_levels: 1\nncc_level: 0\nlk_template_half_px: [4, 5]\n"
        "ncc_min_score: {type: float, low: 0.3, high: 0.8}\n"
    )
    path = tmp_path / "s.yaml"
    path.write_text(text)
    space = load_space(path)
    assert space.names == ["ncc_min_score"]
    assert space.fixed == {"lk_levels": 1, "ncc_level": 0, "lk_template_half_px": (4, 5)}
    params = space.params_for({"ncc_min_score": 0.4})
    assert (params.lk_levels, params.lk_template_half_px, params.ncc_min_score) == (1, (4, 5), 0.4)
    again = parse_space(space.to_dict(), "again")
    assert dataclasses.replace(again, source=space.source) == space
    assert again.fingerprint() == space.fingerprint()


BAD: list[tuple[str, str]] = [
    ("lk_levles: {type: int, low: 1, high: 2}", r"s\.yaml: lk_levles: unknown parameter"),
    ("ncc_min_score: {type: float, low: 0.8, high: 0.3}", r"ncc_min_score: expected low < high"),
    ("ncc_min_score: {type: float, low: 0.5, high: 0.5}", r"ncc_min_score: expected low < high"),
    (
        "lk_step_limit_px: {type: float, low: 0.0, high: 2, log: true}",
        r"lk_step_limit_px: a log range needs low > 0",
    ),
    (
        "ncc_min_score: {type: float, low: 0.3, high: 1.5}",
        r"ncc_min_score\.high: expected a number in \(-1, 1\), got 1\.5",
    ),
    ("lk_levels: {type: int, low: 0, high: 3}", r"lk_levels\.low: expected an integer in \[1, 6\]"),
    (
        "lk_combine: {type: categorical, choices: [median, mean]}",
        r"lk_combine\.choices: expected one of median, largest, got 'mean'",
    ),
    ("ncc_min_score: {type: float, low: 0.3, hihg: 0.8}", r"ncc_min_score: unknown key 'hihg'"),
    (
        "ncc_min_score: {type: real, low: 0.3, high: 0.8}",
        r"ncc_min_score\.type: expected one of float, int, categorical",
    ),
    ("ncc_level: {type: float, low: 0, high: 2}", r"ncc_level\.type: an integer parameter"),
    ("lk_levels: {type: int, low: 1.5, high: 3}", r"lk_levels\.low: expected an integer"),
    (
        "ncc_min_score: {type: float, low: 0.3, high: 0.8, step: 0.3}",
        r"ncc_min_score\.step: expected a step that divides",
    ),
    (
        "lk_template_half_px: {type: int, low: 3, high: 8}",
        r"lk_template_half_px: a list-valued parameter needs",
    ),
    (
        "lk_template_half_px: {type: int, low: 1, high: 8, scales: [1.0, 2.0]}",
        r"lk_template_half_px\.low: expected a non-empty list of distinct integers in \[2, 256\]",
    ),
    (
        "lk_template_half_px: {type: categorical, choices: [4, 6]}",
        r"lk_template_half_px\.choices: expected each choice to be a list",
    ),
    ("lk_affine: {type: int, low: 0, high: 1}", r"lk_affine: a bool parameter needs"),
    ("ncc_min_score: {type: categorical, choices: []}", r"ncc_min_score\.choices: expected a non"),
    (
        "ncc_min_score: 2.0\nlk_levels: {type: int, low: 1, high: 2}",
        r"s\.yaml: ncc_min_score: expected a number in \(-1, 1\), got 2\.0",
    ),
    ("lk_levels: 2", r"expected at least one searched parameter"),
    ("[1, 2]", r"s\.yaml: expected a mapping of tracker parameter names"),
    ("", r"s\.yaml: expected a mapping"),
    ("ncc_min_score: {type: float, low: 0.3", r"s\.yaml: not valid YAML"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_space_names_file_and_parameter(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match=message):
        load_space(path)


def test_unreadable_space_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read the search-space file"):
        load_space(tmp_path / "missing.yaml")


def test_infeasible_combination_is_found_per_trial() -> None:
    # Each range is valid on its own; together a 4 px template at level 2 (1 px) is not.
    space = parse_space(
        {
            "ncc_level": {"type": "int", "low": 0, "high": 2},
            "ncc_template_half_px": {"type": "int", "low": 4, "high": 16},
        },
        "s.yaml",
    )
    assert space.params_for({"ncc_level": 0, "ncc_template_half_px": 4}).ncc_level == 0
    with pytest.raises(ConfigError, match=r"trial 7: ncc_template_half_px: expected at least 8"):
        space.params_for({"ncc_level": 2, "ncc_template_half_px": 4}, "trial 7")


def test_encode_skips_values_outside_the_ranges() -> None:
    space = SearchSpace(
        (
            ParamSpec("ncc_min_score", "float", 0.7, 0.9),
            ParamSpec("n_sigma", "float", 2.0, 4.0, step=0.5),
            ParamSpec("lk_combine", "categorical", choices=("largest",)),
        )
    )
    assert space.encode(TrackerParams()) == {"n_sigma": 3.0}  # 0.6 < 0.7, median not a choice
    assert space.encode(TrackerParams(n_sigma=3.2)) == {}  # off the 0.5 grid
