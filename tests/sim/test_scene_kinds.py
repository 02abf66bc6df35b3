"""Every rock shape and designation kind gives a visible target on the chosen surface."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.geometry import apply, invert
from rovertrack.pointing import point_camera
from rovertrack.sim.config import DESIGNATION_KINDS, load_config
from rovertrack.sim.motion import pose_on_ground
from rovertrack.sim.rocks import ROCK_SHAPES
from rovertrack.sim.rover import default_rig
from rovertrack.sim.scene import POINTED_CAMERA, Scene, SimulationError, choose_target

SMALL_FIELD = [
    "terrain.size_m=12",
    "terrain.resolution_m=0.04",
    "terrain.max_rock_diameter_m=0.8",
    "scenario.target_range_m=5",
]
SIZE = 160


def _designate(overrides: list[str], seed: int = 4) -> tuple[Scene, np.ndarray, dict, np.ndarray]:
    """The scene, the target, the panorama's rendering (material map) and the target's pixel
    in a left mast image pointed at it."""
    cfg = load_config("field", seed=seed, overrides=[*SMALL_FIELD, *overrides])
    scene = Scene(cfg)
    rig = default_rig(mast_size=(SIZE, SIZE))
    d = scene.target_rock_xy - scene.start_xy
    T = pose_on_ground(scene.ground_z, scene.start_xy, float(np.arctan2(d[1], d[0])))
    target = choose_target(scene, rig, T)
    res = point_camera(rig, POINTED_CAMERA, apply(invert(T), target))
    T_cam = T @ rig.T_from_camera(POINTED_CAMERA, joints=res.joints())
    model = rig.cameras[POINTED_CAMERA]
    r = scene.renderer.render(model, T_cam, rng=np.random.default_rng(0))
    pixel = model.project(apply(invert(T_cam), target))
    return scene, target, {"material": r.material, "image": r.image}, pixel


def _target_rock(scene: Scene) -> int:
    rocks = scene.terrain.rocks
    return int(np.argmin(np.linalg.norm(rocks.centres[:, :2] - scene.target_rock_xy, axis=1)))


@pytest.mark.parametrize("shape", ROCK_SHAPES)
def test_each_rock_shape_carries_a_visible_target(shape: str) -> None:
    weights = [1.0 if s == shape else 0.0 for s in ROCK_SHAPES]
    scene, _, r, pixel = _designate(
        [f"terrain.rock_shapes={weights}", "scenario.designation_kind=rock_face"]
    )
    rocks = scene.terrain.rocks
    assert rocks.shape is not None and set(rocks.shape.tolist()) == {ROCK_SHAPES.index(shape)}
    k = _target_rock(scene)
    u, v = np.rint(pixel).astype(int)
    assert r["material"][v, u] == k + 1
    assert int((r["material"] == k + 1).sum()) > 60  # the rock shows (at 160 px), not a sliver
    ratio = float(np.median(rocks.heights_m / rocks.diameters_m))
    expected = {"round": (0.35, 0.65), "slab": (0.1, 0.33), "block": (0.45, 0.85)}
    lo, hi = expected.get(shape, (0.1, 0.33))  # buried: a low cap
    assert lo < ratio < hi, (shape, ratio)


@pytest.mark.parametrize("kind", DESIGNATION_KINDS)
def test_each_designation_kind_lands_on_its_surface(kind: str) -> None:
    scene, target, r, pixel = _designate([f"scenario.designation_kind={kind}"])
    u, v = np.rint(pixel).astype(int)
    mat = r["material"]
    if kind == "ground":
        assert mat[v, u] == 0
        rocks = scene.terrain.rocks
        gap = np.linalg.norm(rocks.centres[:, :2] - target[:2], axis=1) - rocks.radii_m
        assert gap.min() >= scene._cfg.terrain.clear_radius_m - 1e-9
        assert abs(target[2] - float(scene.ground_z(target[None, :2])[0])) < 1e-3
        return
    k = _target_rock(scene)
    assert mat[v, u] == k + 1
    rocks = scene.terrain.rocks
    if kind == "pebble":
        lo, hi = scene._cfg.scenario.pebble_diameter_m
        assert lo <= rocks.diameters_m[k] <= hi
    if kind == "rock_top":
        # Near the silhouette: a few pixels up the column the rock ends (sky or ground beyond).
        above = mat[max(v - 12, 0) : v, u]
        assert np.any(above != k + 1)
        base = float(scene.ground_z(rocks.centres[k : k + 1, :2])[0])
        assert base - target[2] > 0.6 * rocks.heights_m[k]
    if kind == "rock_face":
        base = float(scene.ground_z(rocks.centres[k : k + 1, :2])[0])
        # Seen from the mast, a low rock's "60 % up" ray may meet it near its top.
        assert 0.2 * rocks.heights_m[k] < base - target[2] <= rocks.heights_m[k] + 1e-6


def test_a_hidden_target_is_a_simulation_error_naming_what_is_hit() -> None:
    # A pebble behind a wall of large blocks: the ray from the mast meets a block.
    with pytest.raises(SimulationError, match=r"hidden from the start.*try another seed"):
        for seed in range(40):
            _designate(
                [
                    "scenario.designation_kind=pebble",
                    "terrain.rock_abundance=0.6",
                    "terrain.min_rock_diameter_m=0.5",
                    "terrain.clear_radius_m=0.3",
                ],
                seed=seed,
            )


def test_a_partly_hidden_rock_is_designated_where_it_shows() -> None:
    """Field seed 100010: a low buried cap whose centre the ground's relief hides from the
    start; the designation goes to the visible part of the rock nearest the aim."""
    cfg = load_config("field", seed=100010)
    assert cfg.scenario.designation_kind == "rock_top"
    scene = Scene(cfg)
    rig = default_rig(mast_size=(SIZE, SIZE))
    d = scene.target_rock_xy - scene.start_xy
    T = pose_on_ground(scene.ground_z, scene.start_xy, float(np.arctan2(d[1], d[0])))
    target = choose_target(scene, rig, T)
    origin = (T @ rig.T_from_camera(POINTED_CAMERA, joints={"pan": 0.0, "tilt": 0.0}))[:3, 3]
    k = _target_rock(scene)
    assert scene.renderer.visible(target[None, :], origin, tol_m=0.01)[0]
    _, _, mat = scene.renderer.cast(origin[None, :], (target - origin)[None, :])
    assert int(mat[0]) == k + 1
    assert np.linalg.norm(target[:2] - scene.terrain.rocks.centres[k, :2]) < 0.5
