"""A small simulated traverse shared by the handoff tests (256x256 images, a 2 m approach)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rovertrack.datasets import Traverse, open_traverse
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate

SMALL = ["scenario.target_range_m=2.0", "scenario.base_placement_moves=1"]


@pytest.fixture(scope="session")
def small_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("handoff") / "small"
    simulate(load_config("small", seed=3, overrides=SMALL), out)
    return out


@pytest.fixture(scope="session")
def small(small_path: Path) -> Traverse:
    return open_traverse(small_path)


@pytest.fixture(scope="session")
def handoff_stop(small: Traverse) -> int:
    return next(c.stop for c in small.captures if c.stage == "handoff")
