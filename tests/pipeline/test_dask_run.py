"""``run_batch(scheduler=...)`` / ``rovertrack run --scheduler`` (rovertrack/pipeline/on_dask.py):
the same outputs and ``--resume`` as a local run, the workers' view of OUT checked first, and
one-line errors for a scheduler that cannot serve."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.errors import ConfigError, OutputError
from rovertrack.pipeline import on_dask, run_batch
from rovertrack.results.frames import timing_columns
from tests.pipeline.conftest import copy_traverse

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """One in-process worker with two threads, on loopback only."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=":0",
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def two(small_traverse: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("dask_inputs")
    return [small_traverse, copy_traverse(small_traverse, root / "again")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _frames(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    drop = set(timing_columns())
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def _metrics(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text(encoding="utf-8"))
    for k in ("runtime_s", "timing", "provenance"):  # timings, and the command line
        doc.pop(k)
    return dict(doc)


def test_dask_run_gives_the_local_outputs_and_resumes(
    two: list[Path], scheduler: str, tmp_path: Path
) -> None:
    local = run_batch(two[:1], tmp_path / "local", quiet=True)
    remote = run_batch(two, tmp_path / "dask", quiet=True, scheduler=scheduler)
    assert [o.status for o in remote.outcomes] == ["ok", "ok"]
    assert [o.name for o in remote.outcomes] == ["small", "again"]
    a, b = tmp_path / "local" / "small", tmp_path / "dask" / "small"
    assert len(_frames(a / "frames.csv")) == 8
    assert _frames(a / "frames.csv") == _frames(b / "frames.csv")
    assert _frames(a / "frames.csv") == _frames(tmp_path / "dask" / "again" / "frames.csv")
    assert _metrics(a / "metrics.json") == _metrics(b / "metrics.json")
    assert sorted(p.name for p in (a / "overlays").iterdir()) == sorted(
        p.name for p in (b / "overlays").iterdir()
    )
    assert [o.status for o in local.outcomes] == ["ok"]
    doc = json.loads(remote.summary_json.read_text(encoding="utf-8"))
    assert [r["traverse"] for r in doc["traverses"]] == ["small", "again"]
    assert not list((tmp_path / "dask").glob(f"{on_dask.PROBE_PREFIX}*"))  # probes removed
    # --resume on the cluster: nothing redone; a removed overlay is drawn again, only it.
    out = tmp_path / "dask"
    frames = out / "small" / "frames.csv"
    t0 = frames.stat().st_mtime_ns
    victim = sorted((out / "again" / "overlays").iterdir())[3]
    victim.unlink()
    again = run_batch(two, out, quiet=True, resume=True, scheduler=scheduler)
    work = {o.name: o.work for o in again.outcomes}
    assert work["small"].tracked_images == 0 and work["small"].overlays_drawn == 0
    assert work["again"].tracked_images == 0 and work["again"].overlays_drawn == 1
    assert victim.is_file() and frames.stat().st_mtime_ns == t0
    assert _frames(frames) == _frames(tmp_path / "local" / "small" / "frames.csv")


def test_workers_that_cannot_see_out_stop_the_run(
    two: list[Path], scheduler: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    real = on_dask._write_probe

    def misplaced(path: Path, token: str) -> None:  # as if OUT were another machine's folder
        real(elsewhere / path.name, token)

    monkeypatch.setattr(on_dask, "_write_probe", misplaced)
    out = tmp_path / "out"
    with pytest.raises(OutputError) as err:
        run_batch(two, out, quiet=True, scheduler=scheduler)
    text = str(err.value)
    assert "\n" not in text and "cannot read the probe file there" in text
    assert f"{out.resolve()}" in text and "shared by the workers" in text
    assert not (out / "small").exists() and not (out / "summary.csv").exists()  # no work done


def test_the_worker_check_names_a_traverse_it_cannot_see(tmp_path: Path) -> None:
    token = "t0k3n"
    on_dask._write_probe(tmp_path / ".probe", token)
    missing = str(tmp_path / "not_here")
    ans = on_dask._probe(str(tmp_path), ".probe", token, [missing])
    assert ans["problem"] == f"{missing}: no traverse.yaml there" and ans["reply"]
    assert (tmp_path / ans["reply"]).read_text().strip() == token
    other = on_dask._probe(str(tmp_path), ".probe", "another", [])
    assert "another folder of that name" in other["problem"]


def test_a_scheduler_without_workers_is_a_one_line_error(two: list[Path], tmp_path: Path) -> None:
    from distributed import LocalCluster

    lonely = LocalCluster(
        n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=":0"
    )
    with lonely, pytest.raises(ConfigError) as err:
        run_batch(
            two[:1], tmp_path / "o", quiet=True, scheduler=lonely.scheduler_address,
            connect_timeout_s=0.5,
        )  # fmt: skip
    assert "no dask worker joined the scheduler within 0.5 s; start one with" in str(err.value)


def test_unreachable_scheduler_exits_2_in_one_line(two: list[Path], tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "rovertrack.cli.main", "run", str(two[0]), "-o",
           str(tmp_path / "o"), "--scheduler", address, "--connect-timeout", "1"]  # fmt: skip
    # A hang would raise TimeoutExpired here (a guard, not a speed measurement).
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=90)
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith(f"error: --scheduler {address}: cannot reach a dask scheduler")
    assert "or use --jobs" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert res.stdout == "" and not (tmp_path / "o" / "small").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scheduler", "tcp://127.0.0.1"], "--scheduler tcp://127.0.0.1: no port"),
        (["--scheduler", "inproc://x"], "inproc:// addresses exist only inside one"),
        (["--scheduler", "tcp://127.0.0.1:8786", "-j", "2"], "--jobs and --scheduler exclude"),
    ],
)
def test_bad_scheduler_options_exit_2(
    two: list[Path], tmp_path: Path, args: list[str], message: str
) -> None:
    res = CliRunner().invoke(cli, ["run", str(two[0]), "-o", str(tmp_path / "o"), *args])
    assert res.exit_code == 2 and message in res.stderr, res.output
    assert not (tmp_path / "o").exists()
