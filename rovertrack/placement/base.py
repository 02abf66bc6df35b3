"""Base placement: the rover move that puts the target where the arm is most dexterous.

:func:`plan_base_placement` takes the target as the body cameras measure it at a stop (a point
and the surface normal in the rover frame, with covariances) and searches the moves
``(dx, dy, dheading)`` allowed by :class:`MoveLimits` (a coarse grid, then a pattern search
around the best cells; ground assumed level over the move) for the one maximising the arm's
manipulability (:meth:`~rovertrack.placement.arm.Arm.manipulability`) at the IK solution
with the tool axis along ``-normal``, among moves that keep every joint ``min_joint_margin_rad``
inside its limits, leave the target outside the rover's footprint and pass the
traversability hook (a callable of ``T_now_from_moved`` or a :class:`TraversabilityGrid`).
A move costs ``move_cost_per_m`` of the manipulability per metre (a radian of turn counts as
``turn_cost_m``), so that equal optima resolve to the shortest move.

Predicted placement error (the tool point against the true target, were the arm deployed after
the move on this estimate): ``cov = R^T cov_target R + J_move cov_move J_move^T +
arm_sigma_m^2 I`` in the moved rover frame, with ``R`` the move's rotation, ``cov_move`` the
move's execution error (``move_sigma_fraction`` of its length on x and y, and
``heading_sigma_rad_per_m`` per metre plus ``turn_sigma_fraction`` of the turn on heading)
and ``arm_sigma_m`` the arm's kinematic model error. Failures are values with a reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ShapeError
from rovertrack.placement.arm import Arm

__all__ = [
    "Footprint",
    "MoveLimits",
    "PlacementParams",
    "PlacementResult",
    "TraversabilityGrid",
    "move_T",
    "plan_base_placement",
]

FloatArray = NDArray[np.float64]
PlacementStatus = Literal["ok", "failed"]
#: ``T_now_from_moved`` (4, 4) -> whether the rover may drive there.
Traversable = Callable[[FloatArray], bool]


@dataclass(frozen=True)
class MoveLimits:
    """The moves a base-placement step may command (rover frame at the stop).

    ``dx`` in ``[-max_backward_m, max_forward_m]``, ``|dy| <= max_lateral_m`` (crab; 0 for a
    rover that cannot), ``|dheading| <= max_turn_rad`` (positive turns right: about +z,
    down). ``step_m`` / ``step_rad``: the coarse grid.
    """

    max_forward_m: float = 1.0
    max_backward_m: float = 1.0
    max_lateral_m: float = 0.5
    max_turn_rad: float = math.radians(30.0)
    step_m: float = 0.25
    step_rad: float = math.radians(15.0)


@dataclass(frozen=True)
class Footprint:
    """The rover body's outline on the ground (rover frame): ``x_min_m <= x <= x_max_m``,
    ``|y| <= half_width_m``."""

    x_min_m: float = -0.6
    x_max_m: float = 0.6
    half_width_m: float = 0.45

    def contains(self, xy: ArrayLike) -> bool:
        """Whether the point ``(x, y)`` (rover frame, metres) lies under the body."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1)
        return bool(self.x_min_m <= p[0] <= self.x_max_m and abs(p[1]) <= self.half_width_m)

    def sample_points(self, step_m: float = 0.1) -> FloatArray:
        """(K, 2) points covering the outline, rover frame (for a grid check)."""
        xs = np.arange(self.x_min_m, self.x_max_m + 1e-9, step_m)
        ys = np.arange(-self.half_width_m, self.half_width_m + 1e-9, step_m)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        return np.column_stack([X.ravel(), Y.ravel()])


@dataclass(frozen=True)
class TraversabilityGrid:
    """A boolean map of where the rover may stand, in the rover frame at the stop.

    Cell ``(i, j)`` is centred at ``(origin_m[0] + i * resolution_m, origin_m[1] + j *
    resolution_m)`` (x forward, y right); True = traversable. Points off the map are
    untraversable (unknown). Calling it with ``T_now_from_moved`` checks the whole footprint.
    """

    traversable: NDArray[np.bool_]
    origin_m: tuple[float, float]
    resolution_m: float
    footprint: Footprint = field(default_factory=Footprint)

    def __post_init__(self) -> None:
        t = np.asarray(self.traversable)
        if t.ndim != 2 or t.dtype != np.bool_ or not self.resolution_m > 0:
            msg = (
                f"TraversabilityGrid: expected a 2-D bool array and resolution_m > 0, got "
                f"{t.dtype} {t.shape} and {self.resolution_m}"
            )
            raise ShapeError(msg)

    def __call__(self, T_now_from_moved: FloatArray) -> bool:
        pts = self.footprint.sample_points(min(self.resolution_m, 0.1))
        T = np.asarray(T_now_from_moved, dtype=np.float64)
        xy = pts @ T[:2, :2].T + T[:2, 3]
        ij = np.rint((xy - np.asarray(self.origin_m)) / self.resolution_m).astype(int)
        h, w = self.traversable.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < h) & (ij[:, 1] >= 0) & (ij[:, 1] < w)
        return bool(inside.all() and self.traversable[ij[:, 0], ij[:, 1]].all())


@dataclass(frozen=True)
class PlacementParams:
    """Options of :func:`plan_base_placement` (see the module docstring for the error model)."""

    limits: MoveLimits = field(default_factory=MoveLimits)
    footprint: Footprint = field(default_factory=Footprint)
    min_joint_margin_rad: float = math.radians(5.0)
    max_surface_tilt_rad: float = math.radians(45.0)
    move_cost_per_m: float = 0.05
    turn_cost_m: float = 0.5
    arm_sigma_m: float = 0.002
    move_sigma_fraction: float = 0.02
    heading_sigma_rad_per_m: float = math.radians(0.5)
    turn_sigma_fraction: float = 0.02
    refine_rounds: int = 4


@dataclass(frozen=True)
class PlacementResult:
    """A base-placement decision.

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        ``""``; ``"target_under_rover"``, ``"surface_too_steep"``, ``"out_of_reach"`` (no
        allowed move lets the arm reach the target with the joint margin),
        ``"no_traversable_move"`` (some would, none is traversable), ``"ik_not_converged"``,
        ``"bad_target"`` (non-finite input).
    move : (3,) ndarray of float64
        ``(dx m, dy m, dheading rad)`` in the rover frame at the stop (NaN when failed).
    T_now_from_moved : (4, 4) ndarray of float64
        The commanded pose change.
    target_moved, approach_moved : (3,) ndarray of float64
        The target and the tool's approach axis in the moved rover frame.
    q : (n,) ndarray of float64, rad
        IK joint angles at the moved pose (NaN when failed).
    joint_names : tuple of str
    manipulability, manipulability_here : float
        At the chosen move; without moving (NaN where the arm cannot reach).
    joint_margin_rad : float
    T_rover_from_tool : (4, 4) ndarray of float64
        The tool pose of the IK solution (forward kinematics), moved rover frame.
    cov_tool_m2 : (3, 3) ndarray of float64
        Predicted covariance of the tool point against the true target, moved rover frame.
    predicted_err_mm : float
        ``1000 * sqrt(trace(cov_tool_m2))``: RMS 3-D placement error.
    approach_sigma_rad : float
        ``sqrt(trace(cov_normal))``: the tool axis' angular error.
    surface_tilt_rad : float
        Angle of the surface normal from the vertical.
    evaluated, feasible : int
        Moves for which IK ran, and those that passed every constraint.
    """

    status: PlacementStatus
    reason: str
    move: FloatArray
    T_now_from_moved: FloatArray
    target_moved: FloatArray
    approach_moved: FloatArray
    q: FloatArray
    joint_names: tuple[str, ...]
    manipulability: float
    manipulability_here: float
    joint_margin_rad: float
    T_rover_from_tool: FloatArray
    cov_tool_m2: FloatArray
    predicted_err_mm: float
    approach_sigma_rad: float
    surface_tilt_rad: float
    evaluated: int
    feasible: int

    @property
    def ok(self) -> bool:
        """True when a move was chosen."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """Plain values for a JSON file (NaN as None)."""

        def plain(x: Any) -> Any:
            if isinstance(x, np.ndarray):
                return [plain(v) for v in x.tolist()] if x.ndim else plain(float(x))
            if isinstance(x, list):
                return [plain(v) for v in x]
            if isinstance(x, float) and not math.isfinite(x):
                return None
            return x

        out: dict[str, Any] = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            out[k] = list(v) if isinstance(v, tuple) else plain(v)
        return out


def move_T(dx: float, dy: float, dheading: float) -> FloatArray:
    """``T_now_from_moved`` of a move: translate ``(dx, dy)``, turn ``dheading`` about +z."""
    c, s = math.cos(dheading), math.sin(dheading)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = (dx, dy)
    return T


def _nan_result(reason: str, arm: Arm, tilt: float, sig_a: float, here: float) -> PlacementResult:
    nan3, nan44 = np.full(3, np.nan), np.full((4, 4), np.nan)
    return PlacementResult(
        "failed", reason, nan3, nan44, nan3.copy(), nan3.copy(), np.full(arm.n, np.nan),
        arm.joint_names, math.nan, here, math.nan, nan44.copy(), np.full((3, 3), np.nan),
        math.nan, sig_a, tilt, 0, 0,
    )  # fmt: skip


class _Search:
    """Evaluates moves (IK at the moved pose) and remembers the answers."""

    def __init__(
        self,
        arm: Arm,
        T_base_from_rover: FloatArray,
        p: FloatArray,
        a: FloatArray,
        params: PlacementParams,
        traversable: Traversable | None,
    ) -> None:
        self.arm, self.T_br, self.p, self.a, self.prm = arm, T_base_from_rover, p, a, params
        self.trav = traversable
        self.reach = arm.reach_bound_m()
        self.cache: dict[tuple[float, float, float], tuple[float, Any]] = {}
        self.warm: list[FloatArray] = []
        self.evaluated = self.reachable = self.blocked = 0

    def moved(self, m: tuple[float, float, float]) -> tuple[FloatArray, FloatArray, FloatArray]:
        T = move_T(*m)
        R = T[:3, :3]
        return T, R.T @ (self.p - T[:3, 3]), R.T @ self.a

    def score(self, m: tuple[float, float, float]) -> float:
        """The move's objective (-inf when infeasible)."""
        key = (round(m[0], 6), round(m[1], 6), round(m[2], 8))
        if key in self.cache:
            return self.cache[key][0]
        lim, prm = self.prm.limits, self.prm
        out: tuple[float, Any] = (-math.inf, None)
        inside = (
            -lim.max_backward_m - 1e-9 <= m[0] <= lim.max_forward_m + 1e-9
            and abs(m[1]) <= lim.max_lateral_m + 1e-9
            and abs(m[2]) <= lim.max_turn_rad + 1e-9
        )
        T, p_m, a_m = self.moved(m)
        if inside and not prm.footprint.contains(p_m[:2]):
            p_b = self.T_br[:3, :3] @ p_m + self.T_br[:3, 3]
            a_b = self.T_br[:3, :3] @ a_m
            if float(np.linalg.norm(p_b)) <= self.reach:
                self.evaluated += 1
                seeds = [*self.warm[-1:], self.arm.neutral()]
                # Warm starts once one move has an answer; until then (and for staying where
                # the rover is) every default seed, so that the search starts from a solution.
                cold = not self.warm or key == (0.0, 0.0, 0.0)
                ik = self.arm.solve_ik(
                    p_b,
                    a_b,
                    seeds=seeds,
                    first=True,
                    default_seeds=cold,
                    max_iter=60,
                    min_margin_rad=prm.min_joint_margin_rad,
                )
                if ik.ok and self.arm.joint_margin_rad(ik.q) >= prm.min_joint_margin_rad:
                    self.reachable += 1
                    self.warm.append(ik.q)
                    if self.trav is not None and not self.trav(T):
                        self.blocked += 1
                    else:
                        cost = abs(m[0]) + abs(m[1]) + prm.turn_cost_m * abs(m[2])
                        w = self.arm.manipulability(ik.q)
                        out = (w * (1.0 - prm.move_cost_per_m * cost), ik)
        self.cache[key] = out
        return out[0]


def _check_target(x: ArrayLike, name: str, shape: tuple[int, ...]) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        msg = f"{name}: expected shape {shape}, got {a.shape}"
        raise ShapeError(msg)
    return a


def plan_base_placement(
    arm: Arm,
    T_rover_from_arm_base: ArrayLike,
    target_rover: ArrayLike,
    normal_rover: ArrayLike,
    cov_target: ArrayLike,
    cov_normal: ArrayLike | None = None,
    *,
    params: PlacementParams | None = None,
    traversable: Traversable | None = None,
) -> PlacementResult:
    """The rover move maximising the arm's manipulability on the target (see the module doc).

    Parameters
    ----------
    arm : Arm
    T_rover_from_arm_base : (4, 4) array_like
        Pose of the arm's root link on the rover (the rig's ``arm_base`` frame).
    target_rover : (3,) array_like, metres
        The target in the rover frame at this stop (body stereo).
    normal_rover : (3,) array_like
        Surface normal there, pointing out of the surface (up: ``-z``); the tool approaches
        along ``-normal``.
    cov_target : (3, 3) array_like, m^2
    cov_normal : (3, 3) array_like, optional
        The normal's covariance (only reported, as ``approach_sigma_rad``).
    params : PlacementParams, optional
    traversable : callable or TraversabilityGrid, optional
        ``traversable(T_now_from_moved) -> bool``; None: every move in the limits is.

    Returns
    -------
    PlacementResult
    """
    prm = params or PlacementParams()
    T_ra = _check_target(T_rover_from_arm_base, "T_rover_from_arm_base", (4, 4))
    p = _check_target(target_rover, "target_rover", (3,))
    n = _check_target(normal_rover, "normal_rover", (3,))
    Sp = _check_target(cov_target, "cov_target", (3, 3))
    Sn = np.zeros((3, 3)) if cov_normal is None else _check_target(cov_normal, "cov_normal", (3, 3))
    sig_a = float(math.sqrt(max(float(np.trace(Sn)), 0.0)))
    finite = np.all(np.isfinite(p)) and np.all(np.isfinite(n)) and np.all(np.isfinite(Sp))
    if not finite or float(np.linalg.norm(n)) < 1e-9:
        return _nan_result("bad_target", arm, math.nan, sig_a, math.nan)
    n = n / float(np.linalg.norm(n))
    tilt = float(math.acos(float(np.clip(-n[2], -1.0, 1.0))))
    T_br: FloatArray = np.asarray(np.linalg.inv(T_ra), dtype=np.float64)
    search = _Search(arm, T_br, p, -n, prm, traversable)
    here = search.score((0.0, 0.0, 0.0))
    w_here = math.nan
    if here > -math.inf:
        w_here = arm.manipulability(search.cache[(0.0, 0.0, 0.0)][1].q)
    if prm.footprint.contains(p[:2]):
        return _nan_result("target_under_rover", arm, tilt, sig_a, w_here)
    if tilt > prm.max_surface_tilt_rad:
        return _nan_result("surface_too_steep", arm, tilt, sig_a, w_here)
    lim = prm.limits
    xs = np.arange(-lim.max_backward_m, lim.max_forward_m + 1e-9, lim.step_m)
    ys = (
        np.arange(-lim.max_lateral_m, lim.max_lateral_m + 1e-9, lim.step_m)
        if lim.max_lateral_m > 0
        else np.zeros(1)
    )
    hs = (
        np.arange(-lim.max_turn_rad, lim.max_turn_rad + 1e-9, lim.step_rad)
        if lim.max_turn_rad > 0
        else np.zeros(1)
    )
    # Visit the grid outward from the present pose so warm starts stay near their answers.
    grid = sorted(
        ((float(x), float(y), float(h)) for x in xs for y in ys for h in hs),
        key=lambda m: abs(m[0]) + abs(m[1]) + abs(m[2]),
    )
    scored = sorted(((search.score(m), m) for m in grid), reverse=True)
    starts = [m for s, m in scored[:3] if s > -math.inf]
    if here > -math.inf:
        starts.append((0.0, 0.0, 0.0))
    if not starts:
        reason = "no_traversable_move" if search.blocked else "out_of_reach"
        return _nan_result(reason, arm, tilt, sig_a, w_here)
    best_s, best = max((search.score(m), m) for m in starts)
    for m0 in starts:
        m, s = m0, search.score(m0)
        step = np.array([lim.step_m, lim.step_m, lim.step_rad]) / 2.0
        for _ in range(prm.refine_rounds):
            improved = True
            while improved:
                improved = False
                for k in range(3):
                    for sgn in (1.0, -1.0):
                        cand = list(m)
                        cand[k] += sgn * step[k]
                        c = (cand[0], cand[1], cand[2])
                        sc = search.score(c)
                        if sc > s + 1e-12:
                            m, s, improved = c, sc, True
            step /= 2.0
        if s > best_s:
            best_s, best = s, m
    T, p_m, a_m = search.moved(best)
    p_b = T_br[:3, :3] @ p_m + T_br[:3, 3]
    a_b = T_br[:3, :3] @ a_m
    warm = search.cache[(round(best[0], 6), round(best[1], 6), round(best[2], 8))][1]
    ik = arm.solve_ik(p_b, a_b, seeds=[warm.q], min_margin_rad=prm.min_joint_margin_rad)
    if not ik.ok:
        return _nan_result("ik_not_converged", arm, tilt, sig_a, w_here)
    cov = _predicted_cov(p, Sp, best, prm)
    return PlacementResult(
        "ok", "", np.array(best), T, p_m, a_m, ik.q, arm.joint_names,
        arm.manipulability(ik.q), w_here, arm.joint_margin_rad(ik.q), T_ra @ arm.fk(ik.q),
        cov, 1e3 * float(math.sqrt(float(np.trace(cov)))), sig_a, tilt,
        search.evaluated, search.reachable - search.blocked,
    )  # fmt: skip


def _predicted_cov(
    p: FloatArray, Sp: FloatArray, m: tuple[float, float, float], prm: PlacementParams
) -> FloatArray:
    """The tool point's covariance against the true target in the moved frame (module doc)."""
    T = move_T(*m)
    R = T[:3, :3]
    dist = math.hypot(m[0], m[1])
    s_xy = prm.move_sigma_fraction * dist
    s_h = prm.heading_sigma_rad_per_m * dist + prm.turn_sigma_fraction * abs(m[2])
    # p_moved = Rz(h)^T (p - t): derivatives in (tx, ty, h) at the commanded move.
    d = p - T[:3, 3]
    dRt = np.array([[-math.sin(m[2]), math.cos(m[2]), 0.0],
                    [-math.cos(m[2]), -math.sin(m[2]), 0.0],
                    [0.0, 0.0, 0.0]])  # fmt: skip
    J = np.column_stack([-R.T[:, 0], -R.T[:, 1], dRt @ d])
    Sm = np.diag([s_xy**2, s_xy**2, s_h**2])
    return R.T @ Sp @ R + J @ Sm @ J.T + prm.arm_sigma_m**2 * np.eye(3)
