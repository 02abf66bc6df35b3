"""The interface every camera model implements, and the array checks they share.

Conventions (see ``docs/conventions.md``):

* points are metres in the model's reference frame (``model.frame``), shape ``(..., 3)``;
* pixels are ``(..., 2)`` as ``(u, v)`` = (column, row), with ``(0, 0)`` the centre of the
  top-left pixel, so the image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``;
* a point that does not project (behind the camera, outside the model's domain) gives NaN
  pixels, never a wrong number; a pixel outside the model's domain gives NaN rays.

Subclasses implement the private ``_project``, ``_project_jacobian`` and ``_unproject`` on
flat ``(N, 3)`` / ``(N, 2)`` float64 arrays; the public methods here validate shapes and
restore leading dimensions.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Literal, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import CalibrationError, ShapeError

__all__ = [
    "CameraModel",
    "FloatArray",
    "Fov",
    "as_pixels",
    "as_points",
    "as_vector3",
]

FloatArray = NDArray[np.float64]
Fov = Literal["inside", "all"]


def _as_last_dim(x: ArrayLike, n: int, name: str) -> tuple[FloatArray, tuple[int, ...]]:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name}: expected a numeric array of shape (..., {n}), got {type(x).__name__}"
        raise ShapeError(msg) from err
    if arr.ndim == 0 or arr.shape[-1] != n:
        msg = f"{name}: expected shape (..., {n}), got {arr.shape}"
        raise ShapeError(msg)
    lead = arr.shape[:-1]
    return np.ascontiguousarray(arr.reshape(-1, n)), lead


def as_points(points: ArrayLike, name: str = "points") -> tuple[FloatArray, tuple[int, ...]]:
    """Return ``points`` as a contiguous (N, 3) float64 array and its leading shape.

    Raises
    ------
    ShapeError
        If the last dimension is not 3.
    """
    return _as_last_dim(points, 3, name)


def as_pixels(pixels: ArrayLike, name: str = "pixels") -> tuple[FloatArray, tuple[int, ...]]:
    """Return ``pixels`` as a contiguous (N, 2) float64 array and its leading shape.

    Raises
    ------
    ShapeError
        If the last dimension is not 2.
    """
    return _as_last_dim(pixels, 2, name)


def as_vector3(x: ArrayLike, name: str) -> FloatArray:
    """Return a finite (3,) float64 vector, or raise :class:`CalibrationError` naming ``name``."""
    try:
        arr = np.array(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        msg = f"{name}: expected 3 numbers, got {x!r}"
        raise CalibrationError(msg) from err
    if arr.shape != (3,):
        msg = f"{name}: expected 3 numbers, got {arr.size}"
        raise CalibrationError(msg)
    if not np.all(np.isfinite(arr)):
        msg = f"{name}: expected finite numbers, got {arr.tolist()}"
        raise CalibrationError(msg)
    arr.setflags(write=False)
    return arr


class CameraModel(abc.ABC):
    """A central or non-central camera: 3D points <-> pixels, with an image size.

    Attributes
    ----------
    width, height : int
        Image size in pixels (columns, rows).
    frame : str or None
        Name of the reference frame the model is expressed in (e.g. ``"ROVER_NAV_FRAME"``).
    """

    kind: ClassVar[str]
    width: int
    height: int
    frame: str | None

    # ------------------------------------------------------------------ public API
    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    def project(self, points: ArrayLike) -> FloatArray:
        """Project 3D points to pixels.

        Parameters
        ----------
        points : (..., 3) array_like of float64, metres in ``self.frame``

        Returns
        -------
        pixels : (..., 2) ndarray of float64
            ``(u, v)``; NaN where the point does not project.
        """
        p, lead = as_points(points)
        return self._project(p).reshape(*lead, 2)

    def project_jacobian(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Project 3D points and return the Jacobian of the pixels with respect to the point.

        Returns
        -------
        pixels : (..., 2) ndarray of float64
        jacobian : (..., 2, 3) ndarray of float64
            ``d(u, v) / d(x, y, z)`` in pixels per metre; NaN where the point does not project.
        """
        p, lead = as_points(points)
        uv, jac = self._project_jacobian(p)
        return uv.reshape(*lead, 2), jac.reshape(*lead, 2, 3)

    def unproject(self, pixels: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Return the ray of each pixel.

        Parameters
        ----------
        pixels : (..., 2) array_like of float64

        Returns
        -------
        origins : (..., 3) ndarray of float64, metres in ``self.frame``
            Where the ray starts (the camera centre; for CAHVORE it moves with the angle).
        directions : (..., 3) ndarray of float64
            Unit vectors; NaN where the pixel is outside the model's domain.
        """
        q, lead = as_pixels(pixels)
        origins, directions = self._unproject(q)
        return origins.reshape(*lead, 3), directions.reshape(*lead, 3)

    def field_of_view(self) -> tuple[float, float]:
        """Horizontal and vertical field of view in radians, edge to edge through the centre.

        Measured between the rays of the outer edges of the image (``u = -0.5`` and
        ``u = width - 0.5`` on the middle row; likewise for ``v``). NaN where an edge
        is outside the model's domain.
        """
        cu = (self.width - 1) / 2.0
        cv = (self.height - 1) / 2.0
        px = np.array(
            [
                [-0.5, cv],
                [self.width - 0.5, cv],
                [cu, -0.5],
                [cu, self.height - 0.5],
            ]
        )
        _, d = self.unproject(px)
        h = float(np.arccos(np.clip(np.dot(d[0], d[1]), -1.0, 1.0)))
        v = float(np.arccos(np.clip(np.dot(d[2], d[3]), -1.0, 1.0)))
        return h, v

    def pixel_grid(self, step: float = 1.0) -> FloatArray:
        """All pixel centres (every ``step`` pixels) as an (N, 2) array of ``(u, v)``."""
        u = np.arange(0.0, self.width, step)
        v = np.arange(0.0, self.height, step)
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu.ravel(), vv.ravel()], axis=1)

    # ------------------------------------------------------------- to implement
    @abc.abstractmethod
    def _project(self, p: FloatArray) -> FloatArray:
        """(N, 3) -> (N, 2), NaN where the point does not project."""

    @abc.abstractmethod
    def _project_jacobian(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, 3) -> ((N, 2), (N, 2, 3))."""

    @abc.abstractmethod
    def _unproject(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, 2) -> (origins (N, 3), unit directions (N, 3))."""

    @abc.abstractmethod
    def transformed(self, T_new_from_old: ArrayLike, *, frame: str | None = None) -> Self:
        """The same camera expressed in another frame.

        Parameters
        ----------
        T_new_from_old : (4, 4) array_like
            Rigid transform from the model's current frame to the new one.
        frame : str, optional
            Name of the new frame (kept as ``None`` when not given).
        """

    @abc.abstractmethod
    def linearized(
        self, *, width: int | None = None, height: int | None = None, fov: Fov = "inside"
    ) -> CameraModel:
        """A linear (distortion-free, central) model covering this model's image.

        JPL models give a :class:`~rovertrack.calib.cahv.CAHV`, OpenCV pinhole models a
        pinhole without distortion. The result is the basis of rectification.

        Parameters
        ----------
        width, height : int, optional
            Size of the linear image (this model's by default).
        fov : {"inside", "all"}
            ``"inside"``: every pixel of the linear image sees what this model's image sees (no
            empty border); ``"all"``: the linear image holds all of this model's image.
        """

    @abc.abstractmethod
    def parameters(self) -> dict[str, Any]:
        """The model's parameters as plain Python values (for display and serialisation)."""

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.width}x{self.height} frame={self.frame!r}>"
