"""The linear JPL camera model CAHV (Yakimovsky and Cunningham, 1978).

For a point P and ``p = P - C``::

    u = (p . H) / (p . A)        v = (p . V) / (p . A)

``A`` is the unit optical axis; ``H = hs * h' + hc * A`` and ``V = vs * v' + vc * A`` hold the
focal lengths (``hs``, ``vs``, pixels), the principal point (``hc``, ``vc``) and the image axes
``h'`` (right) and ``v'`` (down). A CAHV model is the same thing as a 3x4 projection matrix
``[H; V; A] @ [I | -C]``, and so the same as a distortion-free pinhole camera
(:meth:`CAHV.intrinsics` and :meth:`CAHV.from_intrinsics` convert).

JPL pixel coordinates put ``(0, 0)`` at the centre of the top-left pixel, as rovertrack does,
so no shift is applied anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray, Fov, as_vector3
from rovertrack.errors import CalibrationError, ShapeError
from rovertrack.geometry.se3 import check_T

__all__ = ["CAHV", "JplLinearPart", "check_cahv_vectors", "check_image_size", "rigid_parts"]

# Vectors closer than this to parallel (sine of the angle) make a model degenerate.
_PARALLEL_TOL = 1e-9


def rigid_parts(T_new_from_old: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Return ``(R, t)`` of a rigid 4x4 transform, checked by ``geometry.check_T``."""
    T = check_T(T_new_from_old, "T_new_from_old")
    return T[:3, :3], T[:3, 3]


def check_cahv_vectors(a: FloatArray, h: FloatArray, v: FloatArray, where: str = "") -> None:
    """Raise :class:`CalibrationError` if A is zero or A, H, V are (nearly) dependent."""
    pre = f"{where}: " if where else ""
    na = float(np.linalg.norm(a))
    if na < 1e-12:
        msg = f"{pre}A: the axis vector is zero"
        raise CalibrationError(msg)
    for name, w in (("H", h), ("V", v)):
        nw = float(np.linalg.norm(w))
        if nw < 1e-12 or np.linalg.norm(np.cross(a, w)) < _PARALLEL_TOL * na * nw:
            msg = f"{pre}{name}: degenerate model, {name} is zero or parallel to A"
            raise CalibrationError(msg)
    # H' and V' (H and V less their A components) must not be parallel either.
    au = a / na
    hp = h - np.dot(h, au) * au
    vp = v - np.dot(v, au) * au
    if np.linalg.norm(np.cross(hp, vp)) < _PARALLEL_TOL * np.linalg.norm(hp) * np.linalg.norm(vp):
        msg = f"{pre}V: degenerate model, H and V span no image plane (parallel after removing A)"
        raise CalibrationError(msg)


def check_image_size(width: Any, height: Any) -> tuple[int, int]:
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError) as err:
        msg = f"image size: expected two positive integers, got {width!r} x {height!r}"
        raise CalibrationError(msg) from err
    if w != width or h != height or w <= 0 or h <= 0:
        msg = f"image size: expected two positive integers, got {width!r} x {height!r}"
        raise CalibrationError(msg)
    return w, h


class JplLinearPart:
    """``hc, vc, hs, vs`` of the linear part (A, H, V) shared by CAHV, CAHVOR and CAHVORE."""

    a: FloatArray
    h: FloatArray
    v: FloatArray

    @property
    def _a_unit(self) -> FloatArray:
        return self.a / np.linalg.norm(self.a)

    @property
    def hc(self) -> float:
        """Horizontal principal point, pixels (``A . H`` for a unit ``A``)."""
        return float(np.dot(self._a_unit, self.h))

    @property
    def vc(self) -> float:
        """Vertical principal point, pixels."""
        return float(np.dot(self._a_unit, self.v))

    @property
    def hs(self) -> float:
        """Horizontal focal length, pixels per unit tangent (``|A x H|``)."""
        return float(np.linalg.norm(np.cross(self._a_unit, self.h)))

    @property
    def vs(self) -> float:
        """Vertical focal length, pixels per unit tangent."""
        return float(np.linalg.norm(np.cross(self._a_unit, self.v)))


# A point whose distance in front of the camera's plane is under this fraction of its distance
# from the centre is on the plane (rounding leaves it +-1e-17 of it, a pixel at 1e20).
_PLANE_TOL = 1e-12


def _in_front(d: FloatArray, z: FloatArray) -> NDArray[np.bool_]:
    """Which rays ``d`` from the centre (``z = d . a``) point in front of the camera."""
    return np.asarray(z > _PLANE_TOL * np.linalg.norm(d, axis=1), dtype=np.bool_)


@dataclass(frozen=True, eq=False, repr=False)
class CAHV(JplLinearPart, CameraModel):
    """Linear JPL camera model.

    Parameters
    ----------
    c : (3,) array_like, metres
        Camera centre in ``frame``.
    a : (3,) array_like
        Unit optical axis.
    h, v : (3,) array_like, pixels
        Horizontal and vertical image vectors.
    width, height : int
        Image size in pixels.
    frame : str, optional
        Reference frame the vectors are expressed in.

    Examples
    --------
    >>> cam = CAHV.from_intrinsics(np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
    ...                            np.eye(4), width=640, height=480)
    >>> cam.project([[0.0, 0.0, 2.0]]).round(6).tolist()
    [[319.5, 239.5]]
    """

    kind: ClassVar[str] = "CAHV"
    c: FloatArray
    a: FloatArray
    h: FloatArray
    v: FloatArray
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
            *,
            width: int,
            height: int,
            frame: str | None = None,
        ) -> None: ...

    def __post_init__(self) -> None:
        for name in ("c", "a", "h", "v"):
            object.__setattr__(self, name, as_vector3(getattr(self, name), name.upper()))
        w, h = check_image_size(self.width, self.height)
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        check_cahv_vectors(self.a, self.h, self.v)

    # ----------------------------------------------------------- derived values
    def intrinsics(self) -> tuple[FloatArray, FloatArray]:
        """Decompose into a pinhole camera matrix and the camera's pose.

        Returns
        -------
        K : (3, 3) ndarray
            ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``.
        T_frame_from_cam : (4, 4) ndarray
            Pose of the camera frame (x right, y down, z = A) in ``self.frame``.

        Raises
        ------
        CalibrationError
            If H, V and A form a left-handed (mirrored) system.
        """
        a = self._a_unit
        hc, vc = self.hc, self.vc
        vp = self.v - vc * a
        fy = float(np.linalg.norm(vp))
        y = vp / fy
        hp = self.h - hc * a
        skew = float(np.dot(hp, y))
        hpp = hp - skew * y
        fx = float(np.linalg.norm(hpp))
        x = hpp / fx
        if np.dot(np.cross(x, y), a) < 0:
            msg = "H, V, A: left-handed model (image mirrored); no proper camera pose"
            raise CalibrationError(msg)
        K = np.array([[fx, skew, hc], [0.0, fy, vc], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, a, self.c
        return K, T

    @classmethod
    def from_intrinsics(
        cls,
        K: ArrayLike,
        T_frame_from_cam: ArrayLike,
        *,
        width: int,
        height: int,
        frame: str | None = None,
    ) -> CAHV:
        """Build the CAHV model of a distortion-free pinhole camera.

        Parameters
        ----------
        K : (3, 3) array_like
            Camera matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``.
        T_frame_from_cam : (4, 4) array_like
            Pose of the camera (x right, y down, z forward) in ``frame``.
        """
        Km = np.asarray(K, dtype=np.float64)
        if Km.shape != (3, 3):
            msg = f"K: expected shape (3, 3), got {Km.shape}"
            raise ShapeError(msg)
        R, t = rigid_parts(T_frame_from_cam)
        x, y, z = R[:, 0], R[:, 1], R[:, 2]
        fx, s, cx = Km[0]
        fy, cy = Km[1, 1], Km[1, 2]
        return cls(
            t.copy(),
            z.copy(),
            fx * x + s * y + cx * z,
            fy * y + cy * z,
            width=width,
            height=height,
            frame=frame,
        )

    # ----------------------------------------------------------- CameraModel API
    def _project(self, p: FloatArray) -> FloatArray:
        d = p - self.c
        z = d @ self.a
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([d @ self.h, d @ self.v], axis=1) / z[:, None]
        uv[~_in_front(d, z)] = np.nan
        return uv

    def _project_jacobian(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        d = p - self.c
        z = d @ self.a
        bad = ~_in_front(d, z)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([d @ self.h, d @ self.v], axis=1) / z[:, None]
            jac = np.stack(
                [
                    (self.h[None, :] - uv[:, 0:1] * self.a[None, :]) / z[:, None],
                    (self.v[None, :] - uv[:, 1:2] * self.a[None, :]) / z[:, None],
                ],
                axis=1,
            )
        uv[bad] = np.nan
        jac[bad] = np.nan
        return uv, jac

    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        # The ray lies in both planes (H - u A) . d = 0 and (V - v A) . d = 0.
        hu = self.h[None, :] - q[:, 0:1] * self.a[None, :]
        vv = self.v[None, :] - q[:, 1:2] * self.a[None, :]
        d = np.cross(vv, hu)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d *= np.sign(d @ self.a)[:, None]
        origins = np.broadcast_to(self.c, d.shape).copy()
        return origins, d

    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> CAHV:
        """The same camera expressed in another frame (see :class:`CameraModel`)."""
        R, t = rigid_parts(T_new_from_old)
        return CAHV(
            R @ self.c + t,
            R @ self.a,
            R @ self.h,
            R @ self.v,
            width=self.width,
            height=self.height,
            frame=frame,
        )

    def linearized(
        self, *, width: int | None = None, height: int | None = None, fov: Fov = "inside"
    ) -> CAHV:
        """A CAHV model is linear already; a new size keeps the focal lengths, recentred.

        ``fov`` has no effect: a linear model's image is the same whichever way it is covered.
        """
        w = self.width if width is None else width
        hh = self.height if height is None else height
        if (w, hh) == (self.width, self.height):
            return self
        K, T = self.intrinsics()
        K = K.copy()
        K[0, 2] += (w - self.width) / 2.0
        K[1, 2] += (hh - self.height) / 2.0
        return CAHV.from_intrinsics(K, T, width=w, height=hh, frame=self.frame)

    def parameters(self) -> dict[str, Any]:
        """C, A, H, V as lists, and the derived hs, hc, vs, vc."""
        return {
            "C": self.c.tolist(),
            "A": self.a.tolist(),
            "H": self.h.tolist(),
            "V": self.v.tolist(),
            "hs": self.hs,
            "hc": self.hc,
            "vs": self.vs,
            "vc": self.vc,
        }
