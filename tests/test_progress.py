"""rovertrack/progress.py and the commands that report through it: a bar on stderr (count, rate,
ETA) on a terminal or with ``--progress``, one line per item elsewhere, nothing with ``--quiet``;
stdout keeps the results only."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.progress import Progress, progress_mode

FAST = ["--preset", "small", "--set", "scenario.target_range_m=3", "--set",
        "scenario.base_placement_moves=1"]  # fmt: skip


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_mode_follows_the_flags_and_the_terminal() -> None:
    assert progress_mode(stream=_Tty()) == "bar"
    assert progress_mode(stream=io.StringIO()) == "log"
    assert progress_mode(force=True, stream=io.StringIO()) == "bar"
    assert progress_mode(quiet=True, stream=_Tty()) == "off"
    assert progress_mode(quiet=True, force=True, stream=_Tty()) == "off"


def test_the_bar_shows_count_rate_eta_and_the_last_item() -> None:
    buf = _Tty()
    with Progress(3, "run", "traverse", mode="bar", stream=buf) as p:
        p.start()
        assert "run: 0/3" in buf.getvalue()
        p.step("a: ok")
        p.message("a: the traverse changed; starting over")
        p.step("b: ok")
        p.step("c: problems")
    text = buf.getvalue()
    last = text.rsplit("\r", 1)[-1]
    assert last.startswith("run: 3/3 |") and "ETA 00:00" in last and "c: problems" in last
    assert "traverse/s" in last or "s/traverse" in last  # the rate
    assert "a: the traverse changed; starting over\n" in text  # kept above the bar
    assert p.done == 3


def test_a_short_estimate_grows() -> None:
    buf = io.StringIO()
    with Progress(2, "simulate", "stop", mode="log", stream=buf) as p:
        for k in range(3):
            p.step(f"stop {k}")
    assert buf.getvalue().splitlines() == ["[1/2] stop 0", "[2/2] stop 1", "[3/3] stop 2"]


def test_off_writes_nothing() -> None:
    buf = _Tty()
    with Progress(2, "run", "traverse", mode="off", stream=buf) as p:
        p.start()
        p.step("a")
        p.note("b: tracking 1/8")
        p.message("note")
    assert buf.getvalue() == ""


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    """A fast small traverse simulated with --progress: its folder, stdout and stderr."""
    out = tmp_path_factory.mktemp("progress") / "small"
    res = CliRunner().invoke(cli, ["simulate", str(out), *FAST, "--progress"])
    assert res.exit_code == 0, res.output
    return out, res.stdout, res.stderr


def test_simulate_draws_the_bar_on_stderr_only(simulated: tuple[Path, str, str]) -> None:
    out, stdout, stderr = simulated
    assert stdout.count("\n") == 1 and stdout.startswith(f"{out}: ") and "stops in" in stdout
    assert "simulate: 0/" in stderr and "ETA" in stderr and "stop/s" in stderr + "s/stop"
    final = stderr.rstrip("\n").rsplit("\r", 1)[-1]
    done, total = final.split(": ", 1)[1].split(" ", 1)[0].split("/")
    assert done == total and int(total) >= 4  # panorama, >= 2 approach stops, 1 base move


def test_run_bar_log_and_quiet(simulated: tuple[Path, str, str], tmp_path: Path) -> None:
    traverse = simulated[0]
    out = tmp_path / "run"
    forced = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out), "--progress"])
    assert forced.exit_code == 0, forced.output
    assert "run: 0/1 |" in forced.stderr and "run: 1/1 |" in forced.stderr
    assert "ETA" in forced.stderr and "small: ok" in forced.stderr
    assert "small: tracking " in forced.stderr  # the running traverse's images, in the note
    assert "ETA" not in forced.stdout and "\r" not in forced.stdout
    assert forced.stdout.strip().splitlines()[-1] == str(out / "summary.csv")
    # Not a terminal (CliRunner's stderr): one line per traverse, no bar.
    log = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out), "--resume"])
    assert log.exit_code == 0, log.output
    assert log.stderr == "[1/1] small: ok\n"
    quiet = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out), "--resume", "-q"])
    assert quiet.exit_code == 0 and quiet.stderr == ""
    assert quiet.stdout == f"{out / 'summary.csv'}\n"
    both = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out), "-q", "--progress"])
    assert both.exit_code == 2 and "--quiet and --progress exclude each other" in both.stderr


def test_tune_trials_go_to_the_bar_not_stdout(
    simulated: tuple[Path, str, str], tmp_path: Path
) -> None:
    pytest.importorskip("optuna")
    space = tmp_path / "space.yaml"
    space.write_text(
        "lk_levels: 1\nncc_level: 0\nncc_template_half_px: {type: int, low: 8, high: 12}\n"
    )
    args = ["tune", str(simulated[0]), "-o", str(tmp_path / "t"), "--trials", "2", "--space",
            str(space), "--seed", "0", "--startup-trials", "1"]  # fmt: skip
    res = CliRunner().invoke(cli, [*args, "--progress"])
    assert res.exit_code == 0, res.output
    assert "tune: 2/2 |" in res.stderr and "ETA" in res.stderr and "best " in res.stderr
    lines = res.stdout.strip().splitlines()
    assert not any(line.startswith("trial ") or "\r" in line for line in lines)
    assert lines[-1] == str(tmp_path / "t" / "best_params.yaml")
    more = [*args[:5], "3", *args[6:]]  # one more trial, the same study
    quiet = CliRunner().invoke(cli, [*more, "-q"])
    assert quiet.exit_code == 0 and quiet.stderr == "", quiet.output
    assert quiet.stdout == f"{tmp_path / 't' / 'best_params.yaml'}\n"
