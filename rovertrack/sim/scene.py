"""The world a simulated traverse happens in: terrain, renderers, the target and its truth.

:class:`Scene` builds the field for a configuration (terrain and renderer from independent random
streams of the seed), puts the target rock where the scenario wants it, picks the target point on
its face, and answers the ground-truth questions of every capture: where the target projects
and whether it is visible, occluded or outside the image.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.calib.rig import Rig
from rovertrack.errors import RovertrackError
from rovertrack.geometry import apply, invert
from rovertrack.sim.config import SimConfig

__all__ = ["POINTED_CAMERA", "Scene", "SimulationError", "choose_target", "stream", "target_truth"]

#: The camera the simulated rover points at the target (the tracking camera).
POINTED_CAMERA = "mast_left"


class SimulationError(RovertrackError):
    """A scenario that cannot be built from the configuration (e.g. no path to the target)."""


class Scene:
    """Terrain, renderers and the target: the world the scenario happens in."""

    def __init__(self, cfg: SimConfig) -> None:
        from rovertrack.sim.render import Renderer
        from rovertrack.sim.terrain import make_terrain

        sc = cfg.scenario
        u = np.array([math.cos(sc.target_bearing_rad), math.sin(sc.target_bearing_rad)])
        self.start_xy = -0.5 * sc.target_range_m * u
        self.target_rock_xy = 0.5 * sc.target_range_m * u
        self.goal_xy = self.target_rock_xy - sc.standoff_m * u
        self.kind = sc.designation_kind
        lo, hi = sc.pebble_diameter_m if self.kind == "pebble" else sc.target_rock_diameter_m
        self.target_rock_diameter_m = float(stream(cfg, "target").uniform(lo, hi))
        self.target_rock = (*self.target_rock_xy, self.target_rock_diameter_m)
        # A ground designation has no target rock, and no rock within clear_radius_m of it.
        ground = self.kind == "ground"
        self._extra: list[tuple[float, ...]] = [] if ground else [self.target_rock]
        clear = [self.start_xy, self.goal_xy] + ([self.target_rock_xy] if ground else [])
        self._clear = np.stack(clear)
        self.terrain = make_terrain(
            cfg.terrain,
            stream(cfg, "terrain"),
            clear_points_xy=self._clear,
            extra_rocks=self._extra or None,
        )
        self.renderer = Renderer(self.terrain, cfg.render)
        self._occluded: dict[int, Any] = {}
        self._cfg = cfg

    def ground_z(self, xy: FloatArray) -> FloatArray:
        return np.asarray(self.terrain.ground_z(xy), dtype=np.float64)

    def renderer_for_stop(self, stop: int, camera_xyz: FloatArray, target: FloatArray) -> Any:
        """The renderer of a stop: with a boulder on the line of sight for occluded stops."""
        if stop not in self._cfg.scenario.occluded_stops:
            return self.renderer
        from rovertrack.sim.render import Renderer
        from rovertrack.sim.terrain import make_terrain

        # A boulder 80 % of the way from the camera to the target, tall enough to hide it.
        p = camera_xyz + 0.8 * (target - camera_xyz)
        ground = float(self.ground_z(p[None, :2])[0])
        line_height = ground - p[2]
        diameter = float(np.clip(2.6 * line_height, 0.3, 1.5))
        terrain = make_terrain(
            self._cfg.terrain,
            stream(self._cfg, "terrain"),
            clear_points_xy=self._clear,
            extra_rocks=[*self._extra, (p[0], p[1], diameter)],
        )
        return Renderer(terrain, self._cfg.render)


def stream(cfg: SimConfig, which: str) -> np.random.Generator:
    """One of the independent random streams of a traverse, fresh: terrain, target, scenario, noise.

    Streams are spawned from the seed, so a change in how one is used (more noise draws, say)
    leaves the others, and so the terrain, unchanged. A ``noise_draw`` k > 0 replaces the noise
    stream with the k-th child spawned from it (draw 0 is the stream itself).
    """
    names = ("terrain", "target", "scenario", "noise")
    seq = np.random.SeedSequence(cfg.seed).spawn(4)[names.index(which)]
    if which == "noise" and cfg.noise_draw > 0:
        seq = seq.spawn(cfg.noise_draw)[-1]
    return np.random.default_rng(seq)


def choose_target(scene: Scene, rig: Rig, T_world_from_rover: FloatArray) -> FloatArray:
    """The designated point, seen from the start, for the scenario's ``designation_kind``.

    ``rock_face`` and ``pebble``: where the ray from the mast's position towards 60 % of the
    rock's height hits the rock. ``rock_top``: on the rock, ``_TOP_MARGIN_M`` (at most 15 % of
    its height) below its silhouette on the vertical through its centre. ``ground``: the ground
    at the target position (which no rock covers).
    """
    from rovertrack.pointing import point_camera

    rocks = scene.terrain.rocks
    ground = scene.kind == "ground"
    if ground:
        k, xy = -1, np.asarray(scene.target_rock_xy, dtype=np.float64)
    else:
        k = int(np.argmin(np.linalg.norm(rocks.centres[:, :2] - scene.target_rock_xy, axis=1)))
        xy = rocks.centres[k, :2]
    base_z = float(scene.ground_z(xy[None, :])[0])
    above = np.array([[xy[0], xy[1], base_z - 10.0]])
    down_m, _, _ = scene.renderer.cast(above, np.array([[0.0, 0.0, 1.0]]))
    top_z = base_z - 10.0 + float(down_m[0]) if np.isfinite(down_m[0]) else base_z
    aim = np.array([xy[0], xy[1], base_z + (0.0 if ground else 0.6) * (top_z - base_z)])
    aim_rover = apply(invert(T_world_from_rover), aim)
    res = point_camera(rig, POINTED_CAMERA, aim_rover)
    if res.status != "ok":
        msg = f"the target at {aim.round(2).tolist()} cannot be pointed at: {res.reason}"
        raise SimulationError(msg)
    T_w_cam = T_world_from_rover @ rig.T_from_camera(POINTED_CAMERA, joints=res.joints())
    origin = T_w_cam[:3, 3]
    if scene.kind == "rock_top":
        aim = _below_silhouette(scene, origin, xy, base_z, top_z, k + 1)
    if not ground:
        aim = _visible_near(scene, origin, aim, k + 1)
    d = aim - origin
    rng_m, _, material = scene.renderer.cast(origin[None, :], (d / np.linalg.norm(d))[None, :])
    hit = origin + rng_m[0] * d / np.linalg.norm(d)
    hidden = not np.isfinite(rng_m[0]) or int(material[0]) != k + 1
    if ground and not hidden:
        hidden = float(np.linalg.norm(hit - aim)) > 0.02
    if hidden:
        what = "ground" if ground else f"rock {k + 1}"
        msg = (
            f"the target at {aim.round(2).tolist()} is hidden from the start (the ray hits "
            f"material {int(material[0])}, not {what}); try another seed"
        )
        raise SimulationError(msg)
    return np.asarray(hit, dtype=np.float64)


_TOP_MARGIN_M = 0.03


def _visible_near(scene: Scene, origin: FloatArray, aim: FloatArray, material: int) -> FloatArray:
    """``aim`` if its ray from ``origin`` meets the rock, else the visible point of the rock
    whose ray is nearest to it in angle (a low or oddly shaped rock may show only part of
    itself over the ground's relief); ``aim`` when no part shows."""
    d = aim - origin
    _, _, mat = scene.renderer.cast(origin[None, :], d[None, :])
    if int(mat[0]) == material:
        return aim
    tri = scene.terrain.triangles[scene.terrain.material == material]
    verts = scene.terrain.vertices[np.unique(tri)]
    # Vertices pulled 1 mm towards the rock's centre, so that a ray to one meets its surface.
    centre = verts.mean(axis=0)
    inner = verts + 1e-3 * (centre - verts) / np.maximum(
        np.linalg.norm(centre - verts, axis=1, keepdims=True), 1e-12
    )
    dirs = inner - origin
    _, _, mats = scene.renderer.cast(np.tile(origin, (len(dirs), 1)), dirs)
    seen = np.flatnonzero(mats == material)
    if seen.size == 0:
        return aim
    unit = dirs[seen] / np.linalg.norm(dirs[seen], axis=1, keepdims=True)
    best = int(seen[np.argmax(unit @ (d / np.linalg.norm(d)))])
    return np.asarray(inner[best], dtype=np.float64)


def _below_silhouette(
    scene: Scene, origin: FloatArray, xy: FloatArray, base_z: float, top_z: float, material: int
) -> FloatArray:
    """A point on the vertical through the rock's centre whose ray from ``origin`` meets the
    rock just below its silhouette (the highest such ray, lowered by the margin)."""
    height = base_z - top_z
    f = np.linspace(0.2, 1.6, 561)
    pts = np.column_stack([np.full((len(f), 2), xy), base_z - f * height])
    d = pts - origin
    _, _, mat = scene.renderer.cast(np.tile(origin, (len(f), 1)), d)
    on = np.flatnonzero(mat == material)
    if on.size == 0:
        return np.asarray(pts[0], dtype=np.float64)
    margin = min(_TOP_MARGIN_M, 0.15 * height) / max(height, 1e-9)
    # The highest ray that meets the rock at least the margin below the silhouette (a low rock
    # may show only a band of its top: lower rays meet the ground in front of it).
    below = on[f[on] <= f[on[-1]] - margin]
    pick = int(below[-1]) if below.size else int(on[0])
    return np.asarray(pts[pick], dtype=np.float64)


def target_truth(
    model: Any, T_world_from_cam: FloatArray, target_world: FloatArray, renderer: Any
) -> tuple[FloatArray, str]:
    """The target's true pixel in a camera and whether it is visible, occluded or outside."""
    p_cam = apply(invert(T_world_from_cam), target_world)
    pixel = np.asarray(model.project(p_cam), dtype=np.float64)
    w, h = model.image_size
    inside = bool(
        np.all(np.isfinite(pixel)) and -0.5 <= pixel[0] <= w - 0.5 and -0.5 <= pixel[1] <= h - 0.5
    )
    if not inside:
        return pixel, "outside"
    seen = bool(renderer.visible(target_world[None, :], T_world_from_cam[:3, 3], tol_m=0.01)[0])
    return pixel, "visible" if seen else "occluded"
