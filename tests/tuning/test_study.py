"""Studies in their storage and the sweeps that run their trials: counting, resuming, local
worker processes, bad input (rovertrack/tuning/study.py, rovertrack/tuning/sweep.py)."""

from __future__ import annotations

import dataclasses
import math
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

from rovertrack.errors import ConfigError
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate
from rovertrack.tuning import _deps
from rovertrack.tuning.space import load_space
from rovertrack.tuning.study import (
    SweepConfig,
    finished_trials,
    get_storage,
    open_study,
    storage_url,
)
from rovertrack.tuning.sweep import run_sweep, run_trial

REPO = Path(__file__).resolve().parents[2]
SMALL = ["scenario.step_m=1.0", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1"]
# Small-image tracker settings (tests/tracking/test_run.py) and a few searched parameters.
SPACE = """\
lk_levels: 1
ncc_level: 0
ncc_template_half_px: {type: int, low: 8, high: 16}
lk_template_half_px: {type: categorical, choices: [[4, 5, 6], [3, 4], [5, 7]]}
ncc_min_score: {type: float, low: 0.3, high: 0.8}
lk_step_limit_px: {type: float, low: 0.5, high: 4.0, log: true}
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("study")
    simulate(load_config("small", seed=4, overrides=SMALL), root / "trav")
    (root / "space.yaml").write_text(SPACE)
    return root / "trav", root / "space.yaml"


def make_config(setup: tuple[Path, Path], out: Path, **kw: object) -> SweepConfig:
    trav, space = setup
    base = SweepConfig(
        storage=storage_url(out),
        study_name="t",
        traverses=(str(trav),),
        space=load_space(space),
        seed=1,
        startup_trials=3,
    )
    return dataclasses.replace(base, **kw)  # type: ignore[arg-type]


def states(config: SweepConfig) -> dict[str, int]:
    out: dict[str, int] = {}
    for t in open_study(config).trials:
        out[t.state.name] = out.get(t.state.name, 0) + 1
    return out


def test_storage_url_defaults_to_an_absolute_sqlite_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert storage_url("tune") == f"sqlite:///{tmp_path / 'tune' / 'study.db'}"
    assert storage_url("tune", "postgresql://h/db") == "postgresql://h/db"


def test_three_on_two_processes_then_three_more(setup: tuple[Path, Path], tmp_path: Path) -> None:
    config = make_config(setup, tmp_path)
    seen: list[int] = []
    first = run_sweep(config, 3, workers=2, on_trial=lambda o: seen.append(o.number))
    assert (first.finished_before, first.ran, first.finished) == (0, 3, 3)
    assert sorted(seen) == [0, 1, 2]
    study = open_study(config)
    assert study.trials[0].user_attrs["origin"] == "defaults"
    before = {t.number: (t.params, t.value) for t in study.trials}
    second = run_sweep(config, 6)  # in this process
    assert (second.finished_before, second.ran, second.finished) == (3, 3, 6)
    trials = open_study(config).trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 6
    assert {t.number: (t.params, t.value) for t in trials[:3]} == before  # nothing lost
    assert second.best_value == min(t.value for t in trials) and math.isfinite(second.best_value)
    ev = trials[0].user_attrs["evaluation"]
    assert ev["objective"] == "p95" and ev["images"] >= 4 and ev["value"] == trials[0].value
    # Enough already: nothing runs.
    third = run_sweep(config, 4)
    assert (third.ran, third.finished) == (0, 6)


def test_killed_sweep_continues(setup: tuple[Path, Path], tmp_path: Path) -> None:
    trav, space = setup
    cmd = [
        sys.executable,
        "-m",
        "rovertrack.cli.main",
        "tune",
        str(trav),
        "-o",
        str(tmp_path),
        "--trials",
        "10",
        "--space",
        str(space),
        "--seed",
        "2",
        "--study",
        "t",
        "-q",
    ]
    log = tmp_path / "stderr.txt"
    with log.open("wb") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
    config = make_config(setup, tmp_path, seed=2, startup_trials=10)
    try:
        done = 0
        for _ in range(600):
            if (tmp_path / "study.db").exists():
                try:  # read only: the subprocess owns the study
                    seen = optuna.load_study(study_name="t", storage=get_storage(config.storage))
                    done = finished_trials(seen)
                except (KeyError, ConfigError):
                    done = 0  # the file exists, its tables or the study not yet
            if done >= 2 or proc.poll() is not None:
                break
            time.sleep(0.05)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGKILL)  # no clean-up at all
    finally:
        proc.wait(timeout=30)
    killed = open_study(config).trials
    kept = {t.number: (t.params, t.value) for t in killed if t.state.name == "COMPLETE"}
    assert 2 <= len(kept) < 10
    summary = run_sweep(config, 10)
    assert summary.finished_before == len(kept) and summary.finished == 10
    trials = open_study(config).trials
    assert {t.number: (t.params, t.value) for t in trials if t.number in kept} == kept
    # The trial the kill interrupted stays RUNNING until its heartbeat is stale, then FAIL;
    # it never counts.
    counts = states(config)
    assert counts["COMPLETE"] == 10 and set(counts) <= {"COMPLETE", "RUNNING", "FAIL"}


def test_infeasible_trials_are_pruned_and_count(setup: tuple[Path, Path], tmp_path: Path) -> None:
    space = load_space(setup[1])
    bad = dataclasses.replace(space, fixed={**space.fixed, "ncc_level": 4})  # 8-16 px < 32 px
    config = make_config(setup, tmp_path, space=bad)
    open_study(config)  # the driver creates the study; workers load it
    outcome = run_trial(config, 0)
    assert outcome.state == "PRUNED" and "expected at least 32" in outcome.note
    assert finished_trials(open_study(config)) == 1


def test_study_made_for_something_else_is_refused(setup: tuple[Path, Path], tmp_path: Path) -> None:
    config = make_config(setup, tmp_path)
    open_study(config)
    with pytest.raises(ConfigError, match=r"study 't' was made with other objective"):
        open_study(dataclasses.replace(config, objective="median"))
    with pytest.raises(ConfigError, match=r"other traverses"):
        open_study(dataclasses.replace(config, traverses=("/elsewhere",)))


def test_bad_counts_and_storage(setup: tuple[Path, Path], tmp_path: Path) -> None:
    config = make_config(setup, tmp_path)
    with pytest.raises(ConfigError, match=r"--trials: expected an integer >= 1, got 0"):
        run_sweep(config, 0)
    with pytest.raises(ConfigError, match=r"--workers: expected an integer >= 1"):
        run_sweep(config, 1, workers=0)
    bad = dataclasses.replace(config, storage="nosuchdb://user@host/x")
    with pytest.raises(ConfigError, match=r"--storage nosuchdb://user@host/x: cannot open"):
        open_study(bad)


def test_unreachable_scheduler_is_a_clear_error(setup: tuple[Path, Path], tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ConfigError, match=rf"--scheduler tcp://127.0.0.1:{port}: cannot reach"):
        run_sweep(
            make_config(setup, tmp_path),
            1,
            scheduler=f"tcp://127.0.0.1:{port}",
            connect_timeout_s=1.0,
        )
    assert not (tmp_path / "study.db").exists()  # failed before touching the storage


def test_missing_extra_names_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna -> ImportError
    with pytest.raises(_deps.MissingExtraError, match=r"pip install 'rovertrack\[tune\]'"):
        _deps.import_optuna()
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"--scheduler.*rovertrack\[tune\]"):
        _deps.import_distributed()
    assert optuna.__name__ == "optuna"


def test_sqlite_transactions_take_the_write_lock(tmp_path: Path) -> None:
    # optuna reads, then updates a waiting trial; with pysqlite's deferred BEGIN two processes
    # could both take it. Every transaction of ours holds the write lock from its start.
    url = storage_url(tmp_path)
    storage = get_storage(url)
    optuna.create_study(storage=storage, study_name="lock")
    with storage.engine.begin() as conn:
        conn.exec_driver_sql("SELECT 1")  # a read, inside a transaction
        other = sqlite3.connect(tmp_path / "study.db", timeout=0.1)
        try:
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")
        finally:
            other.close()
    other = sqlite3.connect(tmp_path / "study.db", timeout=0.1)
    other.execute("BEGIN IMMEDIATE")  # free again once the transaction ended
    other.rollback()
    other.close()


def test_stop_lets_running_trials_finish(setup: tuple[Path, Path], tmp_path: Path) -> None:
    config = make_config(setup, tmp_path)
    seen: list[object] = []
    summary = run_sweep(config, 8, workers=2, on_trial=seen.append, stop=lambda: len(seen) >= 1)
    assert 1 <= summary.ran < 8 and summary.ran == len(seen)
    assert summary.finished == summary.ran  # every started trial finished and was stored
    assert set(states(config)) == {"COMPLETE"}
    again = run_sweep(config, 8)  # and the study goes on from there
    assert again.finished_before == summary.ran and again.finished == 8


def test_defaults_trial_is_queued_again_after_a_failure(
    setup: tuple[Path, Path], tmp_path: Path
) -> None:
    config = make_config(setup, tmp_path)
    study = open_study(config)
    (waiting,) = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert waiting.user_attrs["origin"] == "defaults"
    open_study(config)  # still queued: not twice
    assert len(open_study(config).trials) == 1
    study._storage.set_trial_state_values(waiting._trial_id, optuna.trial.TrialState.FAIL)
    trials = open_study(config).trials
    assert [t.state.name for t in trials] == ["FAIL", "WAITING"]
    assert trials[1].user_attrs["origin"] == "defaults" and trials[1].params == waiting.params


def _open_storage(url: str) -> str:
    from rovertrack.tuning.study import get_storage

    try:
        get_storage(url)
    except ConfigError as err:
        return str(err)
    return ""


def test_processes_opening_a_new_storage_at_once_all_open_it(tmp_path: Path) -> None:
    """Tables created by two processes at the same moment: the later CREATE TABLE meets the
    earlier one's ("already exists", or the schema version row's UNIQUE constraint); get_storage
    opens the storage again instead of failing (without it this failed at once)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(4) as pool:
        pool.map(_open_storage, [f"sqlite:///{tmp_path / 'warm.db'}"])  # start the workers
        for k in range(6):
            url = f"sqlite:///{tmp_path / f'new{k}.db'}"
            assert pool.map(_open_storage, [url] * 4) == [""] * 4
