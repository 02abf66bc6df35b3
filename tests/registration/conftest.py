"""Fixtures of the registration tests: the handoff clouds of a small simulated traverse.

At the handoff stop the rover sees the target area with the mast (``mast_left``) and, one
frame later from the same pose, with the front hazard camera (``hazcam_front_left``, a
CAHVORE fish-eye). Their range maps are the simulator's exact ranges; the fixtures add
range noise of the size stereo gives (1 mm mast, 3 mm hazcam at ~1 m, 256 px images) and
unproject them through the true camera models, in the rover frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.datasets import Traverse, open_traverse
from rovertrack.datasets.traverse import Capture
from rovertrack.registration import points_from_range


@dataclass(frozen=True)
class HandoffClouds:
    """Both clouds with intensities, and what the correction tests need."""

    traverse: Traverse
    mast_points: FloatArray
    mast_colors: FloatArray
    haz_points: FloatArray
    haz_colors: FloatArray
    haz_capture: Capture
    haz_model: CameraModel  # true, rover frame
    haz_range_m: FloatArray  # noisy range map of the hazcam


@pytest.fixture(scope="session")
def small_traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    path = tmp_path_factory.mktemp("registration") / "small"
    simulate(load_config("small", seed=3), path)
    return path


@pytest.fixture(scope="session")
def handoff(small_traverse: Path) -> HandoffClouds:
    tr = open_traverse(small_traverse)
    caps = {c.camera: c for c in tr.captures if c.stage == "handoff"}
    rng = np.random.default_rng(0)

    def cloud(name: str, sigma_m: float) -> tuple[FloatArray, FloatArray, CameraModel, FloatArray]:
        cap = caps[name]
        model = tr.camera_model(cap, "rover", which="true")
        depth = tr.depth(cap)
        assert depth is not None
        r = depth.astype(np.float64) + sigma_m * rng.standard_normal(depth.shape)
        p, c = points_from_range(model, r, tr.image(cap))
        assert c is not None
        return p, c, model, r

    mp, mc, _, _ = cloud("mast_left", 0.001)
    hp, hc, hm, hr = cloud("hazcam_front_left", 0.003)
    return HandoffClouds(tr, mp, mc, hp, hc, caps["hazcam_front_left"], hm, hr)
