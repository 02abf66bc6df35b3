"""The OpenCV fisheye camera model (Kannala-Brandt, ``cv2.fisheye``; ROS ``equidistant``).

For a point in the camera frame ``(X, Y, Z)`` (x right, y down, z forward), ``rho = hypot(X, Y)``,
the angle from the optical axis ``theta = atan2(rho, Z)`` and the coefficients ``(k1, k2, k3,
k4)``::

    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    x' = theta_d X / rho          y' = theta_d Y / rho
    u = fx x' + skew y' + cx      v = fy y' + cy

``cv2.fisheye.projectPoints`` writes the skew as ``alpha = skew / fx`` and computes ``theta``
as ``atan(rho / Z)``, so it agrees for points in front (``Z > 0``); this model also sees past
90 degrees where its lens does. Domain: angles below the first one where ``theta_d`` stops
increasing (and below pi); beyond it points project, and pixels unproject, to NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.polynomial import polynomial as npoly
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.cahv import check_image_size, rigid_parts
from rovertrack.calib.image_edge import edge_pixels, edge_scale
from rovertrack.calib.pinhole import PinholeModel, _check_pose, _finite_float
from rovertrack.errors import CalibrationError

__all__ = ["FisheyeModel"]

BoolArray = NDArray[np.bool_]

_NEWTON_ITERS = 50
_NEWTON_TOL = 1e-14  # radians of theta_d


def _theta_limit(k: FloatArray) -> float:
    """First angle in (0, pi] where ``d theta_d / d theta`` stops being positive."""
    # d theta_d / d theta = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 + 9 k4 s^4 with s = theta^2
    c = npoly.polytrim(np.array([1.0, 3 * k[0], 5 * k[1], 7 * k[2], 9 * k[3]]), tol=0.0)
    limit = np.pi
    if c.size > 1:
        roots = npoly.polyroots(c)
        real = roots.real[(np.abs(roots.imag) <= 1e-9 * np.abs(roots)) & (roots.real > 0.0)]
        if real.size:
            limit = min(limit, float(np.sqrt(real.min())))
    return float(limit)


@dataclass(frozen=True, eq=False, repr=False, init=False)
class FisheyeModel(CameraModel):
    """OpenCV fisheye (Kannala-Brandt) camera with its pose in a reference frame.

    Parameters
    ----------
    fx, fy : float, pixels
        Focal lengths (positive).
    cx, cy : float, pixels
        Principal point.
    skew : float, pixels
        ``K[0, 1]`` (OpenCV's ``alpha`` times ``fx``).
    distortion : sequence of 4 floats
        ``(k1, k2, k3, k4)``, as ``cv2.fisheye`` (read-only copy).
    width, height : int
        Image size in pixels.
    T_frame_from_cam : (4, 4) array_like
        Pose of the camera (x right, y down, z forward) in ``frame``; identity by default.
    frame : str, optional
        Reference frame the points are expressed in.

    Examples
    --------
    >>> cam = FisheyeModel(300.0, 300.0, 319.5, 239.5, distortion=(0.01, 0.0, 0.0, 0.0),
    ...                    width=640, height=480)
    >>> cam.project([[1.0, 0.0, 1.0]]).round(6).tolist()  # 45 degrees off axis
    [[556.572868, 239.5]]
    """

    kind: ClassVar[str] = "FISHEYE"
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float
    distortion: FloatArray
    width: int
    height: int
    T_frame_from_cam: FloatArray
    frame: str | None

    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        *,
        skew: float = 0.0,
        distortion: ArrayLike = (0.0, 0.0, 0.0, 0.0),
        width: int,
        height: int,
        T_frame_from_cam: ArrayLike | None = None,
        frame: str | None = None,
    ) -> None:
        values = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "skew": skew}
        for name, value in values.items():
            object.__setattr__(self, name, _finite_float(value, name))
        for name in ("fx", "fy"):
            if getattr(self, name) <= 0.0:
                msg = f"{name}: expected a positive focal length in pixels, got {values[name]!r}"
                raise CalibrationError(msg)
        try:
            dist = np.array(distortion, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, OverflowError) as err:
            msg = f"distortion: expected 4 numbers (k1, k2, k3, k4), got {distortion!r}"
            raise CalibrationError(msg) from err
        if dist.size != 4:
            msg = f"distortion: expected 4 fisheye coefficients (k1, k2, k3, k4), got {dist.size}"
            raise CalibrationError(msg)
        if not np.all(np.isfinite(dist)):
            msg = f"distortion: expected finite numbers, got {dist.tolist()}"
            raise CalibrationError(msg)
        dist.setflags(write=False)
        object.__setattr__(self, "distortion", dist)
        w, h = check_image_size(width, height)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        pose = np.eye(4) if T_frame_from_cam is None else T_frame_from_cam
        object.__setattr__(self, "T_frame_from_cam", _check_pose(pose))
        if frame is not None and not isinstance(frame, str):
            msg = f"frame: expected a frame name or None, got {frame!r}"
            raise CalibrationError(msg)
        object.__setattr__(self, "frame", frame)

    # ----------------------------------------------------------- derived values
    @property
    def K(self) -> FloatArray:
        """Camera matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` (a new array)."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion_coefficients(self) -> FloatArray:
        """``(k1, k2, k3, k4)`` as a new array (``cv2.fisheye``'s ``D``)."""
        return self.distortion.copy()

    @property
    def n_distortion(self) -> int:
        """The number of coefficients (always 4), as :attr:`PinholeModel.n_distortion`."""
        return 4

    @property
    def has_distortion(self) -> bool:
        """True when any coefficient is non-zero (the lens is then not purely equidistant)."""
        return bool(np.any(self.distortion != 0.0))

    @cached_property
    def theta_limit(self) -> float:
        """Largest angle from the optical axis (radians) inside the model's domain."""
        return _theta_limit(self.distortion)

    def intrinsics(self) -> tuple[FloatArray, FloatArray]:
        """Return ``(K, T_frame_from_cam)`` as new arrays, like :meth:`PinholeModel.intrinsics`."""
        return self.K, np.array(self.T_frame_from_cam, dtype=np.float64)

    def _theta_d(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``theta_d`` and ``d theta_d / d theta``."""
        k1, k2, k3, k4 = self.distortion
        s = theta * theta
        poly = 1.0 + s * (k1 + s * (k2 + s * (k3 + s * k4)))
        dpoly = 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * (7.0 * k3 + s * 9.0 * k4)))
        return theta * poly, dpoly

    # ------------------------------------------------------------ the mapping
    def _project_cam(self, pc: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Camera-frame points (N, 3) -> pixels (N, 2) and d(u, v)/d(X, Y, Z) (N, 2, 3)."""
        X, Y, Z = pc[:, 0], pc[:, 1], pc[:, 2]
        n = pc.shape[0]
        with np.errstate(all="ignore"):
            rho2 = X * X + Y * Y
            rho = np.sqrt(rho2)
            n2 = rho2 + Z * Z
            theta = np.arctan2(rho, Z)
            td, dtd = self._theta_d(theta)
            ok = (n2 > 0.0) & (theta < self.theta_limit)
            near = rho <= 1e-9 * np.abs(Z)  # on the axis: the pinhole limit
            scale = np.where(near, 1.0 / Z, td / rho)  # x' = scale X, y' = scale Y
            xd, yd = scale * X, scale * Y
            # d theta / d(X, Y, Z) and d scale / d(X, Y, Z) off the axis
            dth = np.stack([Z * X / (rho * n2), Z * Y / (rho * n2), -rho / n2], axis=1)
            dscale_dth = dtd / rho
            drho = np.stack([X / rho, Y / rho, np.zeros(n)], axis=1)
            ds = dscale_dth[:, None] * dth - (td / rho2)[:, None] * drho
            jn = np.zeros((n, 2, 3))
            jn[:, 0, :] = X[:, None] * ds
            jn[:, 1, :] = Y[:, None] * ds
            jn[:, 0, 0] += scale
            jn[:, 1, 1] += scale
            jn[near] = 0.0
            jn[near, 0, 0] = jn[near, 1, 1] = 1.0 / Z[near]
            jn[near, 0, 2] = -X[near] / Z[near] ** 2
            jn[near, 1, 2] = -Y[near] / Z[near] ** 2
            ok &= ~near | (Z > 0.0)
            uv = np.stack([self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy], axis=1)
            kl = np.array([[self.fx, self.skew], [0.0, self.fy]])
            jac = kl @ jn
        uv[~ok] = np.nan
        jac[~ok] = np.nan
        return uv, jac

    def _to_cam(self, p: FloatArray) -> FloatArray:
        T = self.T_frame_from_cam
        out: FloatArray = (p - T[:3, 3]) @ T[:3, :3]
        return out

    def _project(self, p: FloatArray) -> FloatArray:
        return self._project_cam(self._to_cam(p))[0]

    def _project_jacobian(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        uv, jac = self._project_cam(self._to_cam(p))
        return uv, jac @ self.T_frame_from_cam[:3, :3].T

    def _undistort_theta(self, td: FloatArray) -> FloatArray:
        """The angle ``theta`` of each ``theta_d`` (Newton's method; NaN outside the domain)."""
        lim = self.theta_limit
        td_max = float(self._theta_d(np.array([lim]))[0][0])
        with np.errstate(all="ignore"):
            inside = (td >= 0.0) & (td < td_max)
            theta = np.where(inside, np.minimum(td, 0.999 * lim), np.nan)
            for _ in range(_NEWTON_ITERS):
                f, df = self._theta_d(theta)
                step = (f - td) / df
                theta = np.clip(theta - step, 0.0, lim)
                if not np.any(np.abs(step) > _NEWTON_TOL):
                    break
            f, _ = self._theta_d(theta)
            bad = ~(np.abs(f - td) <= _NEWTON_TOL * (1.0 + td)) | ~inside
        theta[bad] = np.nan
        return theta

    def _unproject_cam(self, q: FloatArray) -> FloatArray:
        """Pixels (N, 2) -> unit directions in the camera frame (NaN outside the domain)."""
        yd = (q[:, 1] - self.cy) / self.fy
        xd = (q[:, 0] - self.cx - self.skew * yd) / self.fx
        td = np.hypot(xd, yd)
        theta = self._undistort_theta(td)
        with np.errstate(all="ignore"):
            s = np.where(td > 0.0, np.sin(theta) / td, 1.0)
        d = np.stack([s * xd, s * yd, np.cos(theta)], axis=1)
        d[~np.isfinite(theta)] = np.nan
        return d

    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        d = self._unproject_cam(q)
        T = self.T_frame_from_cam
        origins = np.broadcast_to(T[:3, 3], d.shape).copy()
        return origins, d @ T[:3, :3].T

    # ------------------------------------------------------------ derived models
    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> FisheyeModel:
        """The same camera expressed in another frame: the pose becomes ``T_new_from_old @ T``."""
        R, t = rigid_parts(T_new_from_old)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return self._replace(T_frame_from_cam=T @ self.T_frame_from_cam, frame=frame)

    def _replace(self, **changes: Any) -> FisheyeModel:
        kwargs: dict[str, Any] = {
            "skew": self.skew,
            "distortion": self.distortion_coefficients,
            "width": self.width,
            "height": self.height,
            "T_frame_from_cam": self.T_frame_from_cam,
            "frame": self.frame,
        }
        kwargs.update(changes)
        return FisheyeModel(self.fx, self.fy, self.cx, self.cy, **kwargs)

    def linearized(
        self,
        *,
        width: int | None = None,
        height: int | None = None,
        fov: Literal["inside", "all"] = "inside",
    ) -> PinholeModel:
        """A distortion-free pinhole model of the same camera (same pose), for rectification.

        As :meth:`PinholeModel.linearized`: the principal point is the new image's centre and
        ``fx``, ``fy`` are this model's scaled by one factor; ``fov="inside"`` is the smallest
        scale at which every new pixel sees inside this image, ``fov="all"`` the largest at
        which the whole of this image lands inside the new one.

        Raises
        ------
        CalibrationError
            If ``fov`` is unknown, the optical axis does not project inside the image, or
            (``fov="all"``) the image sees 90 degrees or more from its axis, which no pinhole
            image holds.
        """
        w = self.width if width is None else width
        h = self.height if height is None else height
        w, h = check_image_size(w, h)
        if fov not in ("inside", "all"):
            msg = f"fov: expected 'inside' or 'all', got {fov!r}"
            raise CalibrationError(msg)
        hw, hh = (w - 1) / 2.0, (h - 1) / 2.0
        if fov == "all":
            d = self._unproject_cam(edge_pixels(self.width, self.height))
            with np.errstate(all="ignore"):
                if not np.all(d[:, 2] > 1e-9):
                    msg = (
                        "linearized: the image edge sees 90 degrees or more from the axis "
                        "(or lies outside the domain): no pinhole image holds it"
                    )
                    raise CalibrationError(msg)
                x, y = d[:, 0] / d[:, 2], d[:, 1] / d[:, 2]
                limits = np.concatenate([hw / (self.fx * np.abs(x)), hh / (self.fy * np.abs(y))])
            scale = float(np.nanmin(limits))
        else:
            scale = self._inside_scale(w, h)
        return PinholeModel(
            scale * self.fx, scale * self.fy, hw, hh, width=w, height=h,
            T_frame_from_cam=self.T_frame_from_cam, frame=self.frame,
        )  # fmt: skip

    def _inside_scale(self, w: int, h: int) -> float:
        """Smallest scale whose ``w x h`` centred pinhole image edge projects inside this one."""
        return edge_scale(self, w, h)

    def parameters(self) -> dict[str, Any]:
        """fx, fy, cx, cy, skew, k1..k4, the pose and the image size."""
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "skew": self.skew,
            "distortion": self.distortion_coefficients.tolist(),
            "T_frame_from_cam": self.T_frame_from_cam.tolist(),
            "width": self.width,
            "height": self.height,
        }
