"""The registration corrects a wrong body-camera extrinsic: the target re-projects where it is."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.errors import ConfigError
from rovertrack.geometry.se3 import T_from_rotvec_t, apply, invert, relative_error
from rovertrack.registration import (
    RegistrationResult,
    corrected_extrinsic,
    corrected_model,
    correction,
    points_from_range,
    register,
)
from tests.registration.conftest import HandoffClouds


def target_rover(h: HandoffClouds) -> np.ndarray:
    """The true target in the rover frame of the hazcam capture."""
    T_world_from_rover = h.haz_capture.T_world_from_rover_true
    assert h.traverse.target_world is not None and T_world_from_rover is not None
    return apply(invert(T_world_from_rover), h.traverse.target_world)


@pytest.mark.parametrize(("deg", "metres"), [(1.0, 0.02)])  # the injected error
def test_corrected_model_reprojects_the_target(
    handoff: HandoffClouds, deg: float, metres: float
) -> None:
    T_rp_from_rover = T_from_rotvec_t(
        np.radians(deg) * np.array([0.6, -0.8, 0.0]), [0.0, metres, 0.0]
    )
    logged = handoff.haz_model.transformed(T_rp_from_rover, frame="rover")  # wrong extrinsic
    body, _ = points_from_range(logged, handoff.haz_range_m)  # in rover'
    p = target_rover(handoff)
    truth = handoff.haz_model.project(p)
    assert np.linalg.norm(logged.project(p) - truth) > 3.0  # px: the error to correct

    r = register(body, handoff.mast_points)  # source body (rover'), target mast (rover)
    assert r.ok, r.summary()
    fixed = corrected_model(logged, r)
    assert type(fixed) is type(logged) and fixed.frame == "rover"
    assert np.linalg.norm(fixed.project(p) - truth) < 0.3  # px (256 px fish-eye)

    back = register(handoff.mast_points, body)  # the other way round
    fixed_back = corrected_model(logged, back, body_is="target")
    assert np.linalg.norm(fixed_back.project(p) - truth) < 0.3  # px


def test_corrected_extrinsic() -> None:
    rng = np.random.default_rng(0)
    T_rover_from_body = T_from_rotvec_t(rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3))
    T_rp_from_rover = T_from_rotvec_t([0.0, 0.02, 0.0], [0.01, 0.0, 0.02])
    T_logged = T_rp_from_rover @ T_rover_from_body
    r = RegistrationResult(invert(T_rp_from_rover), 0.9, 0.005, 10, "point_to_plane", "ok")
    a, d = relative_error(corrected_extrinsic(T_logged, r), T_rover_from_body)
    assert float(a) < 1e-12 and float(d) < 1e-12
    r_back = RegistrationResult(T_rp_from_rover, 0.9, 0.005, 10, "point_to_plane", "ok")
    a, d = relative_error(
        corrected_extrinsic(T_logged, r_back, body_is="target"), T_rover_from_body
    )
    assert float(a) < 1e-12 and float(d) < 1e-12


def test_bad_body_is() -> None:
    r = RegistrationResult(np.eye(4), 0.9, 0.005, 10, "point_to_plane", "ok")
    with pytest.raises(ConfigError, match="body_is: expected 'source' or 'target', got 'mast'"):
        correction(r, body_is="mast")  # type: ignore[arg-type]
