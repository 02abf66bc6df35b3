"""Rotations: matrices, unit quaternions, rotation vectors and roll-pitch-yaw angles.

Conventions (see ``docs/conventions.md``):

* a rotation matrix ``R_a_from_b`` (``(..., 3, 3)`` float64) maps vectors expressed in ``b``
  to the same vectors expressed in ``a``: ``v_a = R_a_from_b @ v_b``;
* quaternions are Hamilton quaternions whose name says their order, ``q_wxyz`` (scalar first,
  the order used in the core) or ``q_xyzw`` (ROS, TUM files; convert at the edge with
  :func:`q_wxyz_from_q_xyzw`).  The quaternion of ``R_a_from_b`` rotates vectors from ``b`` to
  ``a``; quaternions returned by this module are unit and have ``w >= 0`` (on ``w == 0``
  the first non-zero of ``x, y, z`` is positive), so every rotation has one quaternion;
* a rotation vector (axis-angle) is ``(..., 3)`` radians, direction = axis, norm = angle;
* roll-pitch-yaw are the fixed-axis angles of URDF and ROS:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

Every function is vectorised over leading dimensions and checks what it is given: a
rotation matrix must be orthonormal within ``atol`` (default :data:`ROTATION_ATOL`) with
determinant +1, otherwise :class:`~rovertrack.errors.ShapeError` names the argument and the
defect.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ShapeError

__all__ = [
    "ROTATION_ATOL",
    "FloatArray",
    "R_about_axis",
    "R_from_q_wxyz",
    "R_from_rotvec",
    "R_from_rpy",
    "as_float_array",
    "check_rotation",
    "is_rotation_matrix",
    "nearest_rotation",
    "q_wxyz_canonical",
    "q_wxyz_conjugate",
    "q_wxyz_from_R",
    "q_wxyz_from_q_xyzw",
    "q_wxyz_multiply",
    "q_xyzw_from_q_wxyz",
    "rotation_angle",
    "rotvec_from_R",
    "rpy_from_R",
    "skew",
]

FloatArray = NDArray[np.float64]

#: Largest ``max |R R^T - I|`` accepted for a rotation matrix.  Loose enough for matrices
#: printed with 7 significant digits (PDS labels, KITTI pose files), tight enough to catch a
#: scaled or sheared matrix.  Use :func:`nearest_rotation` to repair a noisier one.
ROTATION_ATOL = 1e-6

# Below this norm a rotation vector's (or quaternion vector part's) series expansion is used.
_SMALL = 1e-6


def _fmt_shape(tail: tuple[int, ...], batch: bool) -> str:
    inner = ", ".join(str(n) for n in tail)
    return f"(..., {inner})" if batch else f"({inner}{',' if len(tail) == 1 else ''})"


def as_float_array(
    x: ArrayLike, name: str, tail: tuple[int, ...], *, batch: bool = True
) -> FloatArray:
    """Return ``x`` as a finite float64 array whose trailing shape is ``tail``.

    Parameters
    ----------
    x : array_like
        The value to check.
    name : str
        The argument's name, used in error messages.
    tail : tuple of int
        Required trailing shape, e.g. ``(3,)`` or ``(4, 4)``.
    batch : bool, optional
        Allow leading dimensions (``(..., *tail)``); when False the shape must be ``tail``.

    Raises
    ------
    ShapeError
        If ``x`` is not numeric, has the wrong shape or holds NaN or infinity.
    """
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = (
            f"{name}: expected a numeric array of shape {_fmt_shape(tail, batch)}, "
            f"got {type(x).__name__}"
        )
        raise ShapeError(msg) from err
    n = len(tail)
    ok = arr.shape[arr.ndim - n :] == tail if arr.ndim >= n else False
    if not ok or (not batch and arr.ndim != n):
        msg = f"{name}: expected shape {_fmt_shape(tail, batch)}, got {arr.shape}"
        raise ShapeError(msg)
    if not np.all(np.isfinite(arr)):
        msg = f"{name}: contains non-finite values (NaN or infinity)"
        raise ShapeError(msg)
    return arr


def _first_bad(bad: NDArray[np.bool_]) -> str:
    """`` at index (i, j)`` for the first True of a stack of checks, empty for a scalar."""
    if bad.ndim == 0:
        return ""
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    return f" at index {idx}"


def _orthonormality_error(R: FloatArray) -> FloatArray:
    """``max |R R^T - I|`` of each matrix of a ``(..., 3, 3)`` stack."""
    E = R @ np.swapaxes(R, -1, -2) - np.eye(3)
    return np.max(np.abs(E), axis=(-2, -1))


def check_rotation(
    R: ArrayLike, name: str = "R", *, batch: bool = False, atol: float = ROTATION_ATOL
) -> FloatArray:
    """Return ``R`` as float64 after checking that it is a rotation matrix (stack).

    Parameters
    ----------
    R : (3, 3) or, with ``batch``, (..., 3, 3) array_like
        Candidate rotation matrix.
    name : str, optional
        The argument's name, used in error messages.
    batch : bool, optional
        Accept a stack of matrices.
    atol : float, optional
        Largest accepted ``max |R R^T - I|``.

    Returns
    -------
    R : ndarray of float64
        The same values (a copy only where a conversion was needed).

    Raises
    ------
    ShapeError
        Naming ``name`` and the shape, or the defect: non-finite values, not orthonormal,
        determinant -1 (a reflection).

    Examples
    --------
    >>> check_rotation(np.diag([1.0, 1.0, -1.0]), "R_rover_from_cam")
    Traceback (most recent call last):
    ...
    rovertrack.errors.ShapeError: R_rover_from_cam: determinant -1, a reflection, not a rotation
    """
    arr = as_float_array(R, name, (3, 3), batch=batch)
    err = _orthonormality_error(arr)
    bad = err > atol
    if np.any(bad):
        worst = float(np.max(err))
        msg = (
            f"{name}: not orthonormal{_first_bad(bad)}: max |R R^T - I| = {worst:.3g} "
            f"(tolerance {atol:.3g})"
        )
        raise ShapeError(msg)
    det = np.linalg.det(arr)
    bad = det < 0
    if np.any(bad):
        d = float(np.min(det))
        msg = f"{name}: determinant {d:.3g}{_first_bad(bad)}, a reflection, not a rotation"
        raise ShapeError(msg)
    return arr


def is_rotation_matrix(R: ArrayLike, *, atol: float = ROTATION_ATOL) -> bool:
    """Whether ``R`` is a rotation matrix, or a stack of them, within ``atol``.

    Returns False (never raises) for anything else: wrong shape, non-numeric, non-finite,
    not orthonormal, determinant -1.

    Examples
    --------
    >>> is_rotation_matrix(np.eye(3)), is_rotation_matrix(2 * np.eye(3))
    (True, False)
    """
    try:
        check_rotation(R, batch=True, atol=atol)
    except ShapeError:
        return False
    return True


def nearest_rotation(M: ArrayLike) -> FloatArray:
    """The rotation matrix nearest to ``M`` in the Frobenius norm (SVD projection).

    Use it to repair a matrix read with few digits before handing it to checked code.

    Parameters
    ----------
    M : (..., 3, 3) array_like

    Returns
    -------
    R : (..., 3, 3) ndarray of float64
        ``U diag(1, 1, det(U V^T)) V^T``; always a proper rotation.
    """
    arr = as_float_array(M, "M", (3, 3))
    U, _, Vt = np.linalg.svd(arr)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def skew(v: ArrayLike) -> FloatArray:
    """The cross-product matrix ``[v]x`` with ``skew(v) @ w == cross(v, w)``.

    Parameters
    ----------
    v : (..., 3) array_like

    Returns
    -------
    (..., 3, 3) ndarray of float64
    """
    a = as_float_array(v, "v", (3,))
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    o = np.zeros_like(x)
    return np.stack(
        [np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2
    )


# --------------------------------------------------------------------------- quaternions
def _unit_quaternion(q: ArrayLike, name: str) -> FloatArray:
    arr = as_float_array(q, name, (4,))
    n = np.linalg.norm(arr, axis=-1)
    bad = n < 1e-12
    if np.any(bad):
        msg = f"{name}: zero quaternion{_first_bad(bad)}, not a rotation"
        raise ShapeError(msg)
    return arr / n[..., None]


def q_wxyz_canonical(q_wxyz: ArrayLike) -> FloatArray:
    """Normalise quaternions and fix their sign (``w >= 0``; ties: first non-zero of x, y, z > 0).

    Parameters
    ----------
    q_wxyz : (..., 4) array_like
        Non-zero quaternions, scalar first.

    Returns
    -------
    (..., 4) ndarray of float64

    Raises
    ------
    ShapeError
        For a wrong shape, non-finite values or a zero quaternion.
    """
    q = _unit_quaternion(q_wxyz, "q_wxyz")
    # The sign is set by the first non-zero component in the order w, x, y, z.
    nonzero = q != 0.0
    first = np.argmax(nonzero, axis=-1)
    lead = np.take_along_axis(q, first[..., None], axis=-1)
    return np.where(lead < 0, -q, q)


def q_wxyz_from_q_xyzw(q_xyzw: ArrayLike) -> FloatArray:
    """Reorder scalar-last quaternions (ROS, TUM) to scalar-first; values are not changed.

    Parameters
    ----------
    q_xyzw : (..., 4) array_like

    Returns
    -------
    q_wxyz : (..., 4) ndarray of float64
    """
    q = as_float_array(q_xyzw, "q_xyzw", (4,))
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def q_xyzw_from_q_wxyz(q_wxyz: ArrayLike) -> FloatArray:
    """Reorder scalar-first quaternions to scalar-last (ROS, TUM); values are not changed.

    Parameters
    ----------
    q_wxyz : (..., 4) array_like

    Returns
    -------
    q_xyzw : (..., 4) ndarray of float64
    """
    q = as_float_array(q_wxyz, "q_wxyz", (4,))
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def q_wxyz_conjugate(q_wxyz: ArrayLike) -> FloatArray:
    """The conjugate ``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion.

    Parameters
    ----------
    q_wxyz : (..., 4) array_like

    Returns
    -------
    (..., 4) ndarray of float64
    """
    q = as_float_array(q_wxyz, "q_wxyz", (4,))
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def q_wxyz_multiply(q1_wxyz: ArrayLike, q2_wxyz: ArrayLike) -> FloatArray:
    """Hamilton product ``q1 * q2``, so that ``R(q1 * q2) == R(q1) @ R(q2)``.

    Parameters
    ----------
    q1_wxyz, q2_wxyz : (..., 4) array_like
        Broadcast against each other.

    Returns
    -------
    (..., 4) ndarray of float64
        Not normalised or sign-fixed (use :func:`q_wxyz_canonical`).
    """
    a = as_float_array(q1_wxyz, "q1_wxyz", (4,))
    b = as_float_array(q2_wxyz, "q2_wxyz", (4,))
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def R_from_q_wxyz(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrices of quaternions (scalar first).

    Parameters
    ----------
    q_wxyz : (..., 4) array_like
        Non-zero quaternions; they are normalised first, so values printed with few digits
        are fine.

    Returns
    -------
    R : (..., 3, 3) ndarray of float64

    Raises
    ------
    ShapeError
        For a wrong shape, non-finite values or a zero quaternion.

    Examples
    --------
    >>> R_from_q_wxyz([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]).round(12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    q = _unit_quaternion(q_wxyz, "q_wxyz")
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.stack(
        [
            np.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], -1),
            np.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], -1),
            np.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], -1),
        ],
        -2,
    )


def _q_wxyz_from_R_unchecked(R: FloatArray) -> FloatArray:
    # Shepperd's method: of the four expressions 4 q_k q (k = w, x, y, z), use the one whose
    # k is the largest of (trace, R00, R11, R22); it is far from zero, so normalising it is
    # accurate everywhere (near 0 and near pi alike) and there is no division.
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    cand = np.stack(
        [
            np.stack([1 + tr, r21 - r12, r02 - r20, r10 - r01], -1),
            np.stack([r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20], -1),
            np.stack([r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21], -1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22], -1),
        ],
        -2,
    )
    pick = np.argmax(np.stack([tr, r00, r11, r22], -1), axis=-1)
    q = np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    return q_wxyz_canonical(q)


def q_wxyz_from_R(R: ArrayLike, *, atol: float = ROTATION_ATOL) -> FloatArray:
    """Unit quaternions (scalar first, ``w >= 0``) of rotation matrices.

    Parameters
    ----------
    R : (..., 3, 3) array_like
        Rotation matrices (checked with ``atol``).

    Returns
    -------
    q_wxyz : (..., 4) ndarray of float64

    Raises
    ------
    ShapeError
        If ``R`` is not a rotation matrix (stack).

    Examples
    --------
    >>> q_wxyz_from_R(np.diag([1.0, -1.0, -1.0])).tolist()  # half a turn about x
    [0.0, 1.0, 0.0, 0.0]
    """
    return _q_wxyz_from_R_unchecked(check_rotation(R, "R", batch=True, atol=atol))


# --------------------------------------------------------------------------- axis-angle
def R_from_rotvec(rotvec: ArrayLike) -> FloatArray:
    """Rotation matrices of rotation vectors (Rodrigues' formula).

    Parameters
    ----------
    rotvec : (..., 3) array_like, radians
        Axis times angle; any norm.

    Returns
    -------
    R : (..., 3, 3) ndarray of float64
        ``I + sin(t)/t K + (1 - cos t)/t^2 K^2`` with ``K = skew(rotvec)``, the coefficients
        written with ``sinc`` so they stay exact as ``t -> 0``.

    Examples
    --------
    >>> R_from_rotvec([0.0, 0.0, np.pi / 2]).round(12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    r = as_float_array(rotvec, "rotvec", (3,))
    t = np.linalg.norm(r, axis=-1)
    a = np.sinc(t / np.pi)  # sin(t) / t
    b = 0.5 * np.sinc(t / (2 * np.pi)) ** 2  # (1 - cos t) / t^2 = 2 sin^2(t/2) / t^2
    K = skew(r)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _rotvec_from_q(q: FloatArray) -> FloatArray:
    # q is unit with w >= 0, so the angle 2 atan2(|v|, w) is in [0, pi] and accurate at
    # both ends; for a tiny |v| the factor angle / |v| is replaced by its series.
    v = q[..., 1:]
    w = q[..., 0]
    n = np.linalg.norm(v, axis=-1)
    small = n < _SMALL
    n_safe = np.where(small, 1.0, n)
    w_safe = np.where(small, w, 1.0)
    factor = np.where(
        small,
        2.0 / w_safe * (1.0 - n**2 / (3.0 * w_safe**2)),
        2.0 * np.arctan2(n, w) / n_safe,
    )
    return v * factor[..., None]


def rotvec_from_R(R: ArrayLike, *, atol: float = ROTATION_ATOL) -> FloatArray:
    """Rotation vectors of rotation matrices, with angles in ``[0, pi]``.

    Stable near 0 and near pi (it goes through :func:`q_wxyz_from_R`). At exactly pi the
    two opposite vectors describe the same rotation; the one of the canonical quaternion is
    returned.

    Parameters
    ----------
    R : (..., 3, 3) array_like
        Rotation matrices (checked with ``atol``).

    Returns
    -------
    rotvec : (..., 3) ndarray of float64, radians
    """
    return _rotvec_from_q(q_wxyz_from_R(R, atol=atol))


def R_about_axis(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """Rotation by ``angle`` about ``axis`` (right-handed).

    Parameters
    ----------
    axis : (..., 3) array_like
        Rotation axes; normalised here, must not be zero.
    angle : (...) array_like, radians
        Broadcast against the leading dimensions of ``axis``.

    Returns
    -------
    R : (..., 3, 3) ndarray of float64

    Raises
    ------
    ShapeError
        For a wrong shape, non-finite values or a zero axis.
    """
    ax = as_float_array(axis, "axis", (3,))
    n = np.linalg.norm(ax, axis=-1)
    bad = n < 1e-12
    if np.any(bad):
        msg = f"axis: zero vector{_first_bad(bad)}, no rotation axis"
        raise ShapeError(msg)
    ang = as_float_array(angle, "angle", ())
    return R_from_rotvec(ax / n[..., None] * ang[..., None])


def rotation_angle(R: ArrayLike, *, atol: float = ROTATION_ATOL) -> FloatArray:
    """The angle of each rotation, in ``[0, pi]`` radians.

    Computed as ``atan2(|vee(R - R^T)| / 2, (trace(R) - 1) / 2)``, accurate for small and
    large angles alike (``arccos`` of the trace loses half the digits near 0).

    Parameters
    ----------
    R : (..., 3, 3) array_like
        Rotation matrices (checked with ``atol``).

    Returns
    -------
    angle : (...) ndarray of float64, radians
    """
    arr = check_rotation(R, "R", batch=True, atol=atol)
    s = np.stack(
        [
            arr[..., 2, 1] - arr[..., 1, 2],
            arr[..., 0, 2] - arr[..., 2, 0],
            arr[..., 1, 0] - arr[..., 0, 1],
        ],
        -1,
    )
    sin_t = 0.5 * np.linalg.norm(s, axis=-1)
    cos_t = 0.5 * (np.trace(arr, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin_t, cos_t)


# --------------------------------------------------------------------------- roll-pitch-yaw
def R_from_rpy(rpy: ArrayLike) -> FloatArray:
    """Rotation matrices of fixed-axis roll, pitch, yaw (URDF): ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    rpy : (..., 3) array_like, radians
        ``(roll, pitch, yaw)``.

    Returns
    -------
    R : (..., 3, 3) ndarray of float64
    """
    a = as_float_array(rpy, "rpy", (3,))
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def rpy_from_R(R: ArrayLike, *, atol: float = ROTATION_ATOL) -> FloatArray:
    """Fixed-axis roll, pitch, yaw (URDF) of rotation matrices; inverse of :func:`R_from_rpy`.

    Parameters
    ----------
    R : (..., 3, 3) array_like
        Rotation matrices (checked with ``atol``).

    Returns
    -------
    rpy : (..., 3) ndarray of float64, radians
        roll and yaw in ``(-pi, pi]``, pitch in ``[-pi/2, pi/2]``. At gimbal lock
        (``|pitch| = pi/2``) roll is set to 0 and the whole rotation about z goes into yaw.
    """
    arr = check_rotation(R, "R", batch=True, atol=atol)
    cp = np.hypot(arr[..., 0, 0], arr[..., 1, 0])
    pitch = np.arctan2(-arr[..., 2, 0], cp)
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(arr[..., 2, 1], arr[..., 2, 2]))
    yaw = np.where(
        lock,
        np.arctan2(-arr[..., 0, 1], arr[..., 1, 1]),
        np.arctan2(arr[..., 1, 0], arr[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], -1)
