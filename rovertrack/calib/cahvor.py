"""The JPL camera model CAHVOR: CAHV plus radial distortion about an optical axis (Gennery).

For a point P, ``p = P - C`` and the unit distortion axis ``O``::

    zeta   = p . O                  lambda = p - zeta O        tau = (lambda . lambda) / zeta^2
    mu     = r0 + r1 tau + r2 tau^2                            p'  = p + mu lambda
    u      = (p' . H) / (p' . A)    v = (p' . V) / (p' . A)

``r = sqrt(tau)`` is the tangent of the angle between the ray and ``O``; the distortion moves
the ray, in its plane through ``O``, to the tangent ``f(r) = (1 + mu) r``. Beyond the first
turning point of ``f`` (its first positive zero of ``f'``) the model folds back onto rays it
already uses, so points there are outside the model's domain and project to NaN. The inverse
(:meth:`CAHVOR.unproject`) solves ``f(r) = r'`` by safeguarded Newton iterations, as JPL's
``cmod_cahvor`` does.

``O`` is stored as a unit vector (labels print it rounded to six digits; the formulas above
assume ``|O| = 1``, and normalising keeps :meth:`~CAHVOR.project` and
:meth:`~CAHVOR.unproject` exact inverses). ``A``, ``H`` and ``V`` are used as given, as in
:class:`~rovertrack.calib.cahv.CAHV` and JPL's ``cmod``.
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

__all__ = ["CAHVOR"]

# O tilted further than this from A is taken as a malformed model (real ones: a few degrees).
_MAX_O_TILT_DEG = 45.0
# Safeguarded Newton on the radial polynomial: iteration cap and step tolerance (relative).
_NEWTON_MAX_ITER = 25
_NEWTON_STEP_TOL = 1e-14
# Relative margin of linearized()'s field of view, so that the sampled border is safe.
_LINEARIZE_MARGIN = 1e-6
# Spacing, in pixels, of the border samples used by linearized().
_BORDER_STEP = 0.5
# Points and pixels that do not project overflow or divide by zero on the way to their NaN.
_QUIET: dict[str, Any] = {"divide": "ignore", "invalid": "ignore", "over": "ignore"}


def _first_turning_point(c0: float, r1: float, r2: float) -> float:
    """Smallest ``s = r^2 > 0`` with ``f'(r) = c0 + 3 r1 s + 5 r2 s^2 = 0``, or ``inf``."""
    a, b = 5.0 * r2, 3.0 * r1
    if a == 0.0:
        return -c0 / b if b < 0.0 else np.inf
    disc = b * b - 4.0 * a * c0
    if disc < 0.0:
        return np.inf
    q = -0.5 * (b + np.copysign(np.sqrt(disc), b))
    roots = [x for x in (q / a, c0 / q) if np.isfinite(x) and x > 0.0]
    return min(roots) if roots else np.inf


@dataclass(frozen=True, eq=False, repr=False)
class CAHVOR(JplLinearPart, CameraModel):
    """JPL camera model with radial distortion about an optical axis.

    Parameters
    ----------
    c : (3,) array_like, metres
        Camera centre in ``frame``.
    a : (3,) array_like
        Unit axis of the image (the ``A`` of the CAHV part).
    h, v : (3,) array_like, pixels
        Horizontal and vertical image vectors.
    o : (3,) array_like
        Axis of the radial distortion, close to ``A``; stored normalised.
    r : (3,) array_like
        Radial terms ``(r0, r1, r2)`` (dimensionless; ``tau`` is a squared tangent).
    width, height : int
        Image size in pixels.
    frame : str, optional
        Reference frame the vectors are expressed in.

    Raises
    ------
    CalibrationError
        Naming the key: a vector that is not 3 finite numbers, a degenerate CAHV part,
        ``O`` zero or tilted more than 45 degrees from ``A``, ``r0 <= -1``, a bad size.

    Examples
    --------
    >>> cam = CAHVOR([0, 0, 0], [0, 0, 1], [1000, 0, 511.5], [0, 1000, 511.5], [0, 0, 1],
    ...              [0, -0.05, 0.01], width=1024, height=1024)
    >>> uv = cam.project([[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.0, 0.0, -1.0]])
    >>> uv.round(4).tolist()
    [[511.5, 511.5], [711.1032, 511.5], [nan, nan]]
    >>> origin, direction = cam.unproject(uv[1])
    >>> (direction / direction[2]).round(9).tolist()
    [0.2, 0.0, 1.0]
    """

    kind: ClassVar[str] = "CAHVOR"
    c: FloatArray
    a: FloatArray
    h: FloatArray
    v: FloatArray
    o: FloatArray
    r: FloatArray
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
            *,
            width: int,
            height: int,
            frame: str | None = None,
        ) -> None: ...

    # Derived once in __post_init__.
    _cahv: CAHV = field(init=False, repr=False)
    _tau_max: float = field(init=False, repr=False)  # r_max^2: limit of the domain
    _rp_max: float = field(init=False, repr=False)  # f(r_max): its distorted image
    _m: FloatArray = field(init=False, repr=False)  # (3, 4) columns A, H, V, O
    o_unit: FloatArray = field(init=False, repr=False)  # O / |O|, used by the equations
    _o_ahv: FloatArray = field(init=False, repr=False)  # (O.A, O.H, O.V)

    def __post_init__(self) -> None:
        for name in ("c", "a", "h", "v", "o", "r"):
            object.__setattr__(self, name, as_vector3(getattr(self, name), name.upper()))
        w, h = check_image_size(self.width, self.height)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        check_cahv_vectors(self.a, self.h, self.v)
        no = float(np.linalg.norm(self.o))
        if no < 1e-12:
            msg = f"O: the optical axis vector is zero, got {self.o.tolist()}"
            raise CalibrationError(msg)
        o = self.o / no
        o.setflags(write=False)
        object.__setattr__(self, "o_unit", o)
        cos_tilt = float(np.dot(o, self.a)) / float(np.linalg.norm(self.a))
        tilt = float(np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0))))
        if tilt > _MAX_O_TILT_DEG:
            msg = (
                f"O: tilted {tilt:.1f} deg from A (more than {_MAX_O_TILT_DEG:.0f}); "
                "O is the distortion axis and must be close to A"
            )
            raise CalibrationError(msg)
        r0, r1, r2 = (float(x) for x in self.r)
        c0 = 1.0 + r0
        if c0 <= 0.0:
            msg = f"R: r0 = {r0!r} <= -1 makes the radial map decreasing at the centre"
            raise CalibrationError(msg)
        tau_max = _first_turning_point(c0, r1, r2)
        rm = float(np.sqrt(tau_max))
        rp_max = rm * (c0 + tau_max * (r1 + tau_max * r2)) if np.isfinite(rm) else np.inf
        cahv = CAHV(self.c, self.a, self.h, self.v, width=w, height=h, frame=self.frame)
        m = np.ascontiguousarray(np.stack([self.a, self.h, self.v, o], axis=1))
        object.__setattr__(self, "_cahv", cahv)
        object.__setattr__(self, "_tau_max", tau_max)
        object.__setattr__(self, "_rp_max", float(rp_max))
        object.__setattr__(self, "_m", m)
        object.__setattr__(self, "_o_ahv", o @ m[:, :3])

    # ----------------------------------------------------------- derived values
    @property
    def max_tangent(self) -> float:
        """Limit of the domain: tangent of the largest angle from ``O`` that projects.

        ``inf`` when the radial map ``r -> (1 + mu) r`` never turns back.
        """
        return float(np.sqrt(self._tau_max))

    # ----------------------------------------------------------- CameraModel API
    def _radial(self, p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Shared front of project and its Jacobian.

        Returns ``d = p - C`` (N, 3), ``w`` (4, N) with rows ``p.A, p.H, p.V, zeta``, ``tau``
        and ``mu`` (N,).
        """
        r0, r1, r2 = self.r
        with np.errstate(**_QUIET):
            d = p - self.c
            w = self._m.T @ d.T  # (4, N), C-contiguous rows
            zeta = w[3]
            tau = np.einsum("ij,ij->i", d, d)
            tau /= zeta * zeta
            tau -= 1.0  # |lambda|^2 / zeta^2 = |p|^2 / zeta^2 - 1
            mu = tau * r2
            mu += r1
            mu *= tau
            mu += r0
        return d, w, tau, mu

    def _outside(self, zeta: FloatArray, tau: FloatArray, qa: FloatArray) -> NDArray[np.bool_]:
        """Mask of points behind the camera or beyond the domain's turning point."""
        return ~((zeta > 0.0) & (tau < self._tau_max) & (qa > 0.0))

    def _project(self, p: FloatArray) -> FloatArray:
        _, w, tau, mu = self._radial(p)
        zeta = w[3]
        uv = np.empty((p.shape[0], 2))
        with np.errstate(**_QUIET):
            mz = mu * zeta
            mu += 1.0
            q = w[:3]  # p'.X = (1 + mu) p.X - mu zeta O.X   for X = A, H, V (in place)
            q *= mu
            q -= self._o_ahv[:, None] * mz
            np.divide(q[1], q[0], out=uv[:, 0])
            np.divide(q[2], q[0], out=uv[:, 1])
        uv[self._outside(zeta, tau, q[0])] = np.nan
        return uv

    def _project_jacobian(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        d, w, tau, mu = self._radial(p)
        _, r1, r2 = self.r
        zeta = w[3]
        with np.errstate(**_QUIET):
            lam = w[:3] - self._o_ahv[:, None] * zeta  # lambda.X   for X = A, H, V
            q = w[:3] + mu * lam  # p'.X
            uv = np.stack([q[1] / q[0], q[2] / q[0]], axis=1)
            # d tau / dp = 2 (lambda - tau zeta O) / zeta^2 = 2 (p - (1 + tau) zeta O) / zeta^2
            dtau = d - ((1.0 + tau) * zeta)[:, None] * self.o_unit
            dtau *= (2.0 / (zeta * zeta))[:, None]
            dmu = (r1 + 2.0 * r2 * tau)[:, None] * dtau
            # d(p'.X)/dp = (1 + mu) X - mu (O.X) O + (lambda.X) dmu;  u = p'.H / p'.A etc.
            oa = self._o_ahv[0]
            inv_qa = 1.0 / q[0]
            rows = []
            for k, x in ((1, self.h), (2, self.v)):  # two image axes, not points
                s = uv[:, k - 1]
                row = (1.0 + mu)[:, None] * (x[None, :] - s[:, None] * self.a[None, :])
                row -= (mu * (self._o_ahv[k] - s * oa))[:, None] * self.o_unit
                row += (lam[k] - s * lam[0])[:, None] * dmu
                row *= inv_qa[:, None]
                rows.append(row)
            jac = np.stack(rows, axis=1)
        bad = self._outside(zeta, tau, q[0])
        uv[bad] = np.nan
        jac[bad] = np.nan
        return uv, jac

    def _undistort_tangent(self, rp: FloatArray) -> FloatArray:
        """Solve ``f(r) = (1 + mu(r^2)) r = rp`` on ``[0, r_max)``; NaN where it fails.

        Newton's method kept inside a bracket ``[lo, hi]`` (a step that leaves it bisects
        instead), at most ``_NEWTON_MAX_ITER`` iterations, converged when the step is below
        ``_NEWTON_STEP_TOL * (1 + r)`` and the residual is tiny.
        """
        r0, r1, r2 = (float(x) for x in self.r)
        c0 = 1.0 + r0
        r_max = self.max_tangent
        lo = np.zeros_like(rp)
        hi = np.full_like(rp, r_max)
        done = np.zeros(rp.shape, dtype=bool)
        with np.errstate(**_QUIET):
            s = rp * rp
            r = rp / (c0 + s * (r1 + s * r2))  # one fixed-point step from rp
            r = np.where((r >= 0.0) & (r < hi), r, 0.5 * r_max if np.isfinite(r_max) else rp)
            for _ in range(_NEWTON_MAX_ITER):
                s = r * r
                g = r * (c0 + s * (r1 + s * r2)) - rp
                dg = c0 + s * (3.0 * r1 + 5.0 * r2 * s)
                lo = np.where(g < 0.0, r, lo)
                hi = np.where(g > 0.0, r, hi)
                rn = r - g / dg
                out = ~((rn >= lo) & (rn <= hi))
                if out.any():
                    mid = np.where(np.isfinite(hi), 0.5 * (lo + hi), 2.0 * lo + 1.0)
                    rn = np.where(out, mid, rn)
                done = np.abs(rn - r) <= _NEWTON_STEP_TOL * (1.0 + rn)
                r = rn
                if done.all():
                    break
            s = r * r
            resid = np.abs(r * (c0 + s * (r1 + s * r2)) - rp)
        ok = done & (r < r_max) & (resid <= 1e-12 * (1.0 + rp))
        return np.where(ok, r, np.nan)

    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        # The CAHV part gives the distorted ray p' (unit, p'.A > 0); undo the radial map in
        # the plane of p' and O: same zeta, lambda = lambda' r / r'.
        with np.errstate(**_QUIET):
            _, dp = self._cahv._unproject(q)
            zeta = dp @ self.o_unit
            lam = dp - zeta[:, None] * self.o_unit
            rp = np.sqrt(np.einsum("ij,ij->i", lam, lam)) / zeta
            valid = (zeta > 0.0) & (rp < self._rp_max)
            rp = np.where(valid, rp, 0.0)
            r = self._undistort_tangent(rp)
            scale = np.where(rp > 0.0, r / rp, 1.0 / (1.0 + float(self.r[0])))
            d = lam * scale[:, None]
            d += zeta[:, None] * self.o_unit
            d /= np.linalg.norm(d, axis=1, keepdims=True)
        d[~(valid & np.isfinite(r))] = np.nan
        origins = np.broadcast_to(self.c, d.shape).copy()
        return origins, d

    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> CAHVOR:
        """The same camera expressed in another frame (see :class:`CameraModel`)."""
        R, t = rigid_parts(T_new_from_old)
        return CAHVOR(
            R @ self.c + t,
            R @ self.a,
            R @ self.h,
            R @ self.v,
            R @ self.o,
            self.r.copy(),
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
        """A distortion-free CAHV model of the same camera (JPL's ``warp_to_cahv`` idea).

        The result has the same ``C``; its axis is this model's ``A`` (normalised), so the
        linear image looks the same way as the original one; its ``H`` and ``V`` are the
        original image axes made perpendicular to ``A`` and, symmetrically, to each other;
        its principal point is the image centre ``((w - 1) / 2, (h - 1) / 2)``. The focal
        lengths keep the original ``vs / hs`` and are scaled so that

        * ``fov="inside"``: the whole linear image sees only what the original image sees
          (no invalid border; part of the original field is cut off), or
        * ``fov="all"``: every pixel of the original image lands inside the linear image
          (its border then holds pixels the original did not see).

        The fit uses the original image's border, sampled every half pixel, and keeps a
        relative margin of 1e-6 (about 1e-3 px at the border).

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
            If ``fov`` is unknown, the size is bad, ``A`` does not look into the image, or
            the image border leaves the model's domain or looks 90 degrees or more from ``A``.
        """
        w, hh = check_image_size(
            self.width if width is None else width, self.height if height is None else height
        )
        if fov not in ("inside", "all"):
            msg = f"linearized: fov: expected 'inside' or 'all', got {fov!r}"
            raise CalibrationError(msg)
        a = self.a / np.linalg.norm(self.a)
        hp = self.h - np.dot(self.h, a) * a
        vp = self.v - np.dot(self.v, a) * a
        hp /= np.linalg.norm(hp)
        vp /= np.linalg.norm(vp)
        s, t = hp + vp, hp - vp  # perpendicular, since |hp| = |vp|
        s /= np.linalg.norm(s)
        t /= np.linalg.norm(t)
        x = (s + t) / np.sqrt(2.0)
        y = (s - t) / np.sqrt(2.0)
        hs0, vs0 = self.hs, self.vs
        # The fit below needs the axis ray (the linear image's centre) inside the image.
        u0, v0 = self._project((self.c + a)[None, :])[0]
        if not (-0.5 < u0 < self.width - 0.5 and -0.5 < v0 < self.height - 0.5):
            msg = (
                f"linearized: the axis A projects to ({u0:.1f}, {v0:.1f}), outside the "
                f"{self.width}x{self.height} image; a centred linear image cannot cover it"
            )
            raise CalibrationError(msg)
        _, d = self._unproject(self._border_pixels())
        za = d @ a
        if not np.all(np.isfinite(d)) or not np.all(za > 0.0):
            n_bad = int(np.count_nonzero(~(np.isfinite(za) & (za > 0.0))))
            msg = (
                f"linearized: {n_bad} of {len(d)} border samples of the {self.width}x"
                f"{self.height} image have no ray in front of A; the image cannot be linearized"
            )
            raise CalibrationError(msg)
        # Border in linear-image units: |.|_inf = 1 is the edge of a linear image with the
        # original focal lengths; the scale k multiplies both focal lengths.
        g = np.maximum(
            np.abs((d @ x) / za) * (2.0 * hs0 / w), np.abs((d @ y) / za) * (2.0 * vs0 / hh)
        )
        if fov == "inside":
            half = float(g.min()) * (1.0 - _LINEARIZE_MARGIN)
        else:
            half = float(g.max()) * (1.0 + _LINEARIZE_MARGIN)
        k = 1.0 / half
        cu, cv = (w - 1) / 2.0, (hh - 1) / 2.0
        return CAHV(
            self.c.copy(),
            a,
            k * hs0 * x + cu * a,
            k * vs0 * y + cv * a,
            width=w,
            height=hh,
            frame=self.frame,
        )

    def _border_pixels(self) -> FloatArray:
        """Samples along the outer edge of the image (``-0.5`` and ``size - 0.5``)."""
        w, h = self.width, self.height
        us = np.linspace(-0.5, w - 0.5, int(np.ceil(w / _BORDER_STEP)) + 1)
        vs = np.linspace(-0.5, h - 0.5, int(np.ceil(h / _BORDER_STEP)) + 1)
        return np.concatenate(
            [
                np.stack([us, np.full_like(us, -0.5)], axis=1),
                np.stack([us, np.full_like(us, h - 0.5)], axis=1),
                np.stack([np.full_like(vs, -0.5), vs], axis=1),
                np.stack([np.full_like(vs, w - 0.5), vs], axis=1),
            ]
        )

    def parameters(self) -> dict[str, Any]:
        """C, A, H, V, O, R as lists, and the derived hs, hc, vs, vc."""
        return {
            "C": self.c.tolist(),
            "A": self.a.tolist(),
            "H": self.h.tolist(),
            "V": self.v.tolist(),
            "O": self.o.tolist(),
            "R": self.r.tolist(),
            "hs": self.hs,
            "hc": self.hc,
            "vs": self.vs,
            "vc": self.vc,
        }
