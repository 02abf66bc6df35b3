"""Tests of the rocks' size-frequency model and shapes (rovertrack.sim.rocks)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.integrate import quad

from rovertrack.errors import ShapeError
from rovertrack.sim._checks import ConfigError
from rovertrack.sim.rocks import (
    ROCK_SHAPES,
    Rocks,
    build_rocks,
    cumulative_area_fraction,
    cumulative_number,
    golombek_rapp_q,
    icosphere,
    sample_rock_diameters,
)


# -------------------------------------------------------------------------------------- rocks
def test_golombek_rapp_model() -> None:
    k = 0.069
    q = golombek_rapp_q(k)
    assert q == pytest.approx(1.79 + 0.152 / k)
    assert float(cumulative_area_fraction(0.0, k)) == pytest.approx(k)
    # N(D) is the number density whose rocks cover F: -dN/dD * pi D^2 / 4 = -dF/dD.
    for d in (0.05, 0.2, 0.7):
        h = 1e-6
        dn = (cumulative_number(d + h, k) - cumulative_number(d - h, k)) / (2 * h)
        df = (cumulative_area_fraction(d + h, k) - cumulative_area_fraction(d - h, k)) / (2 * h)
        assert float(dn) * np.pi * d**2 / 4 == pytest.approx(float(df), rel=1e-5)
    with pytest.raises(ConfigError, match="rock_abundance"):
        golombek_rapp_q(0.0)


@pytest.mark.parametrize("k", [0.069, 0.176])
def test_sampled_rocks_cover_the_model_area_fraction(k: float) -> None:
    area, d0, d1 = 4000.0, 0.08, 1.2
    d = sample_rock_diameters(
        area, np.random.default_rng(7), k=k, min_diameter_m=d0, max_diameter_m=d1
    )
    assert d.min() >= d0 and d.max() <= d1
    covered = np.sum(np.pi * d**2 / 4) / area
    expected = float(cumulative_area_fraction(d0, k) - cumulative_area_fraction(d1, k))
    # Poisson process: var(covered area) = area * integral of n(D) a(D)^2 dD.
    q = golombek_rapp_q(k)
    var, _ = quad(
        lambda x: (4 * k * q / np.pi) * np.exp(-q * x) / x**2 * (np.pi * x**2 / 4) ** 2, d0, d1
    )
    sigma = np.sqrt(area * var) / area
    assert abs(covered - expected) < 4 * sigma
    assert sigma < 0.1 * expected  # the test can tell k from k * 1.3
    # And the counts above a few diameters follow N(D).
    for dd in (0.1, 0.3):
        want = area * float(cumulative_number(dd, k) - cumulative_number(d1, k))
        assert abs(np.sum(d >= dd) - want) < 4 * np.sqrt(want)


def test_sampling_checks_its_inputs() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="max_rock_diameter_m"):
        sample_rock_diameters(10.0, rng, k=0.1, min_diameter_m=0.5, max_diameter_m=0.2)
    with pytest.raises(ConfigError, match="area_m2"):
        sample_rock_diameters(-1.0, rng, k=0.1, min_diameter_m=0.1, max_diameter_m=0.2)
    assert sample_rock_diameters(0.0, rng, k=0.1, min_diameter_m=0.1, max_diameter_m=0.2).size == 0


def test_rock_triangle_count_grows_with_size() -> None:
    d = np.array([0.08, 0.3, 0.9])
    rocks, v, t, owner = build_rocks(np.zeros((3, 2)), np.zeros(3), d, np.random.default_rng(0))
    assert np.bincount(owner).tolist() == [80, 320, 1280]
    assert len(rocks) == 3 and v.shape[1] == 3 and t.max() < len(v)


def test_icosphere_is_a_closed_outward_unit_sphere() -> None:
    for level, faces in ((0, 20), (1, 80), (2, 320), (3, 1280)):
        v, f = icosphere(level)
        assert f.shape == (faces, 3)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
        normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        assert np.all(np.einsum("ij,ij->i", normal, v[f].mean(axis=1)) > 0)
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)  # closed, no cracks


# -------------------------------------------------------------------------------------- shapes
def _rocks(
    weights: list[float] | tuple[float, ...] | None, n: int = 60, seed: int = 0
) -> tuple[Any, ...]:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-5, 5, (n, 2))
    d = rng.uniform(0.1, 0.6, n)
    return build_rocks(xy, np.zeros(n), d, np.random.default_rng(1), shape_weights=weights)


def test_round_only_draws_exactly_what_round_rocks_always_drew() -> None:
    a, b = _rocks(None), _rocks((1.0, 0.0, 0.0, 0.0))
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])
    np.testing.assert_array_equal(a[0].heights_m, b[0].heights_m)
    assert a[0].shape is not None and not a[0].shape.any()


def test_rock_shapes_have_their_proportions() -> None:
    """Slabs are low and long, blocks tall, buried rocks a low cap; each mesh stays closed."""
    for k, shape in enumerate(ROCK_SHAPES):
        weights = [1.0 if j == k else 0.0 for j in range(len(ROCK_SHAPES))]
        rocks, v, t, owner = _rocks(weights)
        assert rocks.shape is not None and set(rocks.shape.tolist()) == {k}
        ratio = rocks.heights_m / rocks.diameters_m
        lo, hi = {"round": (0.4, 0.6), "slab": (0.15, 0.3), "block": (0.5, 0.8)}.get(
            shape, (0.15, 0.3)
        )
        assert np.all(ratio > lo - 0.02) and np.all(ratio < hi + 0.02), (shape, ratio)
        edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2), shape  # closed meshes
    # A slab's top is flat: its highest vertices lie within 1 mm of its top.
    rocks, v, t, owner = _rocks([0.0, 1.0, 0.0, 0.0], n=5)
    verts = v[np.unique(t[owner == 4])]
    top = verts[:, 2].min()
    assert (verts[:, 2] < top + 1e-3).sum() >= 6
    # A mix draws every shape.
    rocks, *_ = _rocks([1.0, 1.0, 1.0, 1.0], n=200)
    assert rocks.shape is not None and set(rocks.shape.tolist()) == {0, 1, 2, 3}


def test_bad_rock_shape_weights_and_indices() -> None:
    with pytest.raises(ShapeError, match="rock_shapes"):
        _rocks([1.0, 0.0])
    with pytest.raises(ShapeError, match="rock_shapes"):
        _rocks([0.0, 0.0, 0.0, 0.0])
    rocks = _rocks(None, n=2)[0]
    with pytest.raises(ShapeError, match=r"Rocks\.shape"):
        Rocks(
            rocks.centres, rocks.radii_m, rocks.heights_m, rocks.tops, rocks.yaw_rad, rocks.albedo,
            shape=np.array([0, 7]),
        )  # fmt: skip
