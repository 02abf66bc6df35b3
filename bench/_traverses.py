"""Simulated traverses the tracking benchmarks share, made once and reused.

``ensure(name)`` simulates the named scenario into ``out/bench/traverses/<name>`` unless a
traverse made with the same parameters is already there (its manifest's provenance says so).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rovertrack.sim.config import SimConfig, load_config
from rovertrack.sim.scenario import made_with, simulate

__all__ = ["HELD_OUT", "MORE", "ROBUSTNESS", "ROOT", "SEEDS", "config", "ensure"]

ROOT = Path("out/bench/traverses")

#: The demo traverse and ten more seeds, default drift.
SEEDS: dict[str, list[str]] = {"demo": []} | {f"seed{k:02d}": [f"seed={k}"] for k in range(1, 11)}

#: The issue's robustness scenarios, on the demo seed.
ROBUSTNESS: dict[str, list[str]] = {
    "occluded": ["scenario.occluded_stops=[8]"],
    "sun_moving": ["scenario.sun_azimuth_step_rad=0.349"],  # 20 deg between stops
    "steps_1m": ["scenario.step_m=1.0"],
    "drift_x2": ["scenario.drift_fraction=0.04", "scenario.heading_drift_rad_per_m=0.01"],
}


#: Traverses no default was chosen on: six more seeds, and the moving sun on three of them.
HELD_OUT: dict[str, list[str]] = {f"seed{k:02d}": [f"seed={k}"] for k in range(11, 17)} | {
    f"sun{k:02d}": [f"seed={k}", "scenario.sun_azimuth_step_rad=0.349"] for k in (1, 2, 3)
}


#: Nine more seeds, made after every default but one was chosen (seed22 then showed the relief
#: correction's 3 px cap refusing a right 4.6 px move; the cap is 10 mm on the rock since).
MORE: dict[str, list[str]] = {f"seed{k:02d}": [f"seed={k}"] for k in range(17, 26)}


def config(name: str, *, preset: str = "demo", noise_draw: int = 0) -> SimConfig:
    """The simulator's configuration of scenario ``name`` (see :func:`ensure`)."""
    overrides = {**SEEDS, **ROBUSTNESS, **HELD_OUT, **MORE}[name]
    seeds = [int(o.split("=", 1)[1]) for o in overrides if o.startswith("seed=")]
    rest = [o for o in overrides if not o.startswith("seed=")]
    cfg = load_config(preset, overrides=rest, seed=seeds[0] if seeds else None)
    label = name if noise_draw == 0 else f"{name}-noise{noise_draw}"
    return dataclasses.replace(cfg, name=label, noise_draw=noise_draw)


def ensure(name: str, *, preset: str = "demo", root: Path = ROOT, noise_draw: int = 0) -> Path:
    """The traverse of scenario ``name`` (a key of SEEDS, ROBUSTNESS, HELD_OUT or MORE),
    simulated if needed; ``noise_draw`` k > 0 is the same traverse with the k-th other draw of
    the sensor noise (``<name>-noise<k>``: same field, poses and truth, other image noise)."""
    cfg = config(name, preset=preset, noise_draw=noise_draw)
    path = root / cfg.name
    if not made_with(path, cfg):
        simulate(cfg, path, overwrite=True)
    return path


if __name__ == "__main__":  # make them all: python bench/_traverses.py
    import sys

    for n in [*SEEDS, *ROBUSTNESS, *HELD_OUT, *MORE]:
        print(n, ensure(n), file=sys.stderr, flush=True)
