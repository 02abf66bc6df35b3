"""The instrument arm: a URDF loaded with Pinocchio; forward kinematics, Jacobians and IK.

:func:`load_arm` reads a URDF (checked first with the standard library's XML parser, so that a
joint naming a missing link or a missing tool frame is said in one line naming the file and the
key), builds a Pinocchio model and returns an :class:`Arm`. All poses are in the URDF's root
link frame (the arm base, mounted on the rover's ``arm_base`` frame). The *tool frame* has its
origin at the instrument's contact point and its +z axis along the approach direction.

The placement task has five dimensions: the tool point (3) and the approach axis (2; the roll
about it is free). :meth:`Arm.task_jacobian` is its (5, n) Jacobian, :meth:`Arm.manipulability`
Yoshikawa's ``sqrt(det(J J^T))`` of it (position rows in m/rad, axis rows in rad/rad) and
:meth:`Arm.solve_ik` a damped least-squares (Levenberg-Marquardt) solver on that task, projected
onto the joint limits, restarted from a few seeds. Pinocchio (``pin``) is imported on first use.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.formats.urdf import check_urdf
from rovertrack.errors import CalibrationError, ShapeError
from rovertrack.fileio import read_text

__all__ = ["DEFAULT_ARM_URDF", "Arm", "IKResult", "check_urdf", "default_arm", "load_arm"]

FloatArray = NDArray[np.float64]

#: The URDF shipped with the package: a Rocky 8 / MER IDD-like 5-DOF arm (tool frame ``tool``).
DEFAULT_ARM_URDF = "rocky8_arm.urdf"
IKStatus = Literal["ok", "failed"]


@dataclass(frozen=True)
class IKResult:
    """An inverse-kinematics answer.

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        ``""`` when ok; ``"out_of_reach"`` (the closest pose found misses the target by more
        than ``reach_tol_m`` / ``reach_tol_rad``) or ``"not_converged"`` (close, but not
        within the tolerances after ``max_iter`` iterations from every seed).
    q : (n,) ndarray of float64, rad
        The joint angles (within the limits); the best attempt when failed.
    position_err_m, axis_err_rad : float
        Remaining tool-point distance and angle between tool axis and wanted approach.
    iterations : int
        Iterations of the attempt returned.
    """

    status: IKStatus
    reason: str
    q: FloatArray
    position_err_m: float
    axis_err_rad: float
    iterations: int

    @property
    def ok(self) -> bool:
        """True when the solver converged."""
        return self.status == "ok"


class Arm:
    """A serial arm from a URDF: kinematics of the tool frame in the base (root link) frame.

    Build with :func:`load_arm` or :func:`default_arm`. Not thread-safe (one Pinocchio data).
    """

    def __init__(self, text: str, source: str, *, tool_frame: str = "tool") -> None:
        import pinocchio as pin

        self.source = source
        self.base_link, joints = check_urdf(text, source, tool_frame=tool_frame)
        try:
            self.model: Any = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as err:
            msg = f"{source}: Pinocchio cannot build the model ({str(err).splitlines()[0]})"
            raise CalibrationError(msg) from err
        if self.model.nq != self.model.nv:
            msg = f"{source}: only revolute and prismatic joints are supported"
            raise CalibrationError(msg)
        self.data: Any = self.model.createData()
        self.tool_frame = tool_frame
        body = pin.FrameType.BODY  # a link's frame first: a joint may share its name
        if self.model.existFrame(tool_frame, body):
            self.tool_id = int(self.model.getFrameId(tool_frame, body))
        elif self.model.existFrame(tool_frame, pin.FrameType.FIXED_JOINT):
            self.tool_id = int(self.model.getFrameId(tool_frame, pin.FrameType.FIXED_JOINT))
        else:
            msg = f"{source}: tool_frame {tool_frame!r}: expected a link or a fixed joint"
            raise CalibrationError(msg)
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.lower: FloatArray = np.array(self.model.lowerPositionLimit, dtype=np.float64)
        self.upper: FloatArray = np.array(self.model.upperPositionLimit, dtype=np.float64)
        self._pin = pin
        del joints

    def __repr__(self) -> str:
        return f"<Arm {self.source!r} {self.n}-DOF tool={self.tool_frame!r}>"

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nq)

    def _q(self, q: ArrayLike) -> FloatArray:
        a = np.asarray(q, dtype=np.float64)
        if a.shape != (self.n,) or not np.all(np.isfinite(a)):
            msg = f"q: expected {self.n} finite joint angles (rad), got shape {a.shape}"
            raise ShapeError(msg)
        return a

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: ArrayLike) -> FloatArray:
        """``T_base_from_tool`` (4, 4) for joint angles ``q`` (n,), rad."""
        pin, qa = self._pin, self._q(q)
        pin.forwardKinematics(self.model, self.data, qa)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(self.data.oMf[self.tool_id].homogeneous, dtype=np.float64)

    def jacobian(self, q: ArrayLike) -> FloatArray:
        """(6, n) Jacobian of the tool frame: rows ``[v; omega]`` of the tool point, base axes.

        Pinocchio's ``LOCAL_WORLD_ALIGNED`` Jacobian: the linear rows are the velocity of the
        tool point (m/rad), the angular rows the angular velocity, both in the base frame.
        """
        pin, qa = self._pin, self._q(q)
        J = pin.computeFrameJacobian(
            self.model, self.data, qa, self.tool_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(J, dtype=np.float64)

    def task_jacobian(self, q: ArrayLike) -> FloatArray:
        """(5, n) Jacobian of (tool point, approach-axis tilt): the placement task.

        Rows 0-2: the tool point's velocity (m/rad, base frame); rows 3-4: the rate of the
        approach axis ``a`` (tool +z) along the tool's x and y axes (``omega x a``, rad/rad).
        """
        qa = self._q(q)
        return self._task_jacobian(qa, self._fk(qa))

    def _fk(self, q: FloatArray) -> FloatArray:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(self.data.oMf[self.tool_id].homogeneous, dtype=np.float64)

    def _task_jacobian(self, q: FloatArray, T: FloatArray) -> FloatArray:
        pin = self._pin
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.tool_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        x, y = T[:3, 0], T[:3, 1]
        # d(a)/dq = omega x a; its components on x and y: x.(w x a) = w.(a x x) = w.y, and
        # y.(w x a) = w.(a x y) = -w.x (a right-handed tool frame).
        Jw = J[3:]
        return np.vstack([J[:3], y @ Jw, -(x @ Jw)])

    def manipulability(self, q: ArrayLike) -> float:
        """Yoshikawa's ``sqrt(det(J J^T))`` of :meth:`task_jacobian` (0 at a singularity)."""
        J = self.task_jacobian(q)
        return float(math.sqrt(max(float(np.linalg.det(J @ J.T)), 0.0)))

    def joint_margin_rad(self, q: ArrayLike) -> float:
        """Smallest distance of a joint from its limits, rad (negative outside them)."""
        qa = self._q(q)
        return float(np.min(np.minimum(qa - self.lower, self.upper - qa)))

    def reach_bound_m(self) -> float:
        """An upper bound of the tool point's distance from the base origin, metres (the sum of
        the joint offsets and the tool's offset from its joint)."""
        total = sum(float(np.linalg.norm(p.translation)) for p in self.model.jointPlacements)
        total += float(np.linalg.norm(self.model.frames[self.tool_id].placement.translation))
        return total

    def neutral(self) -> FloatArray:
        """The middle of every joint's range (a seed for IK)."""
        return 0.5 * (self.lower + self.upper)

    # ------------------------------------------------------------------ inverse kinematics
    def _error(
        self, q: FloatArray, p: FloatArray, a_goal: FloatArray
    ) -> tuple[FloatArray, float, float, FloatArray]:
        T = self._fk(q)
        a = T[:3, 2]
        c = float(np.clip(a @ a_goal, -1.0, 1.0))
        angle = math.acos(c)
        perp = a_goal - c * a
        norm = float(np.linalg.norm(perp))
        if norm < 1e-12:
            perp = T[:3, 0] if angle > 1.0 else np.zeros(3)
            norm = 1.0
        e_axis = angle * perp / norm
        e = np.concatenate([p - T[:3, 3], [T[:3, 0] @ e_axis, T[:3, 1] @ e_axis]])
        return e, float(np.linalg.norm(e[:3])), angle, T

    def seeds(self) -> list[FloatArray]:
        """Starting configurations of :meth:`solve_ik`: the neutral pose, elbow and shoulder
        variants, then eight fixed pseudo-random ones."""
        mid = self.neutral()
        out = [mid]
        span = self.upper - self.lower
        for k in range(1, min(self.n, 4)):
            for s in (0.25, -0.25):
                q = mid.copy()
                q[k] = np.clip(mid[k] + s * span[k], self.lower[k], self.upper[k])
                out.append(q)
        rng = np.random.default_rng(0)  # the same restarts on every call
        out += [self.lower + span * rng.uniform(0.1, 0.9, self.n) for _ in range(8)]
        return out

    def solve_ik(
        self,
        position: ArrayLike,
        approach: ArrayLike,
        *,
        seeds: Sequence[ArrayLike] | None = None,
        tol_m: float = 1e-5,
        tol_rad: float = 1e-5,
        reach_tol_m: float = 5e-3,
        reach_tol_rad: float = math.radians(2.0),
        max_iter: int = 200,
        damping: float = 1e-3,
        first: bool = False,
        default_seeds: bool = True,
        min_margin_rad: float = 0.0,
    ) -> IKResult:
        """Joint angles placing the tool point at ``position`` with its axis along ``approach``.

        Levenberg-Marquardt on the 5-D task error (point, axis tilt as a rotation vector): each
        step ``dq = J^T (J J^T + lambda I)^-1 e`` with ``lambda = damping * |e|^2 + 1e-9``
        (Sugihara's choice: Gauss-Newton near the goal, gradient-like far from it), then
        ``q`` is clipped to the joint limits. Each seed runs until the error is within
        ``tol_m`` and ``tol_rad``; of the converged answers the one farthest from the limits
        is returned.

        Parameters
        ----------
        position : (3,) array_like, metres, base frame
        approach : (3,) array_like
            Wanted tool +z axis (normalised here), base frame.
        seeds : sequence of (n,) array_like, optional
            Starting configurations; default :meth:`seeds` (a given list is tried first,
            then the defaults).
        first : bool
            Return the first converged answer (a warm start's), not the best of two.
        default_seeds : bool
            Also try :meth:`seeds` after the given ones (False: the given ones only).
        min_margin_rad : float
            An answer closer than this to a joint limit does not end the search early (the
            other branches, e.g. elbow up and down, are tried).

        Returns
        -------
        IKResult
        """
        p = np.asarray(position, dtype=np.float64).reshape(-1)
        a = np.asarray(approach, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or a.shape != (3,) or not np.all(np.isfinite(np.r_[p, a])):
            msg = f"position, approach: expected two finite 3-vectors, got {p.shape}, {a.shape}"
            raise ShapeError(msg)
        na = float(np.linalg.norm(a))
        if na < 1e-9:
            msg = "approach: expected a non-zero direction"
            raise ShapeError(msg)
        a = a / na
        starts = [self._q(s) for s in (seeds or [])]
        if default_seeds or not starts:
            starts += self.seeds()
        best: IKResult | None = None
        found: list[IKResult] = []
        for q0 in starts:
            res = self._lm(np.clip(q0, self.lower, self.upper), p, a, tol_m, tol_rad, max_iter,
                           damping)  # fmt: skip
            if res.ok:
                found.append(res)
                good = [r for r in found if self.joint_margin_rad(r.q) >= min_margin_rad]
                if (first and good) or len(good) >= 2:
                    break
            elif best is None or res.position_err_m + 0.1 * res.axis_err_rad < (
                best.position_err_m + 0.1 * best.axis_err_rad
            ):
                best = res
        if found:
            return max(found, key=lambda r: self.joint_margin_rad(r.q))
        assert best is not None
        far = best.position_err_m > reach_tol_m or best.axis_err_rad > reach_tol_rad
        return IKResult(
            "failed",
            "out_of_reach" if far else "not_converged",
            best.q,
            best.position_err_m,
            best.axis_err_rad,
            best.iterations,
        )

    def _lm(
        self,
        q: FloatArray,
        p: FloatArray,
        a: FloatArray,
        tol_m: float,
        tol_rad: float,
        max_iter: int,
        damping: float,
    ) -> IKResult:
        e, ep, ea, T = self._error(q, p, a)
        it = 0
        history = [float(e @ e)]
        for it in range(1, max_iter + 1):
            if it > 15 and history[-1] > 0.9 * history[-11]:
                break  # no progress in ten steps: a limit or a local minimum
            if ep <= tol_m and ea <= tol_rad:
                return IKResult("ok", "", q, ep, ea, it - 1)
            J = self._task_jacobian(q, T)
            lam = damping * float(e @ e) + 1e-9
            dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(5), e)
            q_new = np.clip(q + dq, self.lower, self.upper)
            e_new, ep_new, ea_new, T_new = self._error(q_new, p, a)
            if float(e_new @ e_new) > float(e @ e) and float(dq @ dq) < 1e-16:
                break  # stuck against a limit
            q, e, ep, ea, T = q_new, e_new, ep_new, ea_new, T_new
            history.append(float(e @ e))
        ok = ep <= tol_m and ea <= tol_rad
        return IKResult("ok" if ok else "failed", "", q, ep, ea, it)


def load_arm(path: str | Path, *, tool_frame: str = "tool", where: str | None = None) -> Arm:
    """An :class:`Arm` from a URDF file.

    Parameters
    ----------
    path : str or Path
        The URDF.
    tool_frame : str
        Link (or fixed joint) whose frame is the tool: origin at the contact, +z the approach.
    where : str, optional
        The file's name in messages (default: the path).

    Raises
    ------
    CalibrationError
        A file that cannot be read, or a URDF :func:`check_urdf` or Pinocchio refuses.
    """
    source = where or str(path)
    _, text = read_text(Path(path), error=CalibrationError, what="the URDF")
    return Arm(text, source, tool_frame=tool_frame)


def default_arm() -> Arm:
    """The packaged Rocky 8 / MER IDD-like arm (:data:`DEFAULT_ARM_URDF`, tool frame ``tool``)."""
    ref = resources.files("rovertrack.placement").joinpath("data", DEFAULT_ARM_URDF)
    return Arm(ref.read_text(encoding="utf-8"), f"rovertrack/placement/data/{DEFAULT_ARM_URDF}")
