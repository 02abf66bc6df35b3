"""The closed loop: rovertrack decides, the simulator renders and drives (small preset, 256 px)."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.errors import ConfigError
from rovertrack.sim import onboard as onboard_module
from rovertrack.sim.closed_loop import LOOP_JSON, TRAVERSE_DIR, approach, loop_params
from rovertrack.sim.config import load_config
from rovertrack.sim.onboard import LoopParams, Onboard, decide_drive


@pytest.fixture(scope="module")
def placed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any, dict[str, Any]]:
    """A closed loop from 5 m (seed 0), every onboard call's arguments recorded."""
    calls: list[tuple[str, tuple[Any, ...]]] = []
    originals = {}
    for name in ("designate", "point", "track", "plan_drive", "handoff", "plan_base"):
        fn = getattr(Onboard, name)
        originals[name] = fn

        def wrapped(self: Onboard, *a: Any, _fn: Any = fn, _n: str = name, **kw: Any) -> Any:
            calls.append((_n, a + tuple(kw.values())))
            return _fn(self, *a, **kw)

        setattr(Onboard, name, wrapped)
    try:
        out = tmp_path_factory.mktemp("loop") / "seed0"
        res = approach(load_config("small", seed=0), out)
    finally:
        for name, fn in originals.items():
            setattr(Onboard, name, fn)
    return out, res, {"calls": calls}


def test_loop_places_the_tool_within_a_few_cm(placed: tuple[Path, Any, dict[str, Any]]) -> None:
    out, res, _ = placed
    doc = json.loads((out / LOOP_JSON).read_text())
    assert res.status == doc["status"] == "placed", doc["failure"]
    assert doc["failure"] == ""
    # The tool tip (IK, carried by the TRUE pose) against the true target: a 256 px hazard
    # pair sees ~7 mm a pixel at 1.2 m; its stereo range noise there is 2-3 cm (0.6 cm here).
    assert 0 < doc["placement_err_cm"] < 3.0
    handoff = [s["handoff"] for s in doc["per_stop"] if "handoff" in s]
    assert handoff == [{"status": "ok", "reason": "image", "pixel": handoff[0]["pixel"]}]
    tool = np.array(doc["tool_world_m"])
    assert np.linalg.norm(tool - np.array(doc["target_world_true_m"])) * 100 == pytest.approx(
        doc["placement_err_cm"]
    )
    stages = [s["stage"] for s in doc["per_stop"]]
    assert stages[0] == "panorama" and "handoff" in stages and stages[-1] == "base_placement"
    assert doc["stops"] == len(doc["per_stop"]) >= 4
    assert doc["drive_m"] > 3.0 and doc["drive_s"] > 0
    assert all(s["compute_ms"] > 0 for s in doc["per_stop"])
    assert doc["per_stop"][1]["drive"]["kind"] in ("arc", "straight")
    # The arm's joints are within their limits and the IK reached the estimated target.
    arm = doc["arm"]
    assert np.allclose(arm["tool_rover_m"], arm["target_rover_est_m"], atol=1e-4)


def test_loop_writes_a_valid_traverse(placed: tuple[Path, Any, dict[str, Any]]) -> None:
    out, res, _ = placed
    assert res.path == out / TRAVERSE_DIR
    report = validate_traverse(out / TRAVERSE_DIR)
    assert report.ok, report
    tr = open_traverse(out / TRAVERSE_DIR)
    assert tr.target_world is not None
    assert {c.stage for c in tr.captures} == {"panorama", "approach", "handoff", "base_placement"}


def test_decisions_never_read_truth(placed: tuple[Path, Any, dict[str, Any]]) -> None:
    out, _, rec = placed
    tr = open_traverse(out / TRAVERSE_DIR)
    est = [c.T_world_from_rover_est for c in tr.captures]
    true = [np.asarray(c.T_world_from_rover_true) for c in tr.captures if c.stop > 0]
    target = np.asarray(tr.target_world)
    poses = 0
    for name, args in rec["calls"]:
        for a in args:
            if not isinstance(a, np.ndarray):
                continue
            if a.shape == (4, 4) and name != "plan_base":
                poses += 1
                assert any(np.allclose(a, T, atol=1e-9) for T in est), name  # odometry's
                assert not any(np.allclose(a, T, atol=1e-6) for T in true), name
            assert not (a.shape == (3,) and np.allclose(a, target)), name
    assert poses >= 8
    # The decision module imports nothing of the simulator.
    tree = ast.parse(Path(onboard_module.__file__).read_text())
    mods = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in mods if m.startswith("rovertrack.sim")]


def test_unreachable_target_is_flagged(tmp_path: Path) -> None:
    """Stopping 1.4 m short with no base move (the arm reaches 1.03 m from its base, 0.4 m
    ahead of the rover's origin): out of reach, nothing placed."""
    cfg = load_config("small", seed=0, overrides=["scenario.standoff_m=1.4"])
    res = approach(cfg, tmp_path / "far", params=loop_params(cfg, {"base_moves": "0"}))
    doc = json.loads((tmp_path / "far" / LOOP_JSON).read_text())
    assert res.status == doc["status"] == "failed"
    assert doc["failure"] == "out_of_reach"
    assert doc["placement_err_cm"] is None and math.isnan(res.placement_err_cm)
    assert doc["tool_world_m"] == [None, None, None]


def test_occluded_target_ends_with_lost_track(tmp_path: Path) -> None:
    """A boulder hides the target at three stops in a row: a flagged loss, no placement."""
    cfg = load_config("small", seed=0, overrides=["scenario.occluded_stops=[1, 2, 3]"])
    res = approach(cfg, tmp_path / "occ")
    doc = json.loads((tmp_path / "occ" / LOOP_JSON).read_text())
    assert res.status == "failed" and doc["failure"] == "lost_track"
    assert doc["placement_err_cm"] is None
    assert [s["track"] for s in doc["per_stop"][1:4]] != ["tracked"] * 3
    assert validate_traverse(tmp_path / "occ" / TRAVERSE_DIR).ok


def test_cli_runs_and_reports_failures(tmp_path: Path) -> None:
    runner = CliRunner()
    bad = runner.invoke(cli, ["approach", str(tmp_path / "x"), "--preset", "small",
                              "--set", "loop.nope=1"])  # fmt: skip
    assert bad.exit_code == 2 and "loop.nope" in bad.output and "loop keys" in bad.output
    bad = runner.invoke(cli, ["approach", str(tmp_path / "x"), "--set", "loop.max_missed"])
    assert bad.exit_code == 2 and "expected key=value" in bad.output
    far = runner.invoke(
        cli,
        ["approach", str(tmp_path / "far"), "--preset", "small", "-q",
         "--set", "scenario.standoff_m=1.4", "--set", "loop.base_moves=0"],
    )  # fmt: skip
    assert far.exit_code == 1, far.output
    assert "FAILED (out_of_reach)" in far.output


def test_loop_params_bad_values() -> None:
    cfg = load_config("small")
    with pytest.raises(ConfigError, match=r"loop\.max_missed"):
        loop_params(cfg, {"max_missed": "two"})
    with pytest.raises(ConfigError, match="on_no_safe_arc"):
        loop_params(cfg, {"on_no_safe_arc": "fly"})
    with pytest.raises(ConfigError, match="exact or naive"):
        loop_params(cfg, {"pointing": "lazy"})
    with pytest.raises(ConfigError, match="image or geometric"):
        loop_params(cfg, {"handoff": "psychic"})
    with pytest.raises(ValueError, match="standoff_m"):
        LoopParams(standoff_m=-1.0)
    with pytest.raises(ConfigError, match="true or false"):
        loop_params(cfg, {"require_image_handoff": "maybe"})
    p = loop_params(cfg, {"max_missed": "3", "require_image_handoff": "false"})
    assert p.max_missed == 3 and p.standoff_m == cfg.scenario.standoff_m
    assert p.require_image_handoff is False


def test_point_from_arrays() -> None:
    """Exact pointing from arrays: the carried target lands on the left mast image's centre."""
    from rovertrack.pointing import predict_pixel
    from rovertrack.sim.rover import HAZ_CAMERAS, MAST_CAMERAS, default_rig

    rig = default_rig(mast_size=(64, 64), haz_size=(64, 64))
    ob = Onboard(rig, MAST_CAMERAS, HAZ_CAMERAS, LoopParams(straight_step_m=0.5))
    ob.target_world = np.array([4.0, 1.0, 0.0])
    T = np.eye(4)
    q, why = ob.point(T)
    assert q is not None and why == ""
    pred = predict_pixel(rig, MAST_CAMERAS[0], ob.target_world, T, q)
    assert np.allclose(pred.pixel, [31.5, 31.5], atol=1e-6)


def _ground(wall: bool) -> Any:
    """Level ground 0.3-4 m ahead, every 4 cm, with a 0.4 m wall across it at 0.8-0.9 m."""
    x, y = np.meshgrid(np.arange(0.3, 4.0, 0.04), np.arange(-2.0, 2.0, 0.04))
    P = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    if wall:
        xw, yw, zw = np.meshgrid(
            np.arange(0.8, 0.9, 0.02), np.arange(-2.0, 2.0, 0.02), np.arange(-0.4, 0.0, 0.02)
        )
        P = np.vstack([P, np.stack([xw.ravel(), yw.ravel(), zw.ravel()], 1)])
    return P


def test_decide_drive_arc_straight_or_stop() -> None:
    target = np.array([4.0, 1.0, 0.0])
    T = np.eye(4)
    open_ground = decide_drive(_ground(False), T, target, LoopParams())
    assert open_ground.kind == "arc" and open_ground.reason == ""
    assert 0 < open_ground.T_now_from_next[0, 3] <= 1.5
    walled = decide_drive(_ground(True), T, target, LoopParams(straight_step_m=0.5))
    assert walled.kind == "straight" and "no_safe_arc" in walled.reason
    step = walled.T_now_from_next
    assert step[:2, 3] == pytest.approx(0.5 * np.array([4.0, 1.0]) / math.hypot(4.0, 1.0))
    assert math.atan2(step[1, 0], step[0, 0]) == pytest.approx(math.atan2(1.0, 4.0))
    stop = decide_drive(_ground(True), T, target, LoopParams(on_no_safe_arc="stop"))
    assert stop.kind == "none" and "no_safe_arc" in stop.reason
    assert np.array_equal(stop.T_now_from_next, np.eye(4))
    near = decide_drive(_ground(False), T, np.array([1.1, 0.0, 0.0]), LoopParams())
    assert near.kind == "none" and "goal" in near.reason
