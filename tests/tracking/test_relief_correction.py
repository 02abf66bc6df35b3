"""Tests of rovertrack.tracking.relief_correction (the parallax the links' relief left)."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.tracking.relief_correction import link_offset_sum

FOCAL = 1236.0  # pixels per radian of the simulated mast cameras


def _scene(plateau_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A rock face x = 0 (facing -x, the cameras) every 2 mm over +-0.2 m, and a plateau
    ``plateau_m`` proud of it, of 6 mm radius at the origin (the target's own relief); the
    target point."""
    g = np.arange(-0.2, 0.2001, 0.002)
    y, z = np.meshgrid(g, g)
    P = np.column_stack([np.zeros(y.size), y.ravel(), z.ravel()])
    on = np.hypot(P[:, 1], P[:, 2]) < 0.006
    P[on, 0] = -plateau_m
    return P, np.array([-plateau_m, 0.0, 0.0])


def _hit(C: np.ndarray, through: np.ndarray, x: float) -> np.ndarray:
    """Where the ray from ``C`` through ``through`` meets the plane ``x``."""
    d = through - C
    return C + d * (x - C[0]) / d[0]


def test_one_link_is_undone() -> None:
    """Designated from 9 m, answered from 1.2 m: the chain lands where the ground's point on
    the designation ray goes; the correction brings the answer back to the target."""
    h = 0.008
    P, X0 = _scene(h)
    C0 = np.array([-9.0, 0.5, 1.5])  # the designation's camera
    Cf = np.array([-0.6, 0.1, 1.0])  # the close camera
    Xs = _hit(C0, X0, 0.0)  # the smooth surface's point on the designation ray
    X = _hit(Cf, Xs, -h)  # the answer seen from the close camera, on the plateau
    before = float(np.linalg.norm(X - X0))
    assert before > 0.01  # centimetres off on the rock
    got = link_offset_sum([C0], [FOCAL], [Cf], P, X, half_px=6)
    assert got.measured == 1 and got.links == 1
    after = float(np.linalg.norm(X - got.offset - X0))
    assert after < 0.1 * before, (before, after)


def test_a_flat_surface_needs_no_correction() -> None:
    P, X0 = _scene(0.0)
    got = link_offset_sum(
        [[-9.0, 0.5, 1.5], [-5.0, 0.3, 1.5]], [FOCAL, FOCAL], [[-5.0, 0.3, 1.5], [-0.6, 0.1, 1.0]],
        P, X0, half_px=6,
    )  # fmt: skip
    assert got.measured == 2
    assert float(np.linalg.norm(got.offset)) < 1e-6


def test_grazing_and_unseen_links_are_left_alone() -> None:
    P, X0 = _scene(0.008)
    # Seen 84 deg from the normal: not measured.
    grazing = link_offset_sum([[-1.0, 9.0, 0.0]], [FOCAL], [[-0.6, 0.1, 1.0]], P, X0, half_px=6)
    assert grazing.measured == 0 and np.all(grazing.offset == 0)
    # No surface points within the footprint (the camera looks elsewhere): not measured.
    elsewhere = P + np.array([5.0, 0.0, 0.0])
    away = link_offset_sum(
        [[-9.0, 0.5, 1.5]], [FOCAL], [[-0.6, 0.1, 1.0]], elsewhere, X0, half_px=6
    )
    assert away.measured == 0


def test_bad_inputs_name_what_is_wrong() -> None:
    P, X0 = _scene(0.0)
    with pytest.raises(ShapeError, match="one row each"):
        link_offset_sum([[0, 0, 1.0]], [FOCAL, FOCAL], [[0, 0, 1.0]], P, X0, half_px=6)
    with pytest.raises(ShapeError, match="finite"):
        link_offset_sum([[0, 0, 1.0]], [FOCAL], [[0, 0, 1.0]], P, [np.nan, 0, 0], half_px=6)
