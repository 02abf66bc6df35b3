"""RegistrationResult: a frozen value with a read-only transform and a checked status."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.geometry.se3 import T_from_rotvec_t
from rovertrack.registration import REGISTRATION_STATUSES, RegistrationResult


def test_result_is_read_only() -> None:
    T = T_from_rotvec_t([0.0, 0.0, np.radians(2.0)], [0.05, 0.0, 0.0])
    r = RegistrationResult(T, 0.9, 0.004, 100, "point_to_plane", "ok", timings_ms={"total": 1.0})
    T[0, 3] = 9.0  # the result keeps its own copy
    assert r.T_target_from_source[0, 3] == 0.05
    with pytest.raises(ValueError, match="read-only"):
        r.T_target_from_source[0, 3] = 1.0
    with pytest.raises(TypeError):
        r.timings_ms["total"] = 2.0  # type: ignore[index]
    assert r.ok
    assert r.summary() == (
        "ok point_to_plane: fitness 0.900, rmse 4.0 mm, 100 pairs, |R| 2.000 deg, |t| 50.0 mm"
    )


def test_result_checks() -> None:
    assert REGISTRATION_STATUSES == ("ok", "poor", "failed")
    with pytest.raises(ShapeError, match="T_target_from_source: expected shape"):
        RegistrationResult(np.eye(3), 0.0, 0.0, 0, "x", "ok")
    with pytest.raises(ValueError, match="status: expected one of"):
        RegistrationResult(np.eye(4), 0.0, 0.0, 0, "x", "lost")  # type: ignore[arg-type]
    r = RegistrationResult(np.eye(4), 0.1, 0.02, 3, "point_to_plane", "poor", "low_fitness")
    assert not r.ok
    assert r.summary().startswith("poor (low_fitness) point_to_plane")
