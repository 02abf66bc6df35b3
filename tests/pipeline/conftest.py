"""Fixtures of the pipeline tests: one small simulated traverse per session (a few seconds)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest


def simulate_small(out: Path, seed: int | None = None) -> Path:
    """The "small" preset (256 px images, 8 tracked images) simulated into ``out`` (by default
    with the preset's own seed, so that it is the "small" default traverse)."""
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    simulate(load_config("small") if seed is None else load_config("small", seed=seed), out)
    return out


def copy_traverse(src: Path, dst: Path) -> Path:
    """A copy of a traverse that a test may damage."""
    shutil.copytree(src, dst)
    return dst


@pytest.fixture(scope="session")
def small_traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_small(tmp_path_factory.mktemp("pipeline") / "small")


def kill_after_overlays(script: str, args: list[str], part: Path, n: int) -> list[Path]:
    """Run ``script`` in a child process, SIGKILL it once ``part/overlays`` holds ``n`` PNGs.

    Returns the PNGs there after the kill. Fails if the child ends first or none appear in 60 s.
    """
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script), *args], env=env)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((part / "overlays").glob("*.png"))) >= n:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    return list((part / "overlays").glob("*.png"))
