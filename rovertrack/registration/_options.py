"""The checked options of :func:`~rovertrack.registration.register.register`.

Every option is checked once, here; a bad one is a :class:`~rovertrack.errors.ConfigError`
naming it and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rovertrack.errors import ConfigError

__all__ = ["METHODS", "SCALES", "Settings", "settings"]

#: The values of ``register(method=...)`` (the order of ``register.Method``).
METHODS: tuple[str, ...] = ("auto", "point_to_plane", "colored", "fpfh_ransac")
#: Pyramid of voxel sizes, in multiples of ``voxel_m`` (finest first).
SCALES = (1.0, 2.0, 4.0)
# Default final correspondence distance, in voxels.
_DEFAULT_DISTANCE_VOXELS = 2.0


def _positive(name: str, value: float | None, *, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        msg = f"{name}: expected a finite number, got {value!r}"
        raise ConfigError(msg)
    if value <= 0:
        msg = f"{name}: expected a positive number, got {value!r}"
        raise ConfigError(msg)
    return float(value)


def _fraction(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        msg = f"{name}: expected a number in [0, 1], got {value!r}"
        raise ConfigError(msg)
    return float(value)


def _count(name: str, value: int, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        msg = f"{name}: expected an integer >= {low}, got {value!r}"
        raise ConfigError(msg)
    return int(value)


@dataclass(frozen=True)
class Settings:
    """The checked options of one :func:`register` call (sizes per pyramid level)."""

    voxels_m: tuple[float, ...]
    distances_m: tuple[float, ...]
    max_rmse_m: float
    crop_margin_m: float | None
    min_fitness: float
    lambda_geometric: float
    ransac_confidence: float
    min_points: int
    max_iterations: int
    ransac_iterations: int
    seed: int


def settings(
    method: str,
    voxel_m: float,
    max_correspondence_m: float | None,
    max_rmse_m: float | None,
    crop_margin_m: float | None,
    min_fitness: float,
    lambda_geometric: float,
    ransac_confidence: float,
    min_points: int,
    max_iterations: int,
    ransac_iterations: int,
    seed: int,
) -> Settings:
    """Check :func:`register`'s options; :class:`ConfigError` names the bad one."""
    if method not in METHODS:
        msg = f"method: expected one of {METHODS}, got {method!r}"
        raise ConfigError(msg)
    voxel = _positive("voxel_m", voxel_m)
    assert voxel is not None
    dist = _positive("max_correspondence_m", max_correspondence_m, allow_none=True)
    dist = _DEFAULT_DISTANCE_VOXELS * voxel if dist is None else dist
    rmse = _positive("max_rmse_m", max_rmse_m, allow_none=True)
    return Settings(
        voxels_m=tuple(k * voxel for k in SCALES),
        distances_m=tuple(k * dist for k in SCALES),
        max_rmse_m=0.5 * dist if rmse is None else rmse,
        crop_margin_m=_positive("crop_margin_m", crop_margin_m, allow_none=True),
        min_fitness=_fraction("min_fitness", min_fitness),
        lambda_geometric=_fraction("lambda_geometric", lambda_geometric),
        ransac_confidence=_fraction("ransac_confidence", ransac_confidence),
        min_points=_count("min_points", min_points, 3),
        max_iterations=_count("max_iterations", max_iterations, 1),
        ransac_iterations=_count("ransac_iterations", ransac_iterations, 1),
        seed=_count("seed", seed, 0),
    )
