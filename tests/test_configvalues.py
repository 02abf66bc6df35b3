"""Tests of rovertrack.configvalues (typed config values shared by every config tree)."""

from __future__ import annotations

import pytest
import yaml

from rovertrack.configvalues import add_number_resolver, coerce, load_yaml, parse_value, show
from rovertrack.errors import ConfigError


def test_values_of_each_type() -> None:
    assert coerce(3, float, "k") == 3.0 and isinstance(coerce(3, float, "k"), float)
    assert coerce([1, 2], tuple[int, ...], "k") == (1, 2)
    assert coerce([1.5, 2], tuple[float, float], "k") == (1.5, 2.0)
    assert coerce(None, int | None, "k") is None and coerce(4, int | None, "k") == 4
    assert coerce(True, bool, "k") is True and coerce("a", str, "k") == "a"


@pytest.mark.parametrize(
    ("value", "tp", "message"),
    [
        (True, int, "k: expected int, got True"),
        (1, bool, "k: expected bool, got 1"),
        (float("inf"), float, "k: expected a finite number"),
        ([1, "x"], tuple[int, ...], "k: expected a list of integers"),
        (7, tuple[int, ...], "k: expected a list of integers, got 7"),
        ([1.0], tuple[float, float], "k: expected 2 values, got [1.0]"),
    ],
)
def test_bad_values_name_the_key(value: object, tp: object, message: str) -> None:
    with pytest.raises(ConfigError, match="^" + message.replace("[", r"\[").replace("]", r"\]")):
        coerce(value, tp, "k")


def test_show_cuts_long_values() -> None:
    assert show("x" * 100).endswith("...") and len(show("x" * 100)) == 60
    assert show([1, 2]) == "[1, 2]"


def test_unsupported_type_is_a_bug() -> None:
    with pytest.raises(TypeError, match="unsupported field type"):
        coerce(1, dict, "k")


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("6e-1", 0.6), ("1e12", 1e12), ("1.5e3", 1500.0), ("-2E+3", -2000.0), (".5e1", 5.0),
        ("0.25", 0.25), ("7", 7), ("1_000", 1000), ("[1e3, 2]", [1000.0, 2]), ("e5", "e5"),
        ("1e", "1e"), ("abc", "abc"), ("true", True), ("'6e-1'", "6e-1"),
    ],
)  # fmt: skip
def test_numbers_are_read_as_python_and_yaml_1_2_write_them(text: str, value: object) -> None:
    got = load_yaml(text)
    assert got == value and type(got) is type(value)
    assert parse_value("k", text) == value


def test_the_resolver_changes_only_the_loader_it_is_given() -> None:
    class Loader(yaml.SafeLoader):
        pass

    add_number_resolver(Loader)
    assert yaml.load("x: 6e-1", Loader=Loader) == {"x": 0.6}
    assert yaml.safe_load("x: 6e-1") == {"x": "6e-1"}  # PyYAML's own loader is untouched


def test_set_values_that_do_not_parse_name_the_key() -> None:
    assert parse_value("k", "  ") is None
    with pytest.raises(ConfigError, match=r"^--set k: cannot parse value '\[1, 2': "):
        parse_value("k", "[1, 2")


def test_round_floats_are_integers() -> None:
    assert coerce(1e3, int, "k") == 1000 and isinstance(coerce(1e3, int, "k"), int)
    assert coerce([8.0, 12], tuple[int, ...], "k") == (8, 12)
    with pytest.raises(ConfigError, match=r"^k: expected int, got 2\.5"):
        coerce(2.5, int, "k")
    with pytest.raises(ConfigError, match=r"^k: expected int, got 1e\+20"):
        coerce(1e20, int, "k")  # not an exact integer as a float
    with pytest.raises(ConfigError, match=r"^k: expected a list of integers"):
        coerce([1.5], tuple[int, ...], "k")


def test_tracker_and_simulator_settings_take_exponents_and_name_the_range() -> None:
    from rovertrack.sim.config import load_config
    from rovertrack.tracking.params import load_params

    assert load_params(None, ["ncc_min_score=6e-1"]).ncc_min_score == 0.6
    assert load_params(None, ["lk_max_iterations=5e1"]).lk_max_iterations == 50
    with pytest.raises(
        ConfigError, match=r"ncc_min_score: expected a number in \(-1, 1\), got 1000000000000\.0"
    ):
        load_params(None, ["ncc_min_score=1e12"])
    assert load_config("small", overrides=["scenario.step_m=7e-1"]).scenario.step_m == 0.7
