"""The JPL camera model CAHVORE: CAHVOR plus a moving entrance pupil (Gennery, IJCV 68(3), 2006).

CAHVORE describes fish-eye and wide-angle lenses whose entrance pupil slides along the
optical axis ``O`` with the incidence angle: the model is *non-central*. For a point P and
``p = P - C``::

    zeta   = p . O           lambda = p - zeta O           l = |lambda|
    e(t)   = e0 + e1 t^2 + e2 t^4
    delta(t) = (t / sin t - 1) e(t)                       (pupil shift along O, metres)

The incidence angle ``theta`` of the ray through P is the root of::

    F(theta) = zeta sin(theta) - l cos(theta) - (theta - sin(theta)) e(theta) = 0

i.e. P lies on the ray that leaves the pupil ``C + delta(theta) O`` at ``theta`` from ``O``.
It is found by Newton's method from ``atan2(l, zeta)`` (JPL ``cmod_cahvore_3d_to_2d``). The
linearity ``L`` maps the angle to a "perspective tangent" ``chi`` and CAHVOR's radial terms
``R = (r0, r1, r2)`` distort it::

    chi    = tan(L theta) / L  (L > 0)    theta  (L = 0)    sin(L theta) / L  (L < 0)
    mu     = r0 + r1 chi^2 + r2 chi^4
    p'     = (l / chi) O + (1 + mu) lambda
    u      = (p' . H) / (p' . A)          v = (p' . V) / (p' . A)

Model types: 1 perspective (``L = 1``; with ``E = 0`` this is exactly CAHVOR), 2 fish-eye
(``L = 0``, equidistant), 3 general (``L`` given).
:meth:`CAHVORE.unproject` inverts this in closed form up to one scalar Newton solve of the
radial polynomial ``g(chi) = (1 + mu) chi``; its rays start at the moved pupil, so the
origins differ from pixel to pixel.

Domain. A point projects (otherwise: NaN) when the Newton solve converges to a root with
``dF/dtheta > 0`` (the angle map is monotonic there), ``0 <= theta < theta_max`` and
``p' . A > 0``. ``theta_max`` is the smallest of ``pi``, ``pi / (2 |L|)`` (where ``chi``
stops being defined) and the angle of the first turning point of ``g`` (beyond it the
radial polynomial folds back onto pixels it already uses). So "behind the camera" is a
property of the model, not of ``z < 0``: a fish-eye's domain can reach past 90 degrees, as
Gennery's model intends, while a perspective model (``L = 1``) stops at 90 degrees.
A pixel unprojects when its CAHV ray meets ``O``'s side (``rp . O > 0``) and its distorted
tangent lies below ``g`` at the same limit.

mrcal (``LENSMODEL_CAHVORE_linearity=L``; read from ``CAHVORE3,L = general``) implements
the same equations but, as installed here (mrcal 2.2), *normalises p to unit length* before
applying them: its projection is central and equals this model's projection of the point at
1 m from ``C`` in the same direction. Its ``unproject`` returns that unit direction. This
model follows JPL's ``cmod_cahvore`` (the pupil shift scales with the true range); the two
agree exactly at unit range and differ elsewhere by the parallax, about
``hs * delta(theta) * |1 - 1 / range|`` pixels (0.25 px for a 1 mm shift at 2 m with
``hs = 500``). mrcal's ``unproject`` for CAHVORE is a numerical inversion of that projection.

``O`` is stored as a unit vector (labels round it to six digits; the formulas assume
``|O| = 1``). ``A``, ``H``, ``V`` are used as given, as in :class:`~rovertrack.calib.cahv.CAHV`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray, as_vector3
from rovertrack.calib.cahv import (
    CAHV,
    JplLinearPart,
    check_cahv_vectors,
    check_image_size,
    rigid_parts,
)
from rovertrack.errors import CalibrationError

__all__ = ["CAHVORE", "MODEL_TYPES"]

BoolArray = NDArray[np.bool_]

#: CAHVORE model types and their names (the integer stored in labels and files).
MODEL_TYPES: dict[int, str] = {1: "perspective", 2: "fisheye", 3: "general"}

# |L| below this is the fish-eye branch (JPL's and mrcal's EPSILON).
_LIN_EPS = 1e-15
# Angles below this use the small-angle limits (p' = zeta O + (1 + r0) lambda).
_SMALL_ANGLE = 1e-8
# Newton iterations: cap, and the step (radians / tangent units) that ends them; Newton
# converges quadratically, so the error left after such a step is ~1e-18.
_NEWTON_MAX_ITER = 30
_NEWTON_TOL = 1e-9
# O tilted further than this from A is taken as a malformed model (real ones: a few degrees).
_MAX_O_TILT_DEG = 45.0
# linearized(fov="all"): field limit of each half-axis (JPL warp_limit: 90 - 15 degrees).
_MAX_HALF_FIELD = np.deg2rad(75.0)
# linearized(): border sample spacing (px), and relative margin on the fitted focal length.
_BORDER_STEP = 0.5
_LINEARIZE_MARGIN = 1e-6


def _first_turning_chi(c0: float, r1: float, r2: float) -> float:
    """Smallest chi > 0 where g'(chi) = c0 + 3 r1 chi^2 + 5 r2 chi^4 vanishes (inf if none)."""
    # Quadratic in x = chi^2: 5 r2 x^2 + 3 r1 x + c0 = 0.
    roots = np.roots([5.0 * r2, 3.0 * r1, c0]) if r2 != 0.0 else np.roots([3.0 * r1, c0])
    xs = [float(x.real) for x in np.atleast_1d(roots) if abs(x.imag) < 1e-12 and x.real > 0]
    return float(np.sqrt(min(xs))) if xs else float("inf")


def _sincos(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``sin`` and ``cos`` from one ``tan`` of the half angle (several times faster in numpy)."""
    t = np.tan(0.5 * theta)
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    return 2.0 * t * inv, (1.0 - t2) * inv


def _dot(comps: list[FloatArray], vec: FloatArray) -> FloatArray:
    """Dot product of component arrays ``(x, y, z)`` with a constant 3-vector."""
    return comps[0] * vec[0] + comps[1] * vec[1] + comps[2] * vec[2]


@dataclass(frozen=True, eq=False, repr=False)
class CAHVORE(JplLinearPart, CameraModel):
    """JPL CAHVORE camera model (non-central fish-eye / wide-angle).

    Parameters
    ----------
    c : (3,) array_like, metres
        Camera centre in ``frame`` (the entrance pupil for rays along ``O``).
    a : (3,) array_like
        Unit axis of the image plane.
    h, v : (3,) array_like, pixels
        Horizontal and vertical image vectors.
    o : (3,) array_like
        Unit optical axis (distortion and pupil-motion axis); normalised on input.
    r : (3,) array_like
        Radial terms ``(r0, r1, r2)``, unitless.
    e : (3,) array_like, metres
        Entrance-pupil terms ``(e0, e1, e2)``.
    model_type : {1, 2, 3}
        1 perspective, 2 fish-eye, 3 general.
    linearity : float, optional
        ``L``; required for type 3, implied (1.0, 0.0) for types 1 and 2, where a
        contradicting value is an error. The effective value is stored.
    width, height : int
        Image size in pixels.
    frame : str, optional
        Reference frame the vectors are expressed in.

    Examples
    --------
    A 1024 x 1024 equidistant fish-eye looking along z, with a 2 mm pupil term:

    >>> cam = CAHVORE([0, 0, 0], [0, 0, 1], [480, 0, 511.5], [0, 480, 511.5], [0, 0, 1],
    ...               [0, 0, 0], [0.002, 0, 0], model_type=2, width=1024, height=1024)
    >>> cam.project([[0.0, 0.0, 3.0]]).round(6).tolist()
    [[511.5, 511.5]]
    >>> origin, ray = cam.unproject([[991.5, 511.5]])   # 480 px right: 1 rad off axis
    >>> round(float(np.degrees(np.arccos(ray[0, 2]))), 6)
    57.29578
    >>> round(float(origin[0, 2]), 6)   # the pupil moved (1 / sin(1) - 1) * 2 mm along O
    0.000377
    """

    kind: ClassVar[str] = "CAHVORE"
    c: FloatArray
    a: FloatArray
    h: FloatArray
    v: FloatArray
    o: FloatArray
    r: FloatArray
    e: FloatArray
    model_type: int = field(kw_only=True)
    linearity: float | None = field(default=None, kw_only=True)
    width: int = field(kw_only=True)
    height: int = field(kw_only=True)
    frame: str | None = field(default=None, kw_only=True)

    if TYPE_CHECKING:  # the generated __init__ converts array_like input in __post_init__

        def __init__(
            self,
            c: ArrayLike,
            a: ArrayLike,
            h: ArrayLike,
            v: ArrayLike,
            o: ArrayLike,
            r: ArrayLike,
            e: ArrayLike,
            *,
            model_type: int,
            linearity: float | None = None,
            width: int,
            height: int,
            frame: str | None = None,
        ) -> None: ...

    o_unit: FloatArray = field(init=False, repr=False)  # O / |O|, used by the equations
    _chi_max: float = field(init=False, repr=False)  # domain limit on chi
    _theta_max: float = field(init=False, repr=False)  # ... and on theta
    _g_max: float = field(init=False, repr=False)  # ... and on the distorted tangent
    _k: FloatArray = field(init=False, repr=False)  # (3, 3): CAHV ray rp = k0 + u k1 + v k2

    def __post_init__(self) -> None:
        for name in ("c", "a", "h", "v", "o", "r", "e"):
            object.__setattr__(self, name, as_vector3(getattr(self, name), name.upper()))
        w, hh = check_image_size(self.width, self.height)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", hh)
        check_cahv_vectors(self.a, self.h, self.v)
        object.__setattr__(self, "model_type", self._check_type(self.model_type))
        lin = self._check_linearity(self.model_type, self.linearity)
        object.__setattr__(self, "linearity", lin)

        no = float(np.linalg.norm(self.o))
        if not abs(no - 1.0) < 1e-3:
            msg = f"O: expected a unit vector, got |O| = {no:.6g}"
            raise CalibrationError(msg)
        o = self.o / no
        o.setflags(write=False)
        object.__setattr__(self, "o_unit", o)
        cos_tilt = float(np.dot(o, self._a_unit))
        if cos_tilt < np.cos(np.deg2rad(_MAX_O_TILT_DEG)):
            tilt = np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))
            msg = f"O: optical axis {tilt:.1f} deg from A (more than {_MAX_O_TILT_DEG:g} deg)"
            raise CalibrationError(msg)

        r0, r1, r2 = (float(x) for x in self.r)
        if not 1.0 + r0 > 0.0:
            msg = f"R: 1 + r0 must be positive (the radial map reverses), got r0 = {r0!r}"
            raise CalibrationError(msg)

        # Domain: theta < pi, L theta < pi/2 (chi defined), chi before g's turning point.
        theta_cap = np.pi if abs(lin) <= _LIN_EPS else min(np.pi, np.pi / (2.0 * abs(lin)))
        chi_cap = float(self._chi_of_theta(np.array([theta_cap]))[0])
        if lin > _LIN_EPS and theta_cap < np.pi:
            chi_cap = float("inf")  # tan(L theta) -> inf at L theta = pi/2
        chi_max = min(chi_cap, _first_turning_chi(1.0 + r0, r1, r2))
        theta_max = (
            theta_cap if chi_max == chi_cap else float(self._theta_of_chi(np.array([chi_max]))[0])
        )
        g_max = (
            chi_max * (1.0 + r0 + r1 * chi_max**2 + r2 * chi_max**4)
            if np.isfinite(chi_max)
            else float("inf")
        )
        object.__setattr__(self, "_chi_max", chi_max)
        object.__setattr__(self, "_theta_max", theta_max)
        object.__setattr__(self, "_g_max", float(g_max))

        # CAHV ray of pixel (x, y), scaled to rp . A = 1:
        # rp = ((V - y A) x (H - x A)) / (A . (V x H)) = k0 + x k1 + y k2.
        vxh = np.cross(self.v, self.h)
        avh = float(np.dot(self.a, vxh))
        k = np.stack([vxh, -np.cross(self.v, self.a), -np.cross(self.a, self.h)]) / avh
        k.setflags(write=False)
        object.__setattr__(self, "_k", k)

    @staticmethod
    def _check_type(model_type: Any) -> int:
        try:
            mt = int(model_type)
            good = mt == model_type and not isinstance(model_type, bool)
        except (TypeError, ValueError):
            good = False
        if not good or mt not in MODEL_TYPES:
            msg = f"model_type: expected 1, 2 or 3 ({MODEL_TYPES}), got {model_type!r}"
            raise CalibrationError(msg)
        return mt

    @staticmethod
    def _check_linearity(model_type: int, linearity: Any) -> float:
        implied = {1: 1.0, 2: 0.0}.get(model_type)
        if linearity is None:
            if implied is None:
                msg = "linearity: model_type 3 (general) needs a linearity parameter"
                raise CalibrationError(msg)
            return implied
        try:
            lin = float(linearity)
        except (TypeError, ValueError) as err:
            msg = f"linearity: expected a number, got {linearity!r}"
            raise CalibrationError(msg) from err
        if not np.isfinite(lin):
            msg = f"linearity: expected a finite number, got {lin!r}"
            raise CalibrationError(msg)
        if implied is not None and lin != implied:
            msg = (
                f"linearity: model_type {model_type} ({MODEL_TYPES[model_type]}) implies "
                f"linearity {implied:g}, got {lin!r}"
            )
            raise CalibrationError(msg)
        return lin

    # ----------------------------------------------------------- derived values
    @property
    def _lin(self) -> float:
        assert self.linearity is not None  # set in __post_init__
        return self.linearity

    @property
    def max_incidence_angle(self) -> float:
        """Largest angle from ``O`` (radians, exclusive) inside the model's domain."""
        return self._theta_max

    # ------------------------------------------------------- scalar maps (vectorised)
    def _chi_of_theta(self, theta: FloatArray) -> FloatArray:
        lin = self._lin
        if lin > _LIN_EPS:
            return np.tan(lin * theta) / lin
        if lin < -_LIN_EPS:
            return np.sin(lin * theta) / lin
        return theta.copy()

    def _dchi_dtheta(self, theta: FloatArray) -> FloatArray:
        lin = self._lin
        if lin > _LIN_EPS:
            return 1.0 / np.cos(lin * theta) ** 2
        if lin < -_LIN_EPS:
            return np.cos(lin * theta)
        return np.ones_like(theta)

    def _theta_of_chi(self, chi: FloatArray) -> FloatArray:
        lin = self._lin
        if lin > _LIN_EPS:
            return np.arctan(lin * chi) / lin
        if lin < -_LIN_EPS:
            return np.arcsin(np.clip(lin * chi, -1.0, 1.0)) / lin
        return chi.copy()

    def _pupil_shift(self, theta: FloatArray, sin_theta: FloatArray) -> FloatArray:
        """``delta(theta) = (theta / sin(theta) - 1) e(theta)``, metres along ``O``."""
        e0, e1, e2 = self.e
        t2 = theta * theta
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(
                theta < 1e-3, t2 / 6.0 + 7.0 * t2 * t2 / 360.0, theta / sin_theta - 1.0
            )
        return ratio * (e0 + t2 * (e1 + e2 * t2))

    def _solve_theta(self, zeta: FloatArray, lnorm: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Newton on F(theta) = 0 for every point; returns theta and a converged mask."""
        theta = np.arctan2(lnorm, zeta)
        n = theta.shape[0]
        if not np.any(self.e):
            return theta, np.ones(n, dtype=bool)
        e0, e1, e2 = (float(x) for x in self.e)
        ok = np.zeros(n, dtype=bool)
        idx = np.arange(n)
        th, z, ll = theta.copy(), zeta, lnorm
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(_NEWTON_MAX_ITER):
                s, c = _sincos(th)
                t2 = th * th
                ee = e0 + t2 * (e1 + e2 * t2)
                de = th * (2.0 * e1 + 4.0 * e2 * t2)
                ts = th - s
                step = (z * s - ll * c - ts * ee) / (z * c + ll * s - (1.0 - c) * ee - ts * de)
                th = th - step
                done = np.abs(step) <= _NEWTON_TOL
                theta[idx[done]] = th[done]
                ok[idx[done]] = True
                keep = ~done & np.isfinite(step)
                if not keep.any():
                    break
                if not keep.all():
                    idx, th, z, ll = idx[keep], th[keep], z[keep], ll[keep]
        return theta, ok

    def _upsilon(
        self, zeta: FloatArray, lnorm: FloatArray, theta: FloatArray, s: FloatArray, c: FloatArray
    ) -> FloatArray:
        """dF/dtheta at ``theta`` (positive where the angle map is monotonic)."""
        e0, e1, e2 = self.e
        t2 = theta * theta
        ee = e0 + t2 * (e1 + e2 * t2)
        de = theta * (2.0 * e1 + 4.0 * e2 * t2)
        return zeta * c + lnorm * s - (1.0 - c) * ee - (theta - s) * de

    def _solve_chi(self, target: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Newton for g(chi) = (1 + mu(chi)) chi = target on [0, chi_max); converged mask.

        Plain Newton from ``target / (1 + r0)``; the rare points whose step leaves the
        interval where ``g`` increases finish with a bracketed (safeguarded) solve.
        """
        r0, r1, r2 = (float(x) for x in self.r)
        c0 = 1.0 + r0
        chi = target / c0
        n = chi.shape[0]
        if r1 == 0.0 and r2 == 0.0:
            return chi, np.ones(n, dtype=bool)
        ok = np.zeros(n, dtype=bool)
        idx = np.arange(n)
        x, t = chi.copy(), target
        slow = np.zeros(n, dtype=bool)
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(_NEWTON_MAX_ITER):
                x2 = x * x
                step = (x * (c0 + x2 * (r1 + r2 * x2)) - t) / (c0 + x2 * (3.0 * r1 + 5.0 * r2 * x2))
                x = x - step
                done = np.abs(step) <= _NEWTON_TOL
                off = ~((x >= 0.0) & (x < self._chi_max)) & ~done
                chi[idx[done]] = x[done]
                ok[idx[done]] = True
                slow[idx[off]] = True
                keep = ~(done | off)
                if not keep.any():
                    break
                if not keep.all():
                    idx, x, t = idx[keep], x[keep], t[keep]
        if slow.any():
            chi_s, ok_s = self._solve_chi_bracketed(target[slow])
            chi[slow], ok[slow] = chi_s, ok_s
        return chi, ok

    def _solve_chi_bracketed(self, target: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Newton kept inside a bracket of the root, bisecting where it would leave it."""
        r0, r1, r2 = (float(x) for x in self.r)
        c0 = 1.0 + r0
        n = target.shape[0]
        x = target / c0
        lo = np.zeros(n)
        hi = np.full(n, self._chi_max)
        ok = np.zeros(n, dtype=bool)
        for _ in range(4 * _NEWTON_MAX_ITER):
            x2 = x * x
            g = x * (c0 + x2 * (r1 + r2 * x2)) - target
            dg = c0 + x2 * (3.0 * r1 + 5.0 * r2 * x2)
            above = g > 0  # g increases on [0, chi_max): the root is below x
            hi = np.where(above, np.minimum(hi, x), hi)
            lo = np.where(above, lo, np.maximum(lo, x))
            with np.errstate(divide="ignore", invalid="ignore"):
                step = g / dg
            xn = x - step
            done = (np.abs(step) <= _NEWTON_TOL) & (dg > 0)
            bad = ~((xn >= lo) & (xn <= hi) & (dg > 0)) & ~done
            mid = np.where(np.isfinite(hi), 0.5 * (lo + hi), 2.0 * x + 1.0)
            x = np.where(ok, x, np.where(bad, mid, xn))
            ok |= done
            if ok.all():
                break
        return x, ok

    # ----------------------------------------------------------- CameraModel API
    def _forward(self, p: FloatArray, *, jacobian: bool) -> tuple[FloatArray, FloatArray | None]:
        # Component arrays (x, y, z rows) keep every step a fast elementwise operation.
        d = [p[:, i] - self.c[i] for i in range(3)]
        o = self.o_unit
        zeta = _dot(d, o)
        lam = [d[i] - zeta * o[i] for i in range(3)]
        lnorm = np.sqrt(lam[0] * lam[0] + lam[1] * lam[1] + lam[2] * lam[2])
        theta, ok = self._solve_theta(zeta, lnorm)
        sin_t, cos_t = _sincos(theta)
        ups = self._upsilon(zeta, lnorm, theta, sin_t, cos_t)
        chi = self._chi_of_theta(theta)
        small = theta < _SMALL_ANGLE
        r0, r1, r2 = self.r
        chi2 = chi * chi
        one_mu = 1.0 + r0 + chi2 * (r1 + r2 * chi2)
        with np.errstate(divide="ignore", invalid="ignore"):
            zetap = np.where(small, zeta, lnorm / np.where(small, 1.0, chi))
        # p' = zetap O + (1 + mu) lambda, dotted with A, H, V without forming it.
        oa, oh, ov = float(o @ self.a), float(o @ self.h), float(o @ self.v)
        alpha = zetap * oa + one_mu * (_dot(d, self.a) - zeta * oa)
        beta = zetap * oh + one_mu * (_dot(d, self.h) - zeta * oh)
        gamma = zetap * ov + one_mu * (_dot(d, self.v) - zeta * ov)
        with np.errstate(invalid="ignore"):
            valid = ok & (theta >= 0.0) & (theta < self._theta_max) & (ups > 0.0) & (alpha > 0.0)
        n = p.shape[0]
        uv = np.empty((n, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            uv[:, 0] = beta / alpha
            uv[:, 1] = gamma / alpha
        uv[~valid] = np.nan
        if not jacobian:
            return uv, None

        with np.errstate(divide="ignore", invalid="ignore"):
            # d theta / dp from F(theta, zeta, lnorm) = 0; then chi, zetap = lnorm / chi and mu.
            lam_hat = [lam[i] / lnorm for i in range(3)]
            dtheta = [(cos_t * lam_hat[i] - sin_t * o[i]) / ups for i in range(3)]
            psi = self._dchi_dtheta(theta)
            kz = zetap / chi * psi
            inv_chi = 1.0 / chi
            dzetap = [
                np.where(small, o[i], lam_hat[i] * inv_chi - kz * dtheta[i]) for i in range(3)
            ]
            kmu = (2.0 * r1 * chi + 4.0 * r2 * chi * chi2) * psi
            dmu = [np.where(small, 0.0, kmu * dtheta[i]) for i in range(3)]
            inv_alpha = 1.0 / alpha
        # dp'/dp = O dzetap^T + lambda dmu^T + (1 + mu) (I - O O^T), one pixel row at a time.
        jac = np.empty((n, 2, 3))
        for row, (vec, comp) in enumerate(((self.h, uv[:, 0]), (self.v, uv[:, 1]))):
            ru = [(vec[i] - comp * self.a[i]) * inv_alpha for i in range(3)]
            ro = _dot(ru, o)
            rl = ru[0] * lam[0] + ru[1] * lam[1] + ru[2] * lam[2]
            for i in range(3):
                jac[:, row, i] = ro * dzetap[i] + rl * dmu[i] + one_mu * (ru[i] - ro * o[i])
        jac[~valid] = np.nan
        return uv, jac

    def _project(self, p: FloatArray) -> FloatArray:
        return self._forward(p, jacobian=False)[0]

    def _project_jacobian(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        uv, jac = self._forward(p, jacobian=True)
        assert jac is not None
        return uv, jac

    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        k0, k1, k2 = self._k
        o = self.o_unit
        x, y = q[:, 0], q[:, 1]
        rp = [k0[i] + x * k1[i] + y * k2[i] for i in range(3)]
        zetap = _dot(rp, o)
        lamp = [rp[i] - zetap * o[i] for i in range(3)]
        lp = np.sqrt(lamp[0] * lamp[0] + lamp[1] * lamp[1] + lamp[2] * lamp[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            chip = lp / zetap
            valid = (zetap > 0.0) & (chip < self._g_max)
        n = q.shape[0]
        theta = np.full(n, np.nan)
        if valid.any():
            chi, ok = self._solve_chi(chip[valid])
            th = self._theta_of_chi(chi)
            th[~ok] = np.nan
            theta[valid] = th
        valid &= np.isfinite(theta)
        sin_t, cos_t = _sincos(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(lp > 0.0, sin_t / lp, 0.0)
        shift = self._pupil_shift(theta, sin_t)
        dirs = np.empty((n, 3))
        origins = np.empty((n, 3))
        for i in range(3):
            dirs[:, i] = k * lamp[i] + cos_t * o[i]
            origins[:, i] = self.c[i] + shift * o[i]
        dirs[~valid] = np.nan
        origins[~valid] = np.nan
        return origins, dirs

    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> CAHVORE:
        """The same camera in another frame: A, H, V, O rotate, C moves, R and E stay."""
        R, t = rigid_parts(T_new_from_old)
        return CAHVORE(
            R @ self.c + t,
            R @ self.a,
            R @ self.h,
            R @ self.v,
            R @ self.o,
            self.r.copy(),
            self.e.copy(),
            model_type=self.model_type,
            linearity=self.linearity,
            width=self.width,
            height=self.height,
            frame=frame,
        )

    def linearized(
        self,
        *,
        width: int | None = None,
        height: int | None = None,
        fov: Literal["inside", "all"] = "inside",
    ) -> CAHV:
        """A central, distortion-free CAHV model of this camera (JPL's ``warp_to_cahv`` idea).

        The result's centre is ``C``, which is also the entrance pupil of the ray along
        ``O`` (``delta(0) = 0``); rays of other angles start up to ``delta(theta)`` away, a
        parallax that vanishes with range (JPL likewise drops ``E`` for directions). Its
        axis is this model's ``A`` (normalised), as in ``cmod_cahvore_warp_model``, so the
        image plane is kept (``O`` is only a few degrees off). Its ``H`` and ``V`` are the
        original image axes made perpendicular to ``A`` and, symmetrically, to each other;
        its principal point is the image centre ``((w - 1) / 2, (h - 1) / 2)``. The focal
        lengths keep the original ``vs / hs`` and are scaled so that

        * ``fov="inside"``: every pixel of the linear image sees a direction that the
          original image sees (no invalid pixels; part of the original field is cut off);
          this needs the original image to see along ``A``;
        * ``fov="all"``: the original image's border lands inside the linear image, each
          half-axis clamped to 75 degrees from ``A`` (a perspective image cannot reach 90).

        The border of the original image (sampled every half pixel; where it leaves the
        model's domain, the domain's edge found by bisection) fixes the scale, with a
        relative margin of 1e-6.

        Parameters
        ----------
        width, height : int, optional
            Size of the linear image (default: this model's).
        fov : {"inside", "all"}

        Returns
        -------
        CAHV

        Raises
        ------
        CalibrationError
            If ``fov`` is unknown, the size is bad, or (``"inside"``) the original image
            does not see along ``A``.
        """
        if fov not in ("inside", "all"):
            msg = f"fov: expected 'inside' or 'all', got {fov!r}"
            raise CalibrationError(msg)
        w = self.width if width is None else width
        hh = self.height if height is None else height
        w, hh = check_image_size(w, hh)

        # Orthonormal linear frame: z = A, x and y symmetric about the original H', V'.
        z = self._a_unit
        hp = self.h - np.dot(self.h, z) * z
        vp = self.v - np.dot(self.v, z) * z
        hp /= np.linalg.norm(hp)
        vp /= np.linalg.norm(vp)
        b1 = hp + vp
        b2 = hp - vp
        b1 /= np.linalg.norm(b1)
        b2 /= np.linalg.norm(b2)
        x = (b1 + b2) / np.sqrt(2.0)
        y = (b1 - b2) / np.sqrt(2.0)

        _, dirs = self.unproject(self._border_pixels())
        xc, yc, zc = dirs @ x, dirs @ y, dirs @ z
        aspect = self.vs / self.hs  # fy / fx
        ax, ay = w / 2.0, hh / (2.0 * aspect)  # rectangle half-sides times 1/fx
        if fov == "inside":
            far = self.project(self.c + 1e6 * z)
            inside_img = (
                np.all(np.isfinite(far))
                and -0.5 < far[0] < self.width - 0.5
                and -0.5 < far[1] < self.height - 0.5
            )
            front = zc > 0
            if not inside_img or not front.any():
                msg = (
                    "linearized(fov='inside'): the image does not see along A (its "
                    "principal point is outside the image); use fov='all'"
                )
                raise CalibrationError(msg)
            s = np.maximum(np.abs(xc[front] / zc[front]) / ax, np.abs(yc[front] / zc[front]) / ay)
            fx = (1.0 + _LINEARIZE_MARGIN) / float(np.min(s))  # a hair narrower
        else:
            tx = np.tan(np.clip(np.arctan2(xc, zc), -_MAX_HALF_FIELD, _MAX_HALF_FIELD))
            ty = np.tan(np.clip(np.arctan2(yc, zc), -_MAX_HALF_FIELD, _MAX_HALF_FIELD))
            s = np.maximum(np.abs(tx) / ax, np.abs(ty) / ay)
            fx = (1.0 - _LINEARIZE_MARGIN) / float(np.max(s))  # a hair wider
        fy = fx * aspect
        cu, cv = (w - 1) / 2.0, (hh - 1) / 2.0
        return CAHV(
            self.c.copy(),
            z,
            fx * x + cu * z,
            fy * y + cv * z,
            width=w,
            height=hh,
            frame=self.frame,
        )

    def _border_pixels(self) -> FloatArray:
        """Outer edge of the image, every half pixel; invalid samples pulled to the domain."""
        umax, vmax = self.width - 0.5, self.height - 0.5
        us = np.linspace(-0.5, umax, int(np.ceil(self.width / _BORDER_STEP)) + 1)
        vs = np.linspace(-0.5, vmax, int(np.ceil(self.height / _BORDER_STEP)) + 1)
        border = np.concatenate(
            [
                np.stack([us, np.full_like(us, -0.5)], axis=1),
                np.stack([us, np.full_like(us, vmax)], axis=1),
                np.stack([np.full_like(vs, -0.5), vs], axis=1),
                np.stack([np.full_like(vs, umax), vs], axis=1),
            ]
        )
        _, d = self._unproject(border)
        bad = ~np.isfinite(d[:, 0])
        if bad.any():
            # Bisect from the principal point (always in the domain) to the edge.
            anchor = np.array([self.hc, self.vc])
            target = border[bad]
            lo = np.zeros(target.shape[0])
            hi = np.ones(target.shape[0])
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                _, dm = self._unproject(anchor + mid[:, None] * (target - anchor))
                good = np.isfinite(dm[:, 0])
                lo = np.where(good, mid, lo)
                hi = np.where(good, hi, mid)
            border[bad] = anchor + lo[:, None] * (target - anchor)
        return border

    def parameters(self) -> dict[str, Any]:
        """C, A, H, V, O, R, E as lists, model type, linearity and hs, hc, vs, vc."""
        return {
            "C": self.c.tolist(),
            "A": self.a.tolist(),
            "H": self.h.tolist(),
            "V": self.v.tolist(),
            "O": self.o.tolist(),
            "R": self.r.tolist(),
            "E": self.e.tolist(),
            "model_type": self.model_type,
            "linearity": self.linearity,
            "hs": self.hs,
            "hc": self.hc,
            "vs": self.vs,
            "vc": self.vc,
        }
