"""Fixtures of the placement tests: a small simulated traverse whose rover carries the arm,
and a ``rovertrack run`` of it (about 15 s, once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def arm_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(traverse, run output) of the "small" preset, seed 2, with ``rover.arm=true``."""
    from rovertrack.pipeline import run_batch
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    root = tmp_path_factory.mktemp("placement")
    simulate(load_config("small", seed=2, overrides=["rover.arm=true"]), root / "small")
    run_batch([root / "small"], root / "run", quiet=True)
    return root / "small", root / "run"
