"""The OpenCV pinhole camera model with its distortion (``cv2.projectPoints``).

For a point in the camera frame ``(X, Y, Z)`` (x right, y down, z forward), ``x = X / Z``,
``y = Y / Z``, ``r2 = x^2 + y^2`` and the coefficients in OpenCV's order
``(k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tau_x, tau_y)``::

    g   = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x'' = x g + 2 p1 x y + p2 (r2 + 2 x^2) + s1 r2 + s2 r2^2
    y'' = y g + p1 (r2 + 2 y^2) + 2 p2 x y + s3 r2 + s4 r2^2
    (x''', y''') = tilt(tau_x, tau_y) applied to (x'', y'')     (a homography)
    u = fx x''' + skew y''' + cx        v = fy y''' + cy

OpenCV's ``projectPoints`` ignores ``skew`` (it reads only fx, fy, cx, cy from the camera
matrix); here it is honoured, so the two agree for ``skew = 0``.

Domain. The polynomial folds back at large radii, where a pixel would have two rays. A point
projects only where the map is locally invertible (its Jacobian determinant is positive), the
radial factor ``g`` is positive and, for a tilted sensor, the homography keeps it in front.
The first radius where this fails is found once per model (:attr:`PinholeModel.radius_limit`);
points beyond it, and pixels whose ray would be beyond it, are NaN.

Pixels follow OpenCV and rovertrack alike: ``(0, 0)`` is the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.polynomial import polynomial as npoly
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.cahv import CAHV, check_image_size, rigid_parts
from rovertrack.calib.image_edge import edge_pixels, edge_scale
from rovertrack.errors import CalibrationError, ShapeError
from rovertrack.geometry.se3 import check_T

__all__ = ["DISTORTION_COUNTS", "PinholeModel"]

BoolArray = NDArray[np.bool_]

#: Numbers of distortion coefficients OpenCV accepts.
DISTORTION_COUNTS = (0, 4, 5, 8, 12, 14)

# Normalised radius (tan of the off-axis angle, 89.94 deg) where the search for a fold of a
# non-radial distortion stops; such a model gives NaN beyond it.
_RADIUS_CAP = 1e3
# Directions and radii sampled (once per model) to find where a non-radial map folds.
_N_DIRECTIONS = 256
_N_RADII = 1500
# Newton's method on the distortion: stop below _NEWTON_STOP, accept below _NEWTON_TOL
# (normalised image coordinates, relative to 1 + |target|).
_NEWTON_STOP = 1e-15
_NEWTON_TOL = 1e-12
_NEWTON_ITERS = 60
_BACKTRACKS = 40


def _finite_float(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError) as err:
        msg = f"{name}: expected a finite number, got {value!r}"
        raise CalibrationError(msg) from err
    if not np.isfinite(out):
        msg = f"{name}: expected a finite number, got {value!r}"
        raise CalibrationError(msg)
    return out


def _check_pose(T: ArrayLike) -> FloatArray:
    """A read-only copy of a rigid 4x4 pose, or :class:`CalibrationError` saying what is wrong."""
    try:
        with np.errstate(all="ignore"):
            arr = np.array(check_T(T, "T_frame_from_cam"), dtype=np.float64)
    except ShapeError as err:
        raise CalibrationError(str(err)) from err
    arr.setflags(write=False)
    return arr


def _tilt_matrix(tau_x: float, tau_y: float) -> FloatArray:
    """OpenCV's sensor tilt homography (a rotation, then a projection back onto z = 1)."""
    cx, sx, cy, sy = np.cos(tau_x), np.sin(tau_x), np.cos(tau_y), np.sin(tau_y)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, sx], [0.0, -sx, cx]])
    rot_y = np.array([[cy, 0.0, -sy], [0.0, 1.0, 0.0], [sy, 0.0, cy]])
    rot = rot_y @ rot_x
    proj_z = np.array([[rot[2, 2], 0.0, -rot[0, 2]], [0.0, rot[2, 2], -rot[1, 2]], [0.0, 0.0, 1.0]])
    return proj_z @ rot


def _distort(
    x: FloatArray, y: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Distort normalised coordinates; return ``x'', y''`` and the (N, 2, 2) Jacobian."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
    s = x * x + y * y
    num = 1.0 + s * (k1 + s * (k2 + s * k3))
    den = 1.0 + s * (k4 + s * (k5 + s * k6))
    g = num / den
    xy = x * y
    xd = x * g + 2.0 * p1 * xy + p2 * (s + 2.0 * x * x) + s * (s1 + s2 * s)
    yd = y * g + p1 * (s + 2.0 * y * y) + 2.0 * p2 * xy + s * (s3 + s4 * s)
    dnum = k1 + s * (2.0 * k2 + 3.0 * k3 * s)
    dden = k4 + s * (2.0 * k5 + 3.0 * k6 * s)
    gs = (dnum * den - num * dden) / (den * den)  # dg / d(r2)
    ax = s1 + 2.0 * s2 * s
    ay = s3 + 2.0 * s4 * s
    cross = 2.0 * xy * gs + 2.0 * p1 * x + 2.0 * p2 * y
    jac = np.empty((x.shape[0], 2, 2))
    jac[:, 0, 0] = g + 2.0 * x * x * gs + 2.0 * p1 * y + 6.0 * p2 * x + 2.0 * x * ax
    jac[:, 0, 1] = cross + 2.0 * y * ax
    jac[:, 1, 0] = cross + 2.0 * x * ay
    jac[:, 1, 1] = g + 2.0 * y * y * gs + 6.0 * p1 * y + 2.0 * p2 * x + 2.0 * y * ay
    return xd, yd, jac


def _first_positive_root(coeffs: FloatArray) -> float:
    """Smallest positive real root of a polynomial (ascending coefficients), or inf."""
    c = npoly.polytrim(coeffs, tol=0.0)
    if c.size < 2:
        return float("inf")
    roots = npoly.polyroots(c)
    real = roots.real[(np.abs(roots.imag) <= 1e-9 * np.abs(roots)) & (roots.real > 0.0)]
    return float(real.min()) if real.size else float("inf")


def _radial_limit(d: FloatArray) -> float:
    """First radius where ``g`` or ``d(r g)/dr`` stops being positive (radial terms only)."""
    num = np.array([1.0, d[0], d[1], d[4]])
    den = np.array([1.0, d[5], d[6], d[7]])
    s = np.array([0.0, 1.0])

    # r g(r) with g = N(s)/D(s), s = r^2: d(r g)/dr = [(N + 2 s N') D - 2 s N D'] / D^2.
    # Ascending coefficients: products are convolutions (npoly's own functions are typed too
    # loosely for the type checker).
    def add(a: FloatArray, b: FloatArray) -> FloatArray:
        out = np.zeros(max(a.size, b.size))
        out[: a.size] += a
        out[: b.size] += b
        return out

    def der(a: FloatArray) -> FloatArray:
        return np.asarray(a[1:] * np.arange(1, a.size), dtype=np.float64)

    mul = np.convolve
    dfdr = add(mul(add(num, 2.0 * mul(s, der(num))), den), -2.0 * mul(mul(s, num), der(den)))
    s_lim = min(_first_positive_root(c) for c in (num, den, dfdr))
    return float(np.sqrt(s_lim))


def _fold_limit(d: FloatArray, r_max: float) -> float:
    """First radius (over all directions) below ``r_max`` where the 2D map's det J <= 0."""
    theta = np.linspace(0.0, 2.0 * np.pi, _N_DIRECTIONS, endpoint=False)
    radii = np.geomspace(1e-6 * r_max, r_max, _N_RADII)
    cos_t, sin_t = np.cos(theta), np.sin(theta)

    def bad(r: FloatArray, c: FloatArray, s: FloatArray) -> BoolArray:
        _, _, jac = _distort(r * c, r * s, d)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        result: BoolArray = ~(det > 0.0)
        return result

    rr = np.broadcast_to(radii[None, :], (theta.size, radii.size)).ravel()
    cc = np.repeat(cos_t, radii.size)
    ss = np.repeat(sin_t, radii.size)
    with np.errstate(all="ignore"):
        flags = bad(rr, cc, ss).reshape(theta.size, radii.size)
    hit = flags.any(axis=1)
    if not hit.any():
        return float("inf")
    first = np.argmax(flags[hit], axis=1)
    hi = radii[first]
    lo = np.where(first > 0, radii[np.maximum(first - 1, 0)], 0.0)
    c, s = cos_t[hit], sin_t[hit]
    with np.errstate(all="ignore"):
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            b = bad(mid, c, s)
            hi = np.where(b, mid, hi)
            lo = np.where(b, lo, mid)
    return float(lo.min())


@dataclass(frozen=True, eq=False, repr=False, init=False)
class PinholeModel(CameraModel):
    """OpenCV pinhole camera with rational radial, tangential, thin-prism and tilt distortion.

    Parameters
    ----------
    fx, fy : float, pixels
        Focal lengths (positive).
    cx, cy : float, pixels
        Principal point.
    skew : float, pixels
        ``K[0, 1]``; OpenCV's own functions ignore it.
    distortion : sequence of 0, 4, 5, 8, 12 or 14 floats
        ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``, as OpenCV.
        Stored padded with zeros to 14 (read-only); :attr:`n_distortion` keeps the count given.
    width, height : int
        Image size in pixels.
    T_frame_from_cam : (4, 4) array_like
        Pose of the camera (x right, y down, z forward) in ``frame``; identity by default.
    frame : str, optional
        Reference frame the points are expressed in.

    Examples
    --------
    >>> cam = PinholeModel(500.0, 500.0, 319.5, 239.5, distortion=(-0.3, 0.1, 0.0, 0.0),
    ...                    width=640, height=480)
    >>> cam.project([[0.0, 0.0, 2.0], [0.2, 0.0, 1.0]]).round(6).tolist()
    [[319.5, 239.5], [418.316, 239.5]]
    >>> _, d = cam.unproject([[418.316, 239.5]])
    >>> (d[0] / d[0, 2]).round(9).tolist()
    [0.2, 0.0, 1.0]
    """

    kind: ClassVar[str] = "PINHOLE"
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float
    distortion: FloatArray
    n_distortion: int = field(init=False)
    width: int
    height: int
    T_frame_from_cam: FloatArray
    frame: str | None

    # Written out (init=False) so that the inputs are typed as what they accept.
    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        *,
        skew: float = 0.0,
        distortion: ArrayLike = (),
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
            msg = f"distortion: expected a sequence of numbers, got {distortion!r}"
            raise CalibrationError(msg) from err
        if dist.size not in DISTORTION_COUNTS:
            msg = f"distortion: expected 0, 4, 5, 8, 12 or 14 coefficients, got {dist.size}"
            raise CalibrationError(msg)
        if not np.all(np.isfinite(dist)):
            msg = f"distortion: expected finite numbers, got {dist.tolist()}"
            raise CalibrationError(msg)
        if dist.size == 14 and not np.all(np.abs(dist[12:]) < np.pi / 2):
            msg = f"distortion: tilt angles tau_x, tau_y must be within +-pi/2, got {dist[12:]}"
            raise CalibrationError(msg)
        padded = np.zeros(14)
        padded[: dist.size] = dist
        padded.setflags(write=False)
        object.__setattr__(self, "distortion", padded)
        object.__setattr__(self, "n_distortion", int(dist.size))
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
        """The ``n_distortion`` coefficients as given (OpenCV's ``distCoeffs``), a new array."""
        return self.distortion[: self.n_distortion].copy()

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.distortion != 0.0))

    @property
    def has_tilt(self) -> bool:
        """True when the sensor tilt ``tau_x`` or ``tau_y`` is non-zero."""
        return bool(np.any(self.distortion[12:] != 0.0))

    @cached_property
    def radius_limit(self) -> float:
        """Normalised radius ``sqrt(x^2 + y^2)`` (undistorted) where the domain ends.

        The first radius, over all directions, where the radial factor or the Jacobian
        determinant of the distortion stops being positive; ``inf`` when the map never folds.
        A non-radial map (tangential or thin-prism terms) that does not fold below 1000
        (89.94 degrees off axis) is limited there.
        """
        d = self.distortion
        r_rad = _radial_limit(d)
        if not np.any(d[[2, 3, 8, 9, 10, 11]] != 0.0):
            return r_rad
        r_max = min(r_rad, _RADIUS_CAP)
        return min(_fold_limit(d, r_max), r_max)

    @cached_property
    def _tilt(self) -> tuple[FloatArray, FloatArray]:
        m = _tilt_matrix(float(self.distortion[12]), float(self.distortion[13]))
        return m, np.asarray(np.linalg.inv(m), dtype=np.float64)

    def intrinsics(self) -> tuple[FloatArray, FloatArray]:
        """Return ``(K, T_frame_from_cam)`` as new arrays, like :meth:`CAHV.intrinsics`."""
        return self.K, np.array(self.T_frame_from_cam, dtype=np.float64)

    def to_cahv(self) -> CAHV:
        """The CAHV model of this camera (same pose and frame); only without distortion.

        Raises
        ------
        CalibrationError
            If any distortion coefficient is non-zero (use :meth:`linearized` first).
        """
        if self.has_distortion:
            msg = "to_cahv: the model has distortion; CAHV is linear (use linearized() first)"
            raise CalibrationError(msg)
        return CAHV.from_intrinsics(
            self.K, self.T_frame_from_cam, width=self.width, height=self.height, frame=self.frame
        )

    @classmethod
    def from_cahv(cls, cahv: CAHV) -> PinholeModel:
        """The distortion-free pinhole camera of a CAHV model (same pose, frame and size)."""
        K, T = cahv.intrinsics()
        return cls(
            float(K[0, 0]),
            float(K[1, 1]),
            float(K[0, 2]),
            float(K[1, 2]),
            skew=float(K[0, 1]),
            width=cahv.width,
            height=cahv.height,
            T_frame_from_cam=T,
            frame=cahv.frame,
        )

    # ------------------------------------------------------------ the mapping
    def _project_cam(self, pc: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Camera-frame points (N, 3) -> pixels (N, 2) and d(u, v)/d(X, Y, Z) (N, 2, 3)."""
        X, Y, Z = pc[:, 0], pc[:, 1], pc[:, 2]
        n = pc.shape[0]
        with np.errstate(all="ignore"):
            x, y = X / Z, Y / Z
            ok = (Z > 0.0) & (x * x + y * y < self.radius_limit**2)
            jn = np.zeros((n, 2, 3))
            jn[:, 0, 0] = jn[:, 1, 1] = 1.0 / Z
            jn[:, 0, 2] = -x / Z
            jn[:, 1, 2] = -y / Z
            xd, yd, jd = _distort(x, y, self.distortion)
            jac = jd @ jn
            if self.has_tilt:
                m = self._tilt[0]
                w = m[2, 0] * xd + m[2, 1] * yd + m[2, 2]
                xt = (m[0, 0] * xd + m[0, 1] * yd + m[0, 2]) / w
                yt = (m[1, 0] * xd + m[1, 1] * yd + m[1, 2]) / w
                ok &= w > 0.0
                jt = np.empty((n, 2, 2))
                jt[:, 0, :] = (m[0, :2][None, :] - xt[:, None] * m[2, :2][None, :]) / w[:, None]
                jt[:, 1, :] = (m[1, :2][None, :] - yt[:, None] * m[2, :2][None, :]) / w[:, None]
                jac = jt @ jac
                xd, yd = xt, yt
            uv = np.stack([self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy], axis=1)
            kl = np.array([[self.fx, self.skew], [0.0, self.fy]])
            jac = kl @ jac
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

    def _undistort(self, xt: FloatArray, yt: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Invert the distortion by damped Newton steps; NaN where it does not converge."""
        if self.has_tilt:
            mi = self._tilt[1]
            with np.errstate(all="ignore"):
                w = mi[2, 0] * xt + mi[2, 1] * yt + mi[2, 2]
                tx = (mi[0, 0] * xt + mi[0, 1] * yt + mi[0, 2]) / w
                ty = (mi[1, 0] * xt + mi[1, 1] * yt + mi[1, 2]) / w
            tx[~(w > 0.0)] = np.nan
        else:
            tx, ty = xt, yt
        if not self.has_distortion:
            return tx.copy(), ty.copy()
        d = self.distortion
        r_lim = self.radius_limit
        scale = 1.0 + np.hypot(tx, ty)
        with np.errstate(all="ignore"):
            # Start at the target itself, pulled inside the domain.
            r0 = np.hypot(tx, ty)
            shrink = np.where(r0 > 0.9 * r_lim, 0.9 * r_lim / r0, 1.0)
            x, y = tx * shrink, ty * shrink
            fx_, fy_, jac = _distort(x, y, d)
            res = np.hypot(fx_ - tx, fy_ - ty)
        active = np.flatnonzero(np.isfinite(res) & (res > _NEWTON_STOP * scale))
        for _ in range(_NEWTON_ITERS):
            if active.size == 0:
                break
            with np.errstate(all="ignore"):
                j = jac[active]
                det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
                ex, ey = fx_[active] - tx[active], fy_[active] - ty[active]
                sx = -(j[:, 1, 1] * ex - j[:, 0, 1] * ey) / det
                sy = -(-j[:, 1, 0] * ex + j[:, 0, 0] * ey) / det
            t = np.ones(active.size)
            todo = np.isfinite(sx) & np.isfinite(sy)
            for _ in range(_BACKTRACKS):
                idx = np.flatnonzero(todo)
                if idx.size == 0:
                    break
                a = active[idx]
                cx_ = x[a] + t[idx] * sx[idx]
                cy_ = y[a] + t[idx] * sy[idx]
                with np.errstate(all="ignore"):
                    nx, ny, nj = _distort(cx_, cy_, d)
                    nres = np.hypot(nx - tx[a], ny - ty[a])
                    good = (np.hypot(cx_, cy_) < r_lim) & (nres < res[a])
                g = np.flatnonzero(good)
                ag = a[g]
                x[ag], y[ag], fx_[ag], fy_[ag], jac[ag], res[ag] = (
                    cx_[g],
                    cy_[g],
                    nx[g],
                    ny[g],
                    nj[g],
                    nres[g],
                )
                todo[idx[g]] = False
                t[idx[~good]] *= 0.5
            # Points without a decreasing step have stalled: keep them as they are.
            moved = ~todo & np.isfinite(sx) & np.isfinite(sy)
            active = active[moved & (res[active] > _NEWTON_STOP * scale[active])]
        with np.errstate(invalid="ignore"):
            bad = ~(res <= _NEWTON_TOL * scale)
        x[bad] = np.nan
        y[bad] = np.nan
        return x, y

    def _unproject_cam(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pixels (N, 2) -> undistorted normalised coordinates ``x, y`` (NaN outside)."""
        yt = (q[:, 1] - self.cy) / self.fy
        xt = (q[:, 0] - self.cx - self.skew * yt) / self.fx
        return self._undistort(xt, yt)

    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        x, y = self._unproject_cam(q)
        d = np.stack([x, y, np.ones_like(x)], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        T = self.T_frame_from_cam
        origins = np.broadcast_to(T[:3, 3], d.shape).copy()
        return origins, d @ T[:3, :3].T

    # ------------------------------------------------------------ derived models
    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> PinholeModel:
        """The same camera expressed in another frame: the pose becomes ``T_new_from_old @ T``."""
        R, t = rigid_parts(T_new_from_old)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        T_new = T @ self.T_frame_from_cam
        return self._replace(T_frame_from_cam=T_new, frame=frame)

    def _replace(self, **changes: Any) -> PinholeModel:
        kwargs: dict[str, Any] = {
            "skew": self.skew,
            "distortion": self.distortion_coefficients,
            "width": self.width,
            "height": self.height,
            "T_frame_from_cam": self.T_frame_from_cam,
            "frame": self.frame,
        }
        kwargs.update(changes)
        return PinholeModel(self.fx, self.fy, self.cx, self.cy, **kwargs)

    def linearized(
        self,
        *,
        width: int | None = None,
        height: int | None = None,
        fov: Literal["inside", "all"] = "inside",
    ) -> PinholeModel:
        """A distortion-free pinhole model of the same camera (same pose), for rectification.

        The principal point is the centre of the new image, ``((w - 1) / 2, (h - 1) / 2)``,
        and ``fx``, ``fy`` are this model's scaled by one factor (keeping the aspect ratio), as
        ``cv2.getOptimalNewCameraMatrix(..., centerPrincipalPoint=True)`` does:

        * ``fov="inside"`` (alpha = 0): the smallest scale at which every pixel centre of the
          new image sees a point inside this image (no invalid pixels);
        * ``fov="all"`` (alpha = 1): the largest scale at which every pixel centre of this
          image lands inside the new one.

        The image boundary is sampled at every pixel and the limits solved to 1e-9 px.

        Raises
        ------
        CalibrationError
            If ``fov`` is unknown, or the optical axis or the image edge is outside the domain.
        """
        w = self.width if width is None else width
        h = self.height if height is None else height
        w, h = check_image_size(w, h)
        if fov not in ("inside", "all"):
            msg = f"fov: expected 'inside' or 'all', got {fov!r}"
            raise CalibrationError(msg)
        hw, hh = (w - 1) / 2.0, (h - 1) / 2.0
        unchanged = (w, h, self.cx, self.cy) == (self.width, self.height, hw, hh)
        if unchanged and not self.has_distortion and not self.skew:
            return self
        if fov == "all":
            x, y = self._unproject_cam(edge_pixels(self.width, self.height))
            if not np.any(np.isfinite(x)):
                msg = "linearized: no pixel of the image edge is inside the model's domain"
                raise CalibrationError(msg)
            with np.errstate(divide="ignore", invalid="ignore"):
                limits = np.concatenate([hw / (self.fx * np.abs(x)), hh / (self.fy * np.abs(y))])
            scale = float(np.nanmin(limits))
        else:
            scale = self._inside_scale(w, h)
        K = np.array([[scale * self.fx, 0.0, hw], [0.0, scale * self.fy, hh], [0.0, 0.0, 1.0]])
        return PinholeModel(
            float(K[0, 0]),
            float(K[1, 1]),
            hw,
            hh,
            width=w,
            height=h,
            T_frame_from_cam=self.T_frame_from_cam,
            frame=self.frame,
        )

    def _inside_scale(self, w: int, h: int) -> float:
        """Smallest scale whose ``w x h`` centred image edge projects inside this image."""
        return edge_scale(self, w, h)

    def parameters(self) -> dict[str, Any]:
        """fx, fy, cx, cy, skew, the distortion as given, the pose and the image size."""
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
