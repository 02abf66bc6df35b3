"""Navigation offline over a traverse: per stop, the map, the arc chosen and the arc driven.

:func:`navigate_traverse` goes through the stops that imaged a stereo pair, builds each stop's
map from its dense stereo (:func:`~rovertrack.navigation.cloud.stereo_cloud`) in its map frame
(:func:`~rovertrack.navigation.grid.map_frame` of the *estimated* pose), and chooses an arc
towards the navigation goal: ``standoff_m`` short of the target on the line from the rover, as
the paper's initial base placement. The target is the designation located in 3D by stereo
(:func:`designated_target`; what the rover knew, never the true target) unless a goal is given.
The arc driven is fitted through the next stop's estimated position
(:func:`~rovertrack.navigation.arcs.fit_arc`), for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.errors import DatasetError
from rovertrack.geometry import apply, invert
from rovertrack.navigation.arcs import ArcChoice, ArcParams, fit_arc
from rovertrack.navigation.cloud import stereo_cloud
from rovertrack.navigation.grid import GridMap, GridParams, map_frame
from rovertrack.navigation.plan import goal_short_of, plan_stop

if TYPE_CHECKING:
    from rovertrack.datasets import Traverse

__all__ = ["StopNavigation", "designated_target", "navigate_traverse"]


@dataclass(frozen=True, eq=False)
class StopNavigation:
    """One stop's navigation.

    Attributes
    ----------
    stop : int
    stage : str
    status : str
        ``"ok"`` (an arc chosen), ``"at_goal"``, ``"no_safe_arc"`` or ``"no_cloud"``.
    reason : str
    pairs : tuple of str
        Stereo pairs the map was built from.
    grid : GridMap or None
    choice : ArcChoice or None
    T_world_from_map : (4, 4) ndarray of float64
    goal_xy : (2,) ndarray of float64
        The navigation goal in the map frame.
    driven_curvature, driven_length_m : float
        The arc through the next stop's estimated position; NaN at the last stop and for a
        move that is not forward within 45 deg (a base placement's crab or backward move,
        which no forward arc describes: ``driven_xy`` says where it went).
    driven_xy : (2,) ndarray of float64
        The next stop's estimated position in this stop's map frame (NaN at the last stop).
    stereo_ms, map_ms, arcs_ms : float
        Times of the dense stereo, the map and the arc choice, milliseconds.
    """

    stop: int
    stage: str
    status: str
    reason: str
    pairs: tuple[str, ...]
    grid: GridMap | None = field(repr=False)
    choice: ArcChoice | None = field(repr=False)
    T_world_from_map: FloatArray = field(repr=False)
    goal_xy: FloatArray = field(repr=False)
    driven_curvature: float = math.nan
    driven_length_m: float = math.nan
    driven_xy: FloatArray = field(default_factory=lambda: np.full(2, np.nan), repr=False)
    stereo_ms: float = 0.0
    map_ms: float = 0.0
    arcs_ms: float = 0.0

    def row(self) -> dict[str, Any]:
        """The stop's row of ``navigation.csv`` / entry of ``navigation.json`` (plain values)."""
        c = self.choice
        n_unknown = self.grid.n_unknown if self.grid is not None else math.nan
        refused = int((c.refused != "").sum()) if c is not None else math.nan
        return {
            "stop": self.stop,
            "stage": self.stage,
            "status": self.status,
            "reason": self.reason,
            "pairs": "+".join(self.pairs),
            "chosen_curvature": c.curvature if c is not None else math.nan,
            "chosen_length_m": c.length_m if c is not None else math.nan,
            "chosen_cost": c.cost if c is not None else math.nan,
            "driven_curvature": self.driven_curvature,
            "driven_length_m": self.driven_length_m,
            "driven_dx_m": float(self.driven_xy[0]),
            "driven_dy_m": float(self.driven_xy[1]),
            "goal_x_m": float(self.goal_xy[0]),
            "goal_y_m": float(self.goal_xy[1]),
            "arcs": len(c.curvatures) if c is not None else 0,
            "arcs_refused": refused,
            "unknown_cells": n_unknown,
            "points": self.grid.n_points if self.grid is not None else 0,
            "stereo_ms": self.stereo_ms,
            "map_ms": self.map_ms,
            "arcs_ms": self.arcs_ms,
            "time_ms": self.map_ms + self.arcs_ms,
        }


def designated_target(tr: Traverse) -> FloatArray:
    """The designated target in the world, as the rover located it: stereo at the designation.

    Raises
    ------
    DatasetError
        When the traverse has no designation, its camera has no stereo partner, or the stereo
        match fails (the reason is named), so that a goal must be given instead.
    """
    from rovertrack.pointing import designate

    des = tr.designation
    if des is None:
        msg = f"{tr.path}: the manifest has no designation; give the goal (--goal X Y)"
        raise DatasetError(msg)
    partner = next((r for left, r in tr.rig.stereo_pairs.values() if left == des.camera), None)
    if partner is None:
        msg = f"{tr.path}: designation camera {des.camera!r} has no stereo partner; give the goal"
        raise DatasetError(msg)
    cl, cr = tr.capture(des.frame, des.camera), tr.capture(des.frame, partner)
    d = designate(
        tr.image(cl),
        tr.image(cr),
        tr.camera_model(cl, "rover"),
        tr.camera_model(cr, "rover"),
        des.pixel,
        T_world_from_rover=cl.T_world_from_rover_est,
    )
    if not d.ok:
        msg = f"{tr.path}: the designation could not be located in 3D ({d.reason}); give the goal"
        raise DatasetError(msg)
    return np.asarray(d.point_world, dtype=np.float64)


def navigate_traverse(
    tr: Traverse,
    *,
    goal_world: FloatArray | None = None,
    standoff_m: float = 1.0,
    pairs: tuple[str, ...] | None = None,
    grid_params: GridParams | None = None,
    arc_params: ArcParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[StopNavigation]:
    """Map and choose an arc at every stop of ``tr`` (those without stereo get ``no_cloud``).

    Parameters
    ----------
    tr : Traverse
    goal_world : (3,) ndarray of float64, optional
        The target in the world frame (metres); default :func:`designated_target`.
    standoff_m : float
        The navigation goal lies this far short of the target (0: the target itself).
    pairs : tuple of str, optional
        Stereo pairs to build maps from (default: every pair imaged at a stop).
    grid_params, arc_params : optional
    progress : callable, optional
        Called with a line per stop.

    Returns
    -------
    list of StopNavigation
        In stop order.
    """
    from rovertrack.calib.stereo import RectificationCache

    if not (standoff_m >= 0 and math.isfinite(standoff_m)):
        msg = f"standoff_m: expected a distance >= 0 m, got {standoff_m}"
        raise ValueError(msg)
    target = designated_target(tr) if goal_world is None else np.asarray(goal_world, np.float64)
    say = progress or (lambda _line: None)
    cache = RectificationCache(size=8)
    stops = sorted({c.stop for c in tr.captures})
    last_pose = {s: [c for c in tr.captures if c.stop == s][-1] for s in stops}
    out: list[StopNavigation] = []
    for k, stop in enumerate(stops):
        cap = last_pose[stop]
        T_wm = map_frame(cap.T_world_from_rover_est)
        t_map = apply(invert(T_wm), target)
        goal = goal_short_of(t_map[:2], standoff_m)
        driven = (math.nan, math.nan)
        nxt = np.full(3, np.nan)
        if k + 1 < len(stops):
            nxt = apply(invert(T_wm), last_pose[stops[k + 1]].T_world_from_rover_est[:3, 3])
            if nxt[0] > 0 and abs(nxt[1]) <= nxt[0]:  # forward, within 45 deg: an arc
                driven = fit_arc(float(nxt[0]), float(nxt[1]))
        cloud = stereo_cloud(tr, stop, pairs=pairs, cache=cache)
        common: dict[str, Any] = {
            "T_world_from_map": T_wm,
            "goal_xy": goal,
            "driven_curvature": driven[0],
            "driven_length_m": driven[1],
            "driven_xy": np.asarray(nxt[:2], dtype=np.float64),
            "stereo_ms": cloud.stereo_ms,
        }
        if not cloud.ok:
            rec = StopNavigation(
                stop, cap.stage, "no_cloud", cloud.reason, (), None, None, **common
            )
        else:
            plan = plan_stop(
                cloud.points_rover,
                cloud.T_world_from_rover_est,
                target,
                range_sigma_m=cloud.range_sigma_m,
                standoff_m=standoff_m,
                grid_params=grid_params,
                arc_params=arc_params,
            )
            rec = StopNavigation(
                stop,
                cap.stage,
                plan.choice.status,
                plan.choice.reason,
                cloud.pairs,
                plan.grid,
                plan.choice,
                map_ms=plan.map_ms,
                arcs_ms=plan.arcs_ms,
                **common,
            )
        out.append(rec)
        arc = (
            f"arc k={rec.choice.curvature:+.2f}/m L={rec.choice.length_m:.1f} m"
            if rec.choice is not None and rec.choice.ok
            else f"{rec.status} {rec.reason}".strip()
        )
        say(f"stop {stop} ({cap.stage}): {'+'.join(rec.pairs) or 'no stereo'}: {arc}")
    return out
