"""The change of the target's image between two views, predicted from the geometry.

Between two images of a camera the target's neighbourhood changes by more than a scale: when a
pan-tilt head looks down at a close target and the rover turns, the image turns about the
target (by ``~ d_yaw sin(tilt)``: 5-17 deg between the last stops of the simulated approaches),
and the view direction changes the foreshortening. A tracker that only predicts the scale
starts its search with a template turned by that much, which its coarse NCC cannot match and
its Lucas-Kanade step limit rightly refuses.

:func:`predict_warp` gives the 2x2 linear map between the two images of a small patch of the
surface at the 3D target: ``J_now J_before^-1``, with ``J`` the Jacobian of a camera's projection
restricted to the patch's plane. The plane's normal is the surface's when known (the map is then
exact to first order in the patch's size); by default it faces the earlier camera (the patch as
that camera saw it head-on). That is still exact for any rotation of the camera about its centre
and any move along the line of sight (neither depends on the surface: the roll of a pointed
camera and the approach), and misses only the change of foreshortening that a sideways move
makes on a tilted surface, which the tracker's affine Lucas-Kanade then measures.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray

__all__ = ["plane_jacobian", "predict_warp"]


def plane_jacobian(model: Any, point: ArrayLike, normal: ArrayLike) -> FloatArray:
    """``d(u, v) / d(a, b)`` (pixels per metre) of ``point + a e1 + b e2`` in ``model``.

    ``(e1, e2)`` is a right-handed orthonormal basis of the plane through ``point`` with the
    given ``normal`` (``e1`` horizontal in the model's frame when the normal is not vertical).
    NaN when the point does not project.
    """
    X = np.asarray(point, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    a = np.cross(n, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(n, np.array([1.0, 0.0, 0.0]))
    e1 = a / np.linalg.norm(a)
    e2 = np.cross(n, e1)
    _, J = model.project_jacobian(X)
    return np.asarray(J @ np.stack([e1, e2], axis=1), dtype=np.float64)


def predict_warp(
    model_before: Any,
    model_now: Any,
    point: ArrayLike,
    *,
    normal: ArrayLike | None = None,
) -> FloatArray | None:
    """The 2x2 map from image offsets around the target before to those now.

    Parameters
    ----------
    model_before, model_now : CameraModel
        The camera's models at the two images, in one frame (e.g. ``"world"``, from the
        estimated poses and joint angles).
    point : (3,) array_like
        The 3D target in that frame, metres.
    normal : (3,) array_like, optional
        The surface normal at the target; default: towards ``model_before``'s centre.

    Returns
    -------
    (2, 2) ndarray of float64 or None
        ``A`` with ``offset_now ~ A offset_before``; None when the target does not project in
        either view or the map is degenerate (not orientation-preserving).

    Examples
    --------
    The same camera moved straight towards the point, from 4 m to 2 m: twice the size.

    >>> from rovertrack.calib import CAHV
    >>> K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    >>> def at(z):
    ...     T = np.eye(4)
    ...     T[2, 3] = z
    ...     return CAHV.from_intrinsics(K, T, width=640, height=480)
    >>> np.round(predict_warp(at(-4.0), at(-2.0), [0.0, 0.0, 0.0]), 6).tolist()
    [[2.0, 0.0], [0.0, 2.0]]
    """
    X = np.asarray(point, dtype=np.float64)
    if normal is None:
        c, _ = model_before.unproject(
            [(model_before.width - 1) / 2.0, (model_before.height - 1) / 2.0]
        )
        normal = np.asarray(c, dtype=np.float64) - X
    if not np.all(np.isfinite(normal)) or not float(np.linalg.norm(normal)) > 0:
        return None
    Jb = plane_jacobian(model_before, X, normal)
    Jn = plane_jacobian(model_now, X, normal)
    if not (np.all(np.isfinite(Jb)) and np.all(np.isfinite(Jn))):
        return None
    det_b = float(np.linalg.det(Jb))
    if abs(det_b) < 1e-12:
        return None
    A = Jn @ np.linalg.inv(Jb)
    if not float(np.linalg.det(A)) > 0:
        return None
    return np.asarray(A, dtype=np.float64)
