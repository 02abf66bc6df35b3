"""A small simulated traverse for the navigation tests (256x256 images, a 2 m approach)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rovertrack.datasets import Traverse, open_traverse
from rovertrack.sim.config import SimConfig, load_config
from rovertrack.sim.scenario import simulate

SMALL = ["scenario.target_range_m=2.0", "scenario.base_placement_moves=1"]


@pytest.fixture(scope="session")
def nav_config() -> SimConfig:
    return load_config("small", seed=3, overrides=SMALL)


@pytest.fixture(scope="session")
def nav_path(tmp_path_factory: pytest.TempPathFactory, nav_config: SimConfig) -> Path:
    out = tmp_path_factory.mktemp("navigation") / "small"
    simulate(nav_config, out)
    return out


@pytest.fixture(scope="session")
def nav_traverse(nav_path: Path) -> Traverse:
    return open_traverse(nav_path)
