"""One stop's navigation decision from arrays: the call a closed loop makes at every stop.

:func:`plan_stop` takes the stop's cloud (rover frame), the estimated pose and the target as
the rover knows it, builds the map in the stop's map frame, sets the goal ``standoff_m`` short
of the target and chooses the arc; :func:`arc_end_pose` turns the chosen arc into the world
pose it ends at (what to command, and what a simulator drives to).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.geometry import apply, invert
from rovertrack.navigation.arcs import ArcChoice, ArcParams, arc_poses, choose_arc
from rovertrack.navigation.grid import GridMap, GridParams, build_grid_map, map_frame

__all__ = ["StopPlan", "arc_end_pose", "goal_short_of", "plan_stop"]


@dataclass(frozen=True, eq=False)
class StopPlan:
    """What :func:`plan_stop` decided.

    Attributes
    ----------
    grid : GridMap
    choice : ArcChoice
    T_world_from_map : (4, 4) ndarray of float64
    goal_xy : (2,) ndarray of float64
        The navigation goal in the map frame, metres.
    map_ms, arcs_ms : float
        Times of the map and of the arc choice, milliseconds.
    """

    grid: GridMap = field(repr=False)
    choice: ArcChoice
    T_world_from_map: FloatArray = field(repr=False)
    goal_xy: FloatArray = field(repr=False)
    map_ms: float = 0.0
    arcs_ms: float = 0.0


def goal_short_of(target_xy: ArrayLike, standoff_m: float) -> FloatArray:
    """The point ``standoff_m`` short of ``target_xy`` on the line from the origin (the
    origin itself when the target is nearer).

    Examples
    --------
    >>> goal_short_of([3.0, 4.0], 1.0).round(9).tolist()
    [2.4, 3.2]
    """
    t = np.asarray(target_xy, dtype=np.float64)
    dist = float(np.hypot(t[0], t[1]))
    if dist <= standoff_m:
        return np.zeros(2)
    out: FloatArray = t * (1.0 - standoff_m / dist)
    return out


def plan_stop(
    points_rover: ArrayLike,
    T_world_from_rover: ArrayLike,
    target_world: ArrayLike,
    *,
    range_sigma_m: ArrayLike | None = None,
    standoff_m: float = 1.0,
    grid_params: GridParams | None = None,
    arc_params: ArcParams | None = None,
) -> StopPlan:
    """Map the stop's cloud and choose the arc towards the goal short of the target.

    Parameters
    ----------
    points_rover : (N, 3) array_like of float, metres in the rover frame of the stop
    T_world_from_rover : (4, 4) array_like
        The estimated pose at the stop.
    target_world : (3,) array_like of float, metres
        The target as the rover knows it (e.g. its tracked 3D target).
    range_sigma_m : (N,) array_like, optional
    standoff_m : float
        Distance short of the target of the navigation goal (base placement does the rest).
    grid_params, arc_params : optional

    Returns
    -------
    StopPlan

    Raises
    ------
    ShapeError
        For a cloud, pose, sigma or target of the wrong shape (or a target not finite).
    """
    T = np.asarray(T_world_from_rover, dtype=np.float64)
    t = np.asarray(target_world, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        msg = f"target_world: expected three finite numbers (metres), got {t!r}"
        raise ShapeError(msg)
    if not (standoff_m >= 0 and math.isfinite(standoff_m)):
        msg = f"standoff_m: expected a distance >= 0 m, got {standoff_m}"
        raise ValueError(msg)
    T_wm = map_frame(T)
    t0 = time.perf_counter()
    grid = build_grid_map(
        points_rover,
        T_map_from_points=invert(T_wm) @ T,
        range_sigma_m=range_sigma_m,
        params=grid_params,
    )
    t1 = time.perf_counter()
    goal = goal_short_of(apply(invert(T_wm), t)[:2], standoff_m)
    choice = choose_arc(grid, goal, params=arc_params)
    t2 = time.perf_counter()
    return StopPlan(grid, choice, T_wm, goal, 1e3 * (t1 - t0), 1e3 * (t2 - t1))


def arc_end_pose(T_world_from_map: ArrayLike, curvature: float, length_m: float) -> FloatArray:
    """World ``(x, y, yaw)`` (metres, radians) where an arc from the map's origin ends.

    Examples
    --------
    >>> arc_end_pose(np.eye(4), 0.0, 1.5).tolist()
    [1.5, 0.0, 0.0]
    """
    T = np.asarray(T_world_from_map, dtype=np.float64)
    if T.shape != (4, 4):
        msg = f"T_world_from_map: expected a (4, 4) transform, got shape {T.shape}"
        raise ShapeError(msg)
    x, y, th = arc_poses(curvature, length_m)
    p = T[:2, :2] @ np.array([x, y]) + T[:2, 3]
    yaw = math.atan2(T[1, 0], T[0, 0]) + float(th)
    return np.array([p[0], p[1], math.atan2(math.sin(yaw), math.cos(yaw))])
