"""``rovertrack tune``: a sweep on a real dask cluster, interruption, bad input
(rovertrack/cli/tune.py)."""

from __future__ import annotations

import csv
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest
from click.testing import CliRunner

from rovertrack.cli import main as cli_main
from rovertrack.cli.main import cli
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate
from rovertrack.tracking.params import load_params

REPO = Path(__file__).resolve().parents[2]
SMALL = ["scenario.step_m=1.0", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1"]
SPACE = """\
lk_levels: 1
ncc_level: 0
ncc_template_half_px: {type: int, low: 8, high: 16}
lk_template_half_px: {type: categorical, choices: [[4, 5, 6], [3, 4], [5, 7]]}
ncc_min_score: {type: float, low: 0.3, high: 0.8}
"""


def test_tune_is_registered() -> None:
    assert cli_main._COMMANDS["tune"][:2] == ("rovertrack.cli.tune", "tune")


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    root = tmp_path_factory.mktemp("tune")
    paths = []
    for seed in (5, 6):
        simulate(load_config("small", seed=seed, overrides=SMALL), root / f"t{seed}")
        paths.append(root / f"t{seed}")
    (root / "space.yaml").write_text(SPACE)
    return paths, root / "space.yaml"


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        yield cluster.scheduler_address


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_sweep_on_a_dask_cluster(
    setup: tuple[list[Path], Path], scheduler: str, tmp_path: Path
) -> None:
    paths, space = setup
    out = tmp_path / "tune"
    args = [
        "tune",
        *map(str, paths),
        "-o",
        str(out),
        "--trials",
        "5",
        "--space",
        str(space),
        "--scheduler",
        scheduler,
        "--seed",
        "0",
        "--startup-trials",
        "3",
    ]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    lines = res.output.strip().splitlines()
    assert sum("] trial " in line for line in lines) == 5  # the progress log, on stderr
    assert not any(line.startswith("trial ") for line in res.stdout.splitlines())
    assert lines[-1] == str(out / "best_params.yaml")
    assert {p.name for p in out.iterdir()} >= {
        "study.db",
        "best_params.yaml",
        "trials.csv",
        "report.html",
    }
    study = optuna.load_study(study_name="rovertrack-tune", storage=f"sqlite:///{out}/study.db")
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 5  # all trials, none lost
    assert sorted(t.number for t in study.trials) == list(range(5))
    assert math.isfinite(study.best_value) and study.best_value < 20.0  # px
    with (out / "trials.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 5
    # best_params.yaml is a parameter file for track (and run).
    params = load_params(out / "best_params.yaml")
    assert params.lk_levels == 1 and 8 <= params.ncc_template_half_px <= 16
    tracked = CliRunner().invoke(
        cli,
        [
            "track",
            str(paths[0]),
            "-o",
            str(tmp_path / "tr"),
            "--params",
            str(out / "best_params.yaml"),
            "-q",
        ],
    )
    assert tracked.exit_code == 0, tracked.output
    # A rerun with more trials continues the same study on the cluster.
    again = list(args)
    again[args.index("--trials") + 1] = "7"
    more = CliRunner().invoke(cli, [*again, "-q"])
    assert more.exit_code == 0, more.output
    study = optuna.load_study(study_name="rovertrack-tune", storage=f"sqlite:///{out}/study.db")
    assert len(study.trials) == 7 and {t.state.name for t in study.trials} == {"COMPLETE"}


def test_interrupted_sweep_keeps_trials_and_writes_outputs(
    setup: tuple[list[Path], Path], tmp_path: Path
) -> None:
    paths, space = setup
    out = tmp_path / "tune"
    cmd = [
        sys.executable,
        "-m",
        "rovertrack.cli.main",
        "tune",
        str(paths[0]),
        "-o",
        str(out),
        "--trials",
        "40",
        "--space",
        str(space),
    ]
    log = tmp_path / "log.txt"
    with log.open("wb") as fh:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT)
    try:
        for _ in range(600):
            if log.read_text().count("complete:") >= 2 or proc.poll() is not None:
                break
            time.sleep(0.05)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc == 130, text
    assert "interrupt: finishing the running trials" in text
    assert "interrupted: finished trials are kept; rerun to continue" in text
    assert (out / "best_params.yaml").is_file() and (out / "report.html").is_file()
    with (out / "trials.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    done = sum(r["state"] == "COMPLETE" for r in rows)
    assert 2 <= done < 40
    assert {r["state"] for r in rows} == {"COMPLETE"}  # the running trial was let finish


def test_bad_space_names_the_parameter(setup: tuple[list[Path], Path], tmp_path: Path) -> None:
    paths, _ = setup
    bad = tmp_path / "bad.yaml"
    for text, message in [
        ("lk_levles: {type: int, low: 1, high: 2}", "lk_levles: unknown parameter"),
        ("ncc_min_score: {type: float, low: 0.9, high: 0.2}", "ncc_min_score: expected low < high"),
    ]:
        bad.write_text(text)
        res = CliRunner().invoke(
            cli,
            [
                "tune",
                str(paths[0]),
                "-o",
                str(tmp_path / "o"),
                "--trials",
                "2",
                "--space",
                str(bad),
            ],
        )
        assert res.exit_code == 2, res.output
        assert f"error: {bad}: {message}" in res.output
    assert not (tmp_path / "o").exists()


def test_unreachable_scheduler_fails_within_seconds(
    setup: tuple[list[Path], Path], tmp_path: Path
) -> None:
    paths, space = setup
    address = f"tcp://127.0.0.1:{free_port()}"
    cmd = [
        sys.executable,
        "-m",
        "rovertrack.cli.main",
        "tune",
        str(paths[0]),
        "-o",
        str(tmp_path / "o"),
        "--trials",
        "2",
        "--space",
        str(space),
        "--scheduler",
        address,
        "--connect-timeout",
        "2",
    ]
    # A hang would raise TimeoutExpired here (a guard, not a speed measurement).
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=90)
    assert res.returncode == 2, res.stderr
    assert f"error: --scheduler {address}: cannot reach a dask scheduler within 2 s" in res.stderr


def test_workers_and_scheduler_exclude_each_other(
    setup: tuple[list[Path], Path], tmp_path: Path
) -> None:
    paths, _ = setup
    res = CliRunner().invoke(
        cli,
        [
            "tune",
            str(paths[0]),
            "-o",
            str(tmp_path / "o"),
            "--trials",
            "1",
            "--workers",
            "2",
            "--scheduler",
            "tcp://h:1",
        ],
    )
    assert res.exit_code == 2 and "--workers and --scheduler exclude each other" in res.output


def test_traverse_without_designation_is_bad_input(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        cli, ["tune", str(tmp_path), "-o", str(tmp_path / "o"), "--trials", "1"]
    )
    assert res.exit_code == 2 and res.output.startswith("error: ")
