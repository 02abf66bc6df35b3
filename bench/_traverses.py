"""Simulated traverses the tracking benchmarks share, made once and reused.

Two kinds, never mixed (docs/test-families.md has the rule and the record):

* the **tuning set** (:data:`TUNING`): every traverse a default was chosen, checked or explained
  on -- the demo and ten seeds (:data:`SEEDS`), the robustness scenarios, the later seeds
  (:data:`LATER`, once called "held out", and :data:`MORE`) and their other noise draws;
* **test families** (:func:`test_family`): ``field``-preset worlds drawn from seeds far from
  any tuning seed, one family per offset; a family once used to choose anything joins tuning.

``ensure(name)`` simulates a named traverse into ``out/bench/traverses/<name>`` unless one made
with the same parameters is already there (its manifest's provenance says so).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from rovertrack.errors import ConfigError
from rovertrack.sim.config import PRESETS, SimConfig, load_config
from rovertrack.sim.scenario import made_with, simulate

__all__ = [
    "LATER",
    "MORE",
    "ROBUSTNESS",
    "ROOT",
    "SEEDS",
    "TEST_FAMILIES",
    "TEST_PRESET",
    "TUNING",
    "config",
    "ensure",
    "newest_offset",
    "test_family",
    "test_seed",
]

ROOT = Path("out/bench/traverses")

#: Tuning: the demo traverse and ten more seeds, default drift (the "benchmark" traverses).
SEEDS: dict[str, list[str]] = {"demo": []} | {f"seed{k:02d}": [f"seed={k}"] for k in range(1, 11)}

#: Tuning: the issue's robustness scenarios, on the demo seed.
ROBUSTNESS: dict[str, list[str]] = {
    "occluded": ["scenario.occluded_stops=[8]"],
    "sun_moving": ["scenario.sun_azimuth_step_rad=0.349"],  # 20 deg between stops
    "steps_1m": ["scenario.step_m=1.0"],
    "drift_x2": ["scenario.drift_fraction=0.04", "scenario.heading_drift_rad_per_m=0.01"],
}

#: Tuning, once called "held out": six more seeds and the moving sun on three of them. Several
#: defaults were since chosen or checked on them (docs/decisions.md).
LATER: dict[str, list[str]] = {f"seed{k:02d}": [f"seed={k}"] for k in range(11, 17)} | {
    f"sun{k:02d}": [f"seed={k}", "scenario.sun_azimuth_step_rad=0.349"] for k in (1, 2, 3)
}

#: Tuning: nine more seeds, made after most defaults were chosen (seed22 then set the relief
#: correction's cap, seed17 and seed25 the retry rules).
MORE: dict[str, list[str]] = {f"seed{k:02d}": [f"seed={k}"] for k in range(17, 26)}

#: Every tuning traverse by name (their ``-noise<k>`` draws are tuning too).
TUNING: dict[str, list[str]] = {**SEEDS, **ROBUSTNESS, **LATER, **MORE}

#: The simulator preset test families are drawn with (scene families per seed).
TEST_PRESET = "field"
#: Test families drawn so far: offset -> what it was drawn for (docs/test-families.md says
#: when and whether it has become tuning). The bench's default is the newest.
TEST_FAMILIES: dict[int, str] = {
    0: "the test-family bench's machinery check (3 traverses at 512 px); tuning since",
    1: "the defaults of 2026-12-24 (issue 24's protocol); fresh",
}
_TEST_BASE, _TEST_STRIDE, _TEST_MAX = 100_000, 1000, 1000
_TEST_NAME = re.compile(r"t(\d+)-(\d+)(?:-(\d+)px)?")


def newest_offset() -> int:
    """The newest test family's offset (the benches' default)."""
    return max(TEST_FAMILIES)


def test_seed(offset: int, index: int) -> int:
    """The simulator seed of traverse ``index`` of test family ``offset``.

    Seeds start at 100000 + 1000 * offset, far from every tuning seed (< 100), and a family
    holds at most 1000, so two offsets never share one.
    """
    if not isinstance(offset, int) or isinstance(offset, bool) or offset < 0:
        msg = f"test family offset: expected an integer >= 0, got {offset!r}"
        raise ConfigError(msg)
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < _TEST_MAX:
        msg = f"test family index: expected an integer in [0, {_TEST_MAX}), got {index!r}"
        raise ConfigError(msg)
    return _TEST_BASE + _TEST_STRIDE * offset + index


def test_family(offset: int, n: int = 20, *, size: int = 1024) -> list[str]:
    """The names of the first ``n`` traverses of test family ``offset`` at ``size`` px.

    Each is the ``field`` preset (:data:`TEST_PRESET`: photographs on the ground and rocks,
    rock shapes, sun and haze, calibration errors, designation kind, all drawn from the seed)
    with seed :func:`test_seed`; ``size`` sets every camera's width and height (1024: the
    headline; other sizes get a ``-<size>px`` suffix and are not headline figures).
    """
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= _TEST_MAX:
        msg = f"test family size: expected an integer in [1, {_TEST_MAX}], got {n!r}"
        raise ConfigError(msg)
    if not isinstance(size, int) or isinstance(size, bool) or size < 64:
        msg = f"test family image size: expected an integer >= 64 px, got {size!r}"
        raise ConfigError(msg)
    suffix = "" if size == 1024 else f"-{size}px"
    test_seed(offset, n - 1)  # checks the offset
    return [f"t{offset}-{i:02d}{suffix}" for i in range(n)]


def _test_config(name: str) -> SimConfig | None:
    """The configuration of a test-family name, or None when it is not one."""
    m = _TEST_NAME.fullmatch(name)
    if m is None:
        return None
    if TEST_PRESET not in PRESETS:
        msg = f"the simulator has no {TEST_PRESET!r} preset; test families need it"
        raise ConfigError(msg)
    offset, index = int(m.group(1)), int(m.group(2))
    size = int(m.group(3) or 1024)
    sizes = [
        f"rover.{k}_px={size}" for k in ("mast_width", "mast_height", "haz_width", "haz_height")
    ]
    cfg = load_config(TEST_PRESET, overrides=sizes, seed=test_seed(offset, index))
    return dataclasses.replace(cfg, name=name)


def config(name: str, *, preset: str = "demo", noise_draw: int = 0) -> SimConfig:
    """The simulator's configuration of traverse ``name`` (see :func:`ensure`); a test-family
    name (:func:`test_family`) always uses :data:`TEST_PRESET`."""
    cfg = _test_config(name)
    if cfg is None:
        if name not in TUNING:
            msg = f"unknown bench traverse {name!r}: a tuning name or one of test_family()"
            raise ConfigError(msg)
        overrides = TUNING[name]
        seeds = [int(o.split("=", 1)[1]) for o in overrides if o.startswith("seed=")]
        rest = [o for o in overrides if not o.startswith("seed=")]
        cfg = load_config(preset, overrides=rest, seed=seeds[0] if seeds else None)
    label = name if noise_draw == 0 else f"{name}-noise{noise_draw}"
    return dataclasses.replace(cfg, name=label, noise_draw=noise_draw)


def ensure(name: str, *, preset: str = "demo", root: Path = ROOT, noise_draw: int = 0) -> Path:
    """The traverse ``name`` (a key of :data:`TUNING` or a :func:`test_family` name), simulated
    if needed; ``noise_draw`` k > 0 is the same traverse with the k-th other draw of the sensor
    noise (``<name>-noise<k>``: same field, poses and truth, other image noise)."""
    cfg = config(name, preset=preset, noise_draw=noise_draw)
    path = root / cfg.name
    if not made_with(path, cfg):
        simulate(cfg, path, overwrite=True)
    return path


if __name__ == "__main__":  # make the tuning set: python bench/_traverses.py
    from rovertrack.progress import Progress, progress_mode

    with Progress(len(TUNING), "simulate", "traverse", mode=progress_mode()) as bar:
        bar.start()
        for n in TUNING:
            bar.step(f"{n} {ensure(n)}")
