"""The ``field`` preset's per-seed draws: one world per seed, every draw a config value.

:func:`field_values` turns a seed into the scene-family keys: which photographs and offsets
(``render.albedo_seed``) at what scale, the sun (elevation 15-70 deg, any azimuth), haze, the
mix of rock shapes, the rover's calibration errors (mast head 0.2-0.5 deg and 1-3 mm, the right
mast camera 0-0.02 deg against the left, the hazard pair 0.3-1 deg and 0-1 cm, pan and tilt
zero offsets up to 0.2 deg) and where the scientist clicks. Because they are config values, a
traverse's provenance records them and ``--set`` overrides any of them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rovertrack.sim._checks import check_int

__all__ = ["field_values"]

_DEG = math.pi / 180.0
_KINDS = ("rock_face", "rock_top", "pebble", "ground")


def _vector(rng: np.random.Generator, low: float, high: float) -> list[float]:
    """A vector in a uniformly random direction with a norm drawn from U(low, high)."""
    d = rng.standard_normal(3)
    d /= max(float(np.linalg.norm(d)), 1e-12)
    return [round(float(v), 9) for v in d * rng.uniform(low, high)]


def field_values(seed: int) -> dict[str, Any]:
    """The nested config values the ``field`` preset draws for ``seed``.

    Parameters
    ----------
    seed : int
        The traverse's seed; the draws come from their own stream of it, so the terrain, noise
        and scenario streams (:func:`rovertrack.sim.scene.stream`) are those of the seed.

    Returns
    -------
    dict
        ``{"render": {...}, "terrain": {...}, "rover": {...}, "scenario": {...}}``.
    """
    s = check_int("seed", seed, low=0)
    rng = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(0xF1E1D,)))

    def u(lo: float, hi: float, digits: int = 6) -> float:
        return round(float(rng.uniform(lo, hi)), digits)

    shapes = [round(float(w), 3) for w in rng.uniform(0.0, 1.0, 4)]
    shapes[0] = max(shapes[0], 0.1)  # some round rocks in every world
    return {
        "render": {
            "albedo_seed": int(rng.integers(0, 2**31)),
            "albedo_texel_m": u(0.002, 0.005),
            "sun_elevation_rad": u(15 * _DEG, 70 * _DEG),
            "sun_azimuth_rad": u(0.0, 2.0 * math.pi),
            "haze": u(0.0, 0.15, 4),
        },
        "terrain": {"rock_shapes": shapes},
        "rover": {
            "mast_head_rotation_rad": _vector(rng, 0.2 * _DEG, 0.5 * _DEG),
            "mast_head_offset_m": _vector(rng, 0.001, 0.003),
            "mast_stereo_rotation_rad": _vector(rng, 0.0, 0.02 * _DEG),
            "haz_rotation_rad": _vector(rng, 0.3 * _DEG, 1.0 * _DEG),
            "haz_offset_m": _vector(rng, 0.0, 0.01),
            "pan_bias_rad": u(-0.2 * _DEG, 0.2 * _DEG, 9),
            "tilt_bias_rad": u(-0.2 * _DEG, 0.2 * _DEG, 9),
        },
        "scenario": {
            "designation_kind": _KINDS[int(rng.integers(len(_KINDS)))],
            "target_bearing_rad": u(-0.3, 0.3),
        },
    }
