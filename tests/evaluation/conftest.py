"""Fixtures of the evaluation tests: a saved run of a small simulated traverse."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``rovertrack run`` outputs (summary.json, small/frames.csv, metrics, overlays)."""
    from rovertrack.pipeline import run_batch
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    root = tmp_path_factory.mktemp("evaluation")
    simulate(load_config("small", seed=2), root / "small")
    run_batch([root / "small"], root / "run", quiet=True)
    return root / "run"
