"""Navigation: a Morphin-style traversability map and the choice of a drive arc.

* :mod:`~rovertrack.navigation.grid`: the stop's point cloud binned into a grid; slope,
  roughness and step height over the rover's footprint; unknown cells; goodness.
* :mod:`~rovertrack.navigation.arcs`: candidate forward arcs, local cost along each, global
  cost towards the goal; the chosen arc and distance, or no safe arc as a value.
* :mod:`~rovertrack.navigation.plan`: one stop's decision from arrays (cloud, estimated pose,
  target): map, goal short of the target, arc, and the world pose the arc ends at.
* :mod:`~rovertrack.navigation.cloud`: a stop's cloud from a traverse's stereo pairs (dense
  stereo), and its true cloud from the rendered range maps (for evaluation).
* :mod:`~rovertrack.navigation.run`: every stop of a traverse, offline (``rovertrack
  navigate``); :mod:`~rovertrack.navigation.overlay` and :mod:`~rovertrack.navigation.report`
  draw and report it.
"""

from __future__ import annotations

from rovertrack.navigation.arcs import ArcChoice, ArcParams, arc_poses, choose_arc, fit_arc
from rovertrack.navigation.grid import (
    OBSTACLE,
    TRAVERSABLE,
    UNKNOWN,
    GridMap,
    GridParams,
    build_grid_map,
    map_frame,
)
from rovertrack.navigation.plan import StopPlan, arc_end_pose, goal_short_of, plan_stop

__all__ = [
    "OBSTACLE",
    "TRAVERSABLE",
    "UNKNOWN",
    "ArcChoice",
    "ArcParams",
    "GridMap",
    "GridParams",
    "StopPlan",
    "arc_end_pose",
    "arc_poses",
    "build_grid_map",
    "choose_arc",
    "fit_arc",
    "goal_short_of",
    "map_frame",
    "plan_stop",
]
