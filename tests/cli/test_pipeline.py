"""``rovertrack run / report / video`` (rovertrack/cli/pipeline.py): exit codes and outputs."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from rovertrack.cli import main as cli_main
from rovertrack.cli.main import cli


def test_commands_are_registered() -> None:
    for name in ("run", "report", "video"):
        assert cli_main._COMMANDS[name][0] == "rovertrack.cli.pipeline"


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli_pipeline") / "small"
    res = CliRunner().invoke(cli, ["simulate", str(out), "--preset", "small", "-q"])
    assert res.exit_code == 0, res.output
    return out


def test_run_report_video_and_resume(traverse: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out)])
    assert res.exit_code == 0, res.output
    lines = res.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["traverse", "status"]
    assert lines[1].split()[:2] == ["small", "ok"]
    assert lines[-1] == str(out / "summary.csv")
    assert "[1/1] small: ok" in res.stderr  # the progress log line (stderr is not a tty)
    frames = out / "small" / "frames.csv"
    t0 = frames.stat().st_mtime_ns
    again = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(out), "--resume", "-q"])
    assert again.exit_code == 0 and again.stdout.strip() == str(out / "summary.csv")
    assert again.stderr == "" and frames.stat().st_mtime_ns == t0  # nothing redone
    rep = CliRunner().invoke(cli, ["report", str(out)])
    assert rep.exit_code == 0 and rep.stdout.strip() == str(out / "report.html")
    vid = CliRunner().invoke(cli, ["video", str(out), "-o", str(tmp_path / "v.mp4")])
    assert vid.exit_code == 0, vid.output
    assert vid.stdout.startswith("8 frames, 1024x576")
    assert (tmp_path / "v.mp4").stat().st_size > 1000
    # Other parameters: --resume says it starts over.
    other = ["run", str(traverse), "-o", str(out), "--resume", "--set", "ncc_min_score=0.7"]
    changed = CliRunner().invoke(cli, other)
    assert changed.exit_code == 0 and "starting over" in changed.stderr
    assert frames.stat().st_mtime_ns != t0


def test_an_interrupted_run_says_how_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, traverse: Path
) -> None:
    import rovertrack.pipeline as pipeline

    def interrupted(*a: Any, **kw: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "run_batch", interrupted)
    res = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(tmp_path / "o")])
    assert res.exit_code == 130 and "--resume" in res.stderr


def test_a_missing_image_completes_with_exit_1(traverse: Path, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged"
    shutil.copytree(traverse, damaged)
    (damaged / "images/mast_left/000003.png").unlink()
    res = CliRunner().invoke(cli, ["run", str(damaged), "-o", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 1, res.output
    assert (tmp_path / "o" / "damaged" / "metrics.json").is_file()  # the run completed
    summary = (tmp_path / "o" / "summary.csv").read_text()
    assert "problems" in summary and "000003.png" in summary


def test_bad_input_exits_2(traverse: Path, tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    res = CliRunner().invoke(cli, ["run", str(tmp_path / "empty"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and res.stderr.startswith("error: ") and "traverse.yaml" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    bad = CliRunner().invoke(cli, ["run", str(traverse), "-o", str(tmp_path / "o"),
                                   "--set", "no_such_key=1"])  # fmt: skip
    assert bad.exit_code == 2 and "no_such_key" in bad.stderr
    meth = CliRunner().invoke(cli, ["run", str(traverse), "--method", "nope", "-o", "x"])
    assert meth.exit_code == 2 and "unknown tracking method" in meth.stderr
    nothing = CliRunner().invoke(cli, ["report", str(tmp_path / "empty")])
    assert nothing.exit_code == 2 and "expected a rovertrack run output" in nothing.stderr
    assert CliRunner().invoke(cli, ["run", str(tmp_path / "absent")]).exit_code == 2


def test_no_traverse_runs_the_cached_default(
    traverse: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rovertrack.pipeline as pipeline

    seen: list[Any] = []

    def fake_default(cache_dir: Path, **kw: Any) -> Path:
        seen.append(cache_dir)
        return traverse

    monkeypatch.setattr(pipeline, "default_traverse", fake_default)
    monkeypatch.setenv("ROVERTRACK_CACHE", str(tmp_path / "cache"))
    res = CliRunner().invoke(cli, ["run", "-o", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 0, res.output
    assert seen == [tmp_path / "cache"] and (tmp_path / "o" / "small" / "metrics.json").exists()
