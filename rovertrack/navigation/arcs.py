"""Drive-arc choice over a traversability map (Morphin's local and global costs).

Each candidate is a forward arc of constant curvature ``kappa`` (1/m, positive turns right:
the map frame has x forward, y right) and length ``L`` from the rover's pose at the map's
origin. Its poses are sampled every ``sample_m``; at each the map's cell (which already holds
the rover's whole footprint, :mod:`rovertrack.navigation.grid`) gives a local cost
``1 - goodness``, ``unknown_cost`` where the map is unknown (but nothing under the rover's
present footprint, which it stands on), and refuses the arc at an obstacle or past the map.
The global cost is the distance from the arc's end to the goal around the map's obstacles (a
grid geodesic, :func:`goal_distance`, through unknown cells as if free, then straight on from
where the goal leaves the map) plus a weighted heading error towards it. The chosen arc
minimises ``local_weight * integral(local) + goal_weight * distance + heading_weight *
|heading error|``; its length is the distance along it (the best of the candidate lengths of
that curvature). No safe arc is a result with a reason, not an exception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.navigation.grid import OBSTACLE, UNKNOWN, GridMap

__all__ = ["ArcChoice", "ArcParams", "arc_poses", "choose_arc", "fit_arc", "goal_distance"]

#: Added to the straight-line distance of an arc end with no path to the goal on the map.
UNREACHABLE_PENALTY_M = 10.0

ArcStatus = Literal["ok", "at_goal", "no_safe_arc"]
#: Why a candidate was refused (``""``: it was not).
REFUSALS = ("obstacle", "unknown", "off_map")


@dataclass(frozen=True)
class ArcParams:
    """The candidate arcs and the cost weights.

    Attributes
    ----------
    curvatures : tuple of float
        Candidate curvatures, 1/m (|kappa| <= 1 / the tightest turning radius).
    lengths_m : tuple of float
        Candidate lengths along each arc (the paper: 0.5 to 1.5 m).
    sample_m : float
        Spacing of the poses sampled along an arc.
    unknown_cost : float
        Local cost of a pose over an unknown cell (a known cell costs ``1 - goodness``).
    max_unknown_fraction : float
        An arc with more of its poses unknown (outside the rover's footprint) is refused.
    local_weight, goal_weight, heading_weight : float
        Weights of the integrated local cost (per metre), of the end's distance to the goal
        (per metre) and of the end's heading error towards the goal (per radian).
    goal_tolerance_m : float
        Within this distance of the goal no arc is chosen (status ``"at_goal"``; the paper's
        navigation needs 1 m, base placement does the rest).
    """

    curvatures: tuple[float, ...] = tuple(np.round(np.linspace(-1.0, 1.0, 11), 6).tolist())
    lengths_m: tuple[float, ...] = (0.5, 1.0, 1.5)
    sample_m: float = 0.05
    unknown_cost: float = 0.6
    max_unknown_fraction: float = 0.5
    local_weight: float = 1.0
    goal_weight: float = 1.0
    heading_weight: float = 0.1
    goal_tolerance_m: float = 0.3

    def __post_init__(self) -> None:
        def bad(key: str, expected: str) -> None:
            msg = f"ArcParams.{key}: expected {expected}, got {getattr(self, key)!r}"
            raise ValueError(msg)

        if not self.curvatures or not all(math.isfinite(k) for k in self.curvatures):
            bad("curvatures", "one or more finite curvatures (1/m)")
        if not self.lengths_m or not all(x > 0 and math.isfinite(x) for x in self.lengths_m):
            bad("lengths_m", "one or more lengths > 0 m")
        if not self.sample_m > 0:
            bad("sample_m", "a spacing > 0 m")
        if not 0 <= self.max_unknown_fraction <= 1:
            bad("max_unknown_fraction", "a fraction in [0, 1]")
        for key in ("unknown_cost", "local_weight", "goal_weight", "heading_weight"):
            if not (getattr(self, key) >= 0 and math.isfinite(getattr(self, key))):
                bad(key, "a finite value >= 0")
        if not self.goal_tolerance_m >= 0:
            bad("goal_tolerance_m", "a distance >= 0 m")


@dataclass(frozen=True, eq=False)
class ArcChoice:
    """The arcs evaluated at one stop and the one chosen.

    Attributes
    ----------
    status : {"ok", "at_goal", "no_safe_arc"}
    reason : str
        ``""`` when ok; ``"goal_within_<d>m"``; or for no safe arc the refusals counted,
        e.g. ``"no_safe_arc:obstacle=28+unknown=5"``.
    curvature : float
        The chosen curvature, 1/m (NaN unless ok).
    length_m : float
        The distance along it (NaN unless ok).
    cost : float
        Its total cost (NaN unless ok).
    curvatures, lengths_m : (K,) ndarray of float64
        Every candidate.
    local_cost, goal_cost, total_cost : (K,) ndarray of float64
        Per candidate (``inf`` total for a refused one).
    refused : (K,) ndarray of str
        ``""`` or one of ``obstacle``, ``unknown``, ``off_map``.
    goal_xy : (2,) ndarray of float64
        The goal in the map frame.
    """

    status: ArcStatus
    reason: str
    curvature: float
    length_m: float
    cost: float
    curvatures: FloatArray = field(repr=False)
    lengths_m: FloatArray = field(repr=False)
    local_cost: FloatArray = field(repr=False)
    goal_cost: FloatArray = field(repr=False)
    total_cost: FloatArray = field(repr=False)
    refused: NDArray[np.str_] = field(repr=False)
    goal_xy: FloatArray = field(repr=False)

    @property
    def ok(self) -> bool:
        """True when an arc was chosen."""
        return self.status == "ok"

    @property
    def index(self) -> int:
        """Index of the chosen candidate (-1 unless ok)."""
        if not self.ok:
            return -1
        same = (self.curvatures == self.curvature) & (self.lengths_m == self.length_m)
        return int(np.flatnonzero(same)[0])

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON (NaN and inf as None)."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "status": self.status,
            "reason": self.reason,
            "curvature": num(self.curvature),
            "length_m": num(self.length_m),
            "cost": num(self.cost),
            "goal_xy": [num(v) for v in self.goal_xy],
            "candidates": [
                {
                    "curvature": float(k),
                    "length_m": float(L),
                    "local_cost": num(lc),
                    "goal_cost": num(gc),
                    "total_cost": num(tc),
                    "refused": str(r),
                }
                for k, L, lc, gc, tc, r in zip(
                    self.curvatures,
                    self.lengths_m,
                    self.local_cost,
                    self.goal_cost,
                    self.total_cost,
                    self.refused,
                    strict=True,
                )
            ],
        }


def arc_poses(curvature: ArrayLike, s: ArrayLike) -> FloatArray:
    """Poses ``(..., 3)`` = ``(x, y, heading)`` after driving ``s`` metres on arcs from the
    origin heading +x (map frame; ``curvature`` > 0 turns right, towards +y).

    Examples
    --------
    >>> arc_poses(0.0, 1.0).round(6).tolist()
    [1.0, 0.0, 0.0]
    >>> arc_poses(1.0, np.pi / 2).round(6).tolist()
    [1.0, 1.0, 1.570796]
    """
    k, t = np.broadcast_arrays(
        np.asarray(curvature, dtype=np.float64), np.asarray(s, dtype=np.float64)
    )
    th = k * t
    small = np.abs(k) < 1e-9
    ks = np.where(small, 1.0, k)
    x = np.where(small, t, np.sin(th) / ks)
    y = np.where(small, 0.5 * k * t * t, (1.0 - np.cos(th)) / ks)
    return np.stack([x, y, th], axis=-1)


def fit_arc(dx: float, dy: float) -> tuple[float, float]:
    """The forward arc from the origin (heading +x) through ``(dx, dy)``: ``(curvature, length)``.

    The circle tangent to the heading at the origin through the point (a straight line when
    ``dy`` is 0); for the arc a rover drove between two stops.

    Examples
    --------
    >>> [round(v, 6) for v in fit_arc(1.0, 1.0)]
    [1.0, 1.570796]
    """
    d2 = dx * dx + dy * dy
    if d2 < 1e-12:
        return 0.0, 0.0
    k = 2.0 * dy / d2
    if abs(k) < 1e-9:
        return 0.0, float(dx)
    theta = 2.0 * math.atan2(dy, dx)  # heading change along the circle
    return float(k), float(theta / k)


def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = (a + np.pi) % (2 * np.pi) - np.pi
    return out


def goal_distance(grid: GridMap, goal_xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Distance (metres) from every cell to the goal around the map's obstacles.

    A geodesic over the cells (8-connected, :class:`skimage.graph.MCP_Geometric`): obstacles
    are impassable, traversable and unknown cells cost their length (the global planner is
    optimistic about what it has not seen, as D* is). A goal off the map is replaced by the
    map's point nearest to it, and the rest of the way is added as a straight line.

    Returns
    -------
    distance_m : (nx, ny) ndarray of float64
        ``inf`` where the goal cannot be reached on the map.
    goal_on_map_xy : (2,) ndarray of float64
        Where the geodesic ends.
    """
    from skimage.graph import MCP_Geometric

    p = grid.params
    g = np.asarray(goal_xy, dtype=np.float64)
    eps = 1e-6 * p.cell_m
    gm = np.array(
        [
            np.clip(g[0], p.x_range_m[0] + eps, p.x_range_m[1] - eps),
            np.clip(g[1], p.y_range_m[0] + eps, p.y_range_m[1] - eps),
        ]
    )
    ij, _ = grid.cell_of(gm)
    costs = np.where(grid.state == OBSTACLE, np.inf, 1.0)
    costs[ij[0], ij[1]] = 1.0  # a goal on an obstacle is still where the paths lead
    cum, _ = MCP_Geometric(costs).find_costs([(int(ij[0]), int(ij[1]))])
    out: FloatArray = np.asarray(cum, np.float64) * p.cell_m + float(np.hypot(*(g - gm)))
    return out, gm


def choose_arc(grid: GridMap, goal_xy: ArrayLike, *, params: ArcParams | None = None) -> ArcChoice:
    """Evaluate every candidate arc on ``grid`` towards ``goal_xy`` and choose the best.

    Parameters
    ----------
    grid : GridMap
        The stop's map (rover at its origin, heading +x).
    goal_xy : (2,) array_like of float, metres
        The goal in the map frame (e.g. the navigation goal short of the target).
    params : ArcParams, optional

    Returns
    -------
    ArcChoice
        ``no_safe_arc`` (every candidate refused) and ``at_goal`` are values with a reason.

    Raises
    ------
    ShapeError
        For a goal that is not two finite numbers.
    """
    p = ArcParams() if params is None else params
    g = np.asarray(goal_xy, dtype=np.float64)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        msg = f"goal_xy: expected two finite numbers (map frame, metres), got {g!r}"
        raise ShapeError(msg)
    kap2, lens2 = np.meshgrid(
        np.asarray(p.curvatures, np.float64), np.asarray(p.lengths_m, np.float64), indexing="ij"
    )
    kap, lens = kap2.ravel(), lens2.ravel()
    n = len(kap)
    steps = max(math.ceil(max(p.lengths_m) / p.sample_m), 1)
    frac = (np.arange(steps) + 0.5) / steps  # mid-points of equal pieces of each arc
    s = lens[:, None] * frac[None, :]
    ds = lens / steps
    poses = arc_poses(kap[:, None], s)
    ij, inside = grid.cell_of(poses[..., :2])
    state = grid.state[ij[..., 0], ij[..., 1]]
    good = grid.goodness[ij[..., 0], ij[..., 1]]
    under = np.hypot(poses[..., 0], poses[..., 1]) < grid.params.footprint_radius_m
    unknown = inside & (state == UNKNOWN) & ~under
    cost = np.where(state == UNKNOWN, np.where(under, 0.0, p.unknown_cost), 1.0 - good)
    cost = np.where(inside, cost, 0.0)
    local = cost.sum(axis=1) * ds
    end = arc_poses(kap, lens)
    to_goal = g[None, :] - end[:, :2]
    dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
    geo, _ = goal_distance(grid, g)
    e_ij, e_in = grid.cell_of(end[:, :2])
    along = np.where(e_in, geo[e_ij[:, 0], e_ij[:, 1]], np.inf)
    dist = np.where(np.isfinite(along), along, dist + UNREACHABLE_PENALTY_M)
    heading_err = np.abs(_wrap(np.arctan2(to_goal[:, 1], to_goal[:, 0]) - end[:, 2]))
    heading_err = np.where(dist > 1e-6, heading_err, 0.0)
    goal_cost = p.goal_weight * dist + p.heading_weight * heading_err
    refused = np.full(n, "", dtype="<U8")
    refused[np.mean(unknown, axis=1) > p.max_unknown_fraction] = "unknown"
    refused[np.any(inside & (state == OBSTACLE), axis=1)] = "obstacle"
    refused[~np.all(inside, axis=1)] = "off_map"
    total = np.where(refused == "", p.local_weight * local + goal_cost, np.inf)
    common: dict[str, Any] = {
        "curvatures": kap,
        "lengths_m": lens,
        "local_cost": local,
        "goal_cost": goal_cost,
        "total_cost": total,
        "refused": refused,
        "goal_xy": g,
    }
    nan = math.nan
    d0 = float(np.hypot(*g))
    if d0 <= p.goal_tolerance_m:
        return ArcChoice("at_goal", f"goal_within_{p.goal_tolerance_m:g}m", nan, nan, nan, **common)
    if not np.isfinite(total).any():
        counts = [f"{r}={int((refused == r).sum())}" for r in REFUSALS if (refused == r).any()]
        return ArcChoice("no_safe_arc", "no_safe_arc:" + "+".join(counts), nan, nan, nan, **common)
    best = int(np.argmin(total))
    return ArcChoice("ok", "", float(kap[best]), float(lens[best]), float(total[best]), **common)
