"""Fixtures of the pipeline tests: one small simulated traverse per session (a few seconds)."""

from __future__ import annotations

import shutil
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
