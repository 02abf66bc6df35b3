"""Navigation over a simulated traverse and the ``rovertrack navigate`` command."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import Traverse
from rovertrack.geometry import apply, invert
from rovertrack.navigation.report import navigation_section
from rovertrack.navigation.run import designated_target, navigate_traverse


def test_designated_target_is_near_the_true_one(nav_traverse: Traverse) -> None:
    t = designated_target(nav_traverse)
    assert nav_traverse.target_world is not None
    assert np.linalg.norm(t - nav_traverse.target_world) < 0.1  # m, 2 m away


def test_navigate_traverse(nav_traverse: Traverse) -> None:
    tr = nav_traverse
    stops = navigate_traverse(tr)
    assert [s.stop for s in stops] == sorted({c.stop for c in tr.captures})
    first = stops[0]
    assert first.pairs == ("mast",) and first.grid is not None and first.choice is not None
    # The goal: 1 m short of the target, as the rover saw it from the start.
    cap0 = [c for c in tr.captures if c.stop == 0][-1]
    assert tr.target_world is not None
    t_map = apply(invert(first.T_world_from_map), tr.target_world)
    assert np.hypot(*t_map[:2]) - np.hypot(*first.goal_xy) == pytest.approx(1.0, abs=0.1)
    assert cap0.stage == "panorama"
    assert math.isfinite(first.driven_length_m) and math.isnan(stops[-1].driven_length_m)
    row = first.row()
    assert row["time_ms"] == pytest.approx(row["map_ms"] + row["arcs_ms"])


def test_cli_writes_its_outputs(nav_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "nav"
    res = CliRunner().invoke(cli, ["navigate", str(nav_path), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output.strip().splitlines()[-1] == str(out / "navigation.json")
    with (out / "navigation.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3
    for r in rows:
        assert (out / r["overlay"]).is_file()
        assert r["status"] in ("ok", "at_goal", "no_safe_arc", "no_cloud")
    doc = json.loads((out / "navigation.json").read_text())
    assert doc["goal_source"] == "designation" and len(doc["stops"]) == 3
    assert doc["stops"][0]["arcs_evaluated"]
    html = navigation_section(out)
    assert html is not None and "<table" in html and "data:image/png;base64," in html
    assert navigation_section(tmp_path) is None


def test_cli_goal_option(nav_path: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(
        cli,
        [
            "navigate",
            str(nav_path),
            "-o",
            str(tmp_path),
            "--goal",
            "6",
            "3",
            "-q",
            "--pair",
            "mast",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "navigation.json").read_text())
    assert doc["goal_source"] == "--goal"
    assert doc["stops"][1]["status"] == "no_cloud" or doc["stops"][1]["pairs"] == "mast"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--goal", "1", "nan"], "error: --goal: expected two finite numbers"),
        (["--standoff-m", "-1"], "error: --standoff-m: expected a distance >= 0 m"),
        (["--pair", "nope"], "no stereo pair 'nope' in the rover"),
    ],
)
def test_cli_bad_input(nav_path: Path, tmp_path: Path, args: list[str], message: str) -> None:
    res = CliRunner().invoke(cli, ["navigate", str(nav_path), "-o", str(tmp_path / "o"), *args])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert lines[-1].startswith("error: ") and message in lines[-1]


def test_cli_not_a_traverse(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["navigate", str(tmp_path), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1].startswith("error: ")


def test_driven_arc_only_for_forward_moves(nav_traverse: Traverse) -> None:
    for s in navigate_traverse(nav_traverse, pairs=("hazcam_front",)):
        dx, dy = s.driven_xy
        if math.isfinite(s.driven_length_m):
            assert dx > 0 and abs(dy) <= dx
            k, L = s.driven_curvature, s.driven_length_m
            assert math.hypot(dx, dy) - 1e-9 <= L
            if abs(k) > 1e-9:  # the end of the arc is the next stop
                assert math.isclose(math.sin(k * L) / k, dx, abs_tol=1e-9)
        elif math.isfinite(dx):
            assert dx <= 0 or abs(dy) > dx
