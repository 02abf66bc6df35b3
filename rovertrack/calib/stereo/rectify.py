"""Rectification of a camera pair: two CAHV models with aligned rows, and the remap to them.

:func:`rectify_pair` finds the rectified models (same orientation and camera matrix, the
original centres) and the field of view they keep (``fov="inside"`` or ``"all"``);
:class:`RectifiedPair` holds them with the remap tables and moves rigidly with both cameras.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.image_edge import edge_pixels
from rovertrack.errors import CalibrationError, ShapeError

__all__ = ["RectifiedPair", "rectify_pair"]

# A nominal range of infinity is evaluated at this distance, metres: for an entrance pupil that
# moves by a centimetre (CAHVORE) the direction error is below 1e-9 rad.
_FAR_M = 1e7
# Camera centres closer than this (metres) are no stereo pair.
_MIN_BASELINE_M = 1e-6
# The baseline must make at least asin(0.25) ~ 14.5 deg with the mean viewing direction.
_MIN_SIN_BASELINE_AXIS = 0.25
# fov="inside" keeps the remap tables this far (px) inside the original pixel centres, so that
# rounding (float64 -> float32 tables) never puts an entry past the border.
_EDGE_MARGIN_PX = 1e-6
# Remap tables are computed in chunks of this many pixels to bound the memory of the projection.
_CHUNK = 1 << 18

Which = Literal["left", "right"]
Fov = Literal["inside", "all"]


# --------------------------------------------------------------------------- helpers
def _centre_and_axis(model: CameraModel, name: str) -> tuple[FloatArray, FloatArray]:
    """Camera centre and unit optical axis of ``model`` in its frame.

    JPL models have ``c`` and ``a``; a pinhole model has ``T_frame_from_cam``; any other model
    gives the ray of its central pixel.
    """
    c: Any = getattr(model, "c", None)
    a: Any = getattr(model, "a", None)
    if c is None or a is None:
        T = getattr(model, "T_frame_from_cam", None)
        if T is not None:
            Tm = np.asarray(T, dtype=np.float64)
            c, a = Tm[:3, 3], Tm[:3, 2]
        else:
            o, d = model.unproject([(model.width - 1) / 2.0, (model.height - 1) / 2.0])
            c, a = o, d
    c = np.asarray(c, dtype=np.float64).reshape(3)
    a = np.asarray(a, dtype=np.float64).reshape(3)
    na = float(np.linalg.norm(a))
    if not (np.all(np.isfinite(c)) and np.isfinite(na) and na > 0):
        msg = f"{name}: no finite camera centre and optical axis (got C={c}, A={a})"
        raise CalibrationError(msg)
    return c, a / na


def _rect_points(R: FloatArray, c: FloatArray, xy: FloatArray, range_m: float) -> FloatArray:
    """Points at ``range_m`` along the rays of normalised rectified coordinates ``xy`` (N, 2)."""
    d = np.column_stack([xy, np.ones(len(xy))]) @ R.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = _FAR_M if np.isinf(range_m) else range_m
    return c + r * d


def _in_image(model: CameraModel, points: FloatArray) -> NDArray[np.bool_]:
    """True where ``points`` project inside ``model``'s pixel centres, less a margin."""
    uv = model.project(points)
    m = _EDGE_MARGIN_PX
    with np.errstate(invalid="ignore"):
        return (
            (uv[:, 0] >= m)
            & (uv[:, 0] <= model.width - 1.0 - m)
            & (uv[:, 1] >= m)
            & (uv[:, 1] <= model.height - 1.0 - m)
        )


def _border_xy(model: CameraModel, R: FloatArray, c: FloatArray, range_m: float) -> FloatArray:
    """Normalised rectified coordinates ``(x, y)`` of ``model``'s border pixels, (N, 2).

    Rays that do not point forward (or do not unproject) give ``inf``.
    """
    o, d = model.unproject(edge_pixels(model.width, model.height))
    r = _FAR_M if np.isinf(range_m) else range_m
    q = (o + r * d - c) @ R  # rectified-frame coordinates
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = q[:, :2] / q[:, 2:3]
    xy[~(q[:, 2] > 0) | ~np.all(np.isfinite(xy), axis=1)] = np.inf
    return np.asarray(xy, dtype=np.float64)


def _chebyshev_scales(xy: FloatArray, half: FloatArray, centre: FloatArray) -> FloatArray:
    """Scale ``1/f`` at which each border point ``xy`` (N, 2) meets the rectified image border.

    The rectified pixel-centre rectangle at scale ``a`` centred on ``centre`` spans
    ``|x - x0| <= a cx, |y - y0| <= a cy`` in normalised coordinates; a border pixel at
    ``(x, y)`` lies on it for ``a = max(|x - x0| / cx, |y - y0| / cy)``.
    """
    with np.errstate(invalid="ignore"):
        s = np.max(np.abs(xy - centre) / half, axis=1)
    s[~np.isfinite(s)] = np.inf
    return np.asarray(s, dtype=np.float64)


def _view_centre(
    originals: tuple[CameraModel, CameraModel],
    centres: tuple[FloatArray, FloatArray],
    R: FloatArray,
    fov: str,
    range_m: float,
) -> FloatArray:
    """Normalised rectified coordinates ``(x0, y0)`` of the rectified image's centre pixel.

    ``(0, 0)`` (the rectified optical axis, the mean of the two axes) when both original images
    see it, so that the principal point is the image centre. Otherwise (a tile or subframe whose
    principal point lies outside the delivered image) the middle of what the images see: for
    ``"inside"`` the mean of the two images' centre-pixel rays, for ``"all"`` the middle of the
    box that holds both images' borders. The orientation stays (the rectified image plane
    parallel to the mean sensor plane), so a tile is rectified as a crop of its full frame:
    turning the plane towards the tile instead keystones it (the Mars 2020 left Navcam tile
    then keeps a 25 % smaller field of view).
    """
    axis_seen = all(
        bool(_in_image(m, _rect_points(R, c, np.zeros((1, 2)), range_m))[0])
        for m, c in zip(originals, centres, strict=True)
    )
    if axis_seen:
        return np.zeros(2)
    if fov == "all":
        xy = np.concatenate(
            [_border_xy(m, R, c, range_m) for m, c in zip(originals, centres, strict=True)]
        )
        if not np.all(np.isfinite(xy)):
            return np.zeros(2)  # _fit_inverse_focal says why no pinhole image holds it
        return np.asarray(0.5 * (xy.min(axis=0) + xy.max(axis=0)), dtype=np.float64)
    r = _FAR_M if np.isinf(range_m) else range_m
    mean = np.zeros(3)
    for m, c in zip(originals, centres, strict=True):
        o, d = m.unproject([(m.width - 1) / 2.0, (m.height - 1) / 2.0])
        q = (np.asarray(o) + r * np.asarray(d) - c) @ R
        if not (np.all(np.isfinite(q)) and q[2] > 0):
            msg = (
                "rectify_pair: the centre pixel of an original image does not look forward "
                "along the rectified axis; the cameras share no field of view"
            )
            raise CalibrationError(msg)
        mean += q / np.linalg.norm(q)
    return np.asarray(mean[:2] / mean[2], dtype=np.float64)


def _fit_inverse_focal(
    originals: tuple[CameraModel, CameraModel],
    centres: tuple[FloatArray, FloatArray],
    R: FloatArray,
    width: int,
    height: int,
    fov: str,
    range_m: float,
    centre: FloatArray,
) -> float:
    """``1 / focal_px`` of the rectified pair for ``fov`` ("inside" or "all").

    ``centre`` is the normalised rectified ``(x0, y0)`` of the rectified image's centre pixel.
    """
    half = np.array([max((width - 1) / 2.0, 0.5), max((height - 1) / 2.0, 0.5)])
    scales = [
        _chebyshev_scales(_border_xy(m, R, c, range_m), half, centre)
        for m, c in zip(originals, centres, strict=True)
    ]
    if fov == "all":
        a_out = max(float(np.max(s)) for s in scales)
        if not np.isfinite(a_out):
            msg = (
                "fov='all': an original image reaches 90 deg or more from the rectified "
                "axis; no pinhole image can hold it (use fov='inside')"
            )
            raise CalibrationError(msg)
        return a_out

    # "inside": the largest rectified image whose border pixels all map inside both originals.
    # The first guess from the original borders is refined by bisection on the exact test.
    border = edge_pixels(width, height) - np.array([(width - 1) / 2.0, (height - 1) / 2.0])

    def fits(a: float) -> bool:
        return all(
            bool(np.all(_in_image(m, _rect_points(R, c, border * a + centre, range_m))))
            for m, c in zip(originals, centres, strict=True)
        )

    a0 = min(float(np.min(s)) for s in scales)
    if not np.isfinite(a0) or a0 <= 0:
        a0 = 1.0 / max(width, height)
    lo, hi = 0.5 * a0, 1.01 * a0
    for _ in range(40):
        if fits(lo):
            break
        lo *= 0.5
    else:
        msg = (
            "rectify_pair: the rectified image's centre (the mean optical axis, or the middle "
            "of what the images see) falls outside an original image; the cameras share no "
            "field of view"
        )
        raise CalibrationError(msg)
    for _ in range(20):
        if not fits(hi):
            break
        lo, hi = hi, 2.0 * hi
    for _ in range(52):
        mid = 0.5 * (lo + hi)
        if fits(mid):
            lo = mid
        else:
            hi = mid
    return lo


# --------------------------------------------------------------------------- rectification
@dataclass(frozen=True, eq=False, repr=False)
class RectifiedPair:
    """A rectified stereo pair: two CAHV models with aligned rows, and the remap to them.

    Attributes
    ----------
    left, right : CAHV
        Rectified models: same orientation and camera matrix, the original centres.
    original_left, original_right : CameraModel
        The models the pair was rectified from.
    baseline_m : float
        Distance between the camera centres, metres.
    focal_px : float
        Focal length of both rectified models, pixels.
    T_frame_from_rect : (4, 4) ndarray of float64
        Pose of the rectified left camera (x along the baseline, y down, z forward, origin at
        the left centre) in the models' frame.
    nominal_range_m : float
        Range along the rectified rays at which a non-central original model (CAHVORE) is
        evaluated for the remap tables; ``inf`` for directions only. Central models do not
        depend on it.
    principal_point_px : (float, float) or None
        ``(cx, cy)`` of both rectified models, pixels; None for the image centre
        (:attr:`principal_point` resolves it).
    """

    left: CAHV
    right: CAHV
    original_left: CameraModel
    original_right: CameraModel
    baseline_m: float
    focal_px: float
    T_frame_from_rect: FloatArray
    nominal_range_m: float = np.inf
    principal_point_px: tuple[float, float] | None = None
    _tables: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]] = field(
        default_factory=dict, init=False, repr=False
    )

    @property
    def frame(self) -> str | None:
        """Reference frame of the models."""
        return self.left.frame

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the rectified images, pixels."""
        return self.left.image_size

    @property
    def principal_point(self) -> tuple[float, float]:
        """``(cx, cy)`` of the rectified models, pixels: the pixel of the rectified optical axis.

        The image centre ``((W - 1) / 2, (H - 1) / 2)`` unless the originals do not both see
        the mean optical axis (tiles, subframes): normalised rectified coordinates of a pixel
        are ``((u - cx) / f, (v - cy) / f)``.
        """
        if self.principal_point_px is not None:
            return self.principal_point_px
        w, h = self.image_size
        return ((w - 1) / 2.0, (h - 1) / 2.0)

    def remap_tables(
        self, which: Which = "left"
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Tables for ``cv2.remap`` from an original image to its rectified image.

        For each rectified pixel, its ray from the rectified model is projected by the original
        model (which applies the distortion). The original is evaluated at the point
        ``nominal_range_m`` along the ray from the camera centre (for central models any range
        gives the same table).

        Parameters
        ----------
        which : {"left", "right"}

        Returns
        -------
        map_x, map_y : (H, W) ndarray of float32, read-only
            Original ``u`` and ``v`` of each rectified pixel; NaN where the ray does not project
            (``cv2.remap`` then writes its border value there).
        """
        if which not in ("left", "right"):
            msg = f"which: expected 'left' or 'right', got {which!r}"
            raise ValueError(msg)
        cached = self._tables.get(which)
        if cached is not None:
            return cached
        rect, orig = (
            (self.left, self.original_left)
            if which == "left"
            else (self.right, self.original_right)
        )
        R = self.T_frame_from_rect[:3, :3]
        w, h = rect.width, rect.height
        xy = (rect.pixel_grid() - np.array(self.principal_point)) / self.focal_px
        uv = np.empty((len(xy), 2))
        for i in range(0, len(xy), _CHUNK):
            pts = _rect_points(R, rect.c, xy[i : i + _CHUNK], self.nominal_range_m)
            uv[i : i + _CHUNK] = orig.project(pts)
        map_x = uv[:, 0].astype(np.float32).reshape(h, w)
        map_y = uv[:, 1].astype(np.float32).reshape(h, w)
        map_x.setflags(write=False)
        map_y.setflags(write=False)
        self._tables[which] = (map_x, map_y)
        return map_x, map_y

    def rectify_images(
        self,
        img_left: NDArray[Any],
        img_right: NDArray[Any],
        *,
        interpolation: int | None = None,
        border_value: float = 0.0,
    ) -> tuple[NDArray[Any], NDArray[Any]]:
        """Resample both original images into the rectified geometry.

        Parameters
        ----------
        img_left, img_right : (H, W) or (H, W, C) ndarray
            Original images, of the original models' sizes; any dtype ``cv2.remap`` takes.
        interpolation : int, optional
            An OpenCV interpolation flag; ``cv2.INTER_LINEAR`` by default.
        border_value : float
            Value of rectified pixels that see nothing of the original image.

        Returns
        -------
        rect_left, rect_right : ndarray
            Rectified images of shape ``(H, W[, C])`` (the rectified size), same dtype.
        """
        import cv2  # imported here: the camera models do not need OpenCV

        flag = cv2.INTER_LINEAR if interpolation is None else interpolation
        out = []
        for name, img, orig in (
            ("img_left", img_left, self.original_left),
            ("img_right", img_right, self.original_right),
        ):
            arr = np.asarray(img)
            if arr.ndim not in (2, 3) or arr.shape[:2] != (orig.height, orig.width):
                msg = (
                    f"{name}: expected an image of shape ({orig.height}, {orig.width}[, C]), "
                    f"got {arr.shape}"
                )
                raise ShapeError(msg)
            map_x, map_y = self.remap_tables("left" if name == "img_left" else "right")
            out.append(
                cv2.remap(
                    arr,
                    map_x,
                    map_y,
                    flag,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=border_value,
                )
            )
        return out[0], out[1]

    def moved(
        self, T_new_from_old: FloatArray, original_left: CameraModel, original_right: CameraModel
    ) -> RectifiedPair:
        """The same rectification for the pair moved rigidly by ``T_new_from_old``.

        ``original_left`` and ``original_right`` are the moved originals (what the pair is now
        rectified from). Rectification commutes with a rigid motion of both cameras: the
        rectified models move with them, the focal length, baseline and remap tables (pixel
        to pixel) do not change, and the tables are shared.
        """
        T = np.asarray(T_new_from_old, dtype=np.float64)
        frame = original_left.frame
        T_rect = T @ self.T_frame_from_rect
        T_rect.setflags(write=False)
        out = RectifiedPair(
            left=self.left.transformed(T, frame=frame),
            right=self.right.transformed(T, frame=frame),
            original_left=original_left,
            original_right=original_right,
            baseline_m=self.baseline_m,
            focal_px=self.focal_px,
            T_frame_from_rect=T_rect,
            nominal_range_m=self.nominal_range_m,
            principal_point_px=self.principal_point_px,
        )
        object.__setattr__(out, "_tables", self._tables)
        return out

    def __repr__(self) -> str:
        w, h = self.image_size
        return (
            f"<RectifiedPair {w}x{h} baseline={self.baseline_m:.4g} m "
            f"focal={self.focal_px:.6g} px frame={self.frame!r}>"
        )


def rectify_pair(
    left: CameraModel,
    right: CameraModel,
    *,
    width: int | None = None,
    height: int | None = None,
    fov: Fov = "inside",
    nominal_range_m: float = np.inf,
) -> RectifiedPair:
    """Rectify a stereo pair: two CAHV models whose image rows are aligned.

    The common orientation has x along the baseline ``C_right - C_left``, z the mean of the two
    optical axes made perpendicular to x, and ``y = z x x``. Both models get the camera matrix
    ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` and keep their centres. The principal point
    ``(cx, cy)`` is the image centre ``((W-1)/2, (H-1)/2)`` when both original images see the
    rectified axis. When one does not (a tile or a subframe of a larger sensor, whose principal
    point lies outside the delivered image, as Mars 2020 Navcam tiles), the rectified image is
    centred on what the images see instead (on the mean of their centre pixels' rays for
    ``"inside"``, in the middle of their borders for ``"all"``) and the principal point lies
    off its centre, possibly outside it (:attr:`RectifiedPair.principal_point`).

    Parameters
    ----------
    left, right : CameraModel
        Any two models (CAHV, CAHVOR, CAHVORE, pinhole) in the same frame.
    width, height : int, optional
        Size of the rectified images; the left original's size by default.
    fov : {"inside", "all"}
        ``"inside"``: the widest field of view (smallest focal length) such that every
        rectified pixel centre of both images maps inside the original pixel centres
        (``0 <= u <= W-1``, ``0 <= v <= H-1``), so no rectified pixel lacks data and bilinear
        interpolation never reads past the border. ``"all"``: the smallest field of view
        that holds every pixel of both originals (impossible beyond 90 deg off-axis).
    nominal_range_m : float
        Range along the rectified rays at which non-central models are evaluated (for the
        field of view and the remap tables); ``inf`` (default) uses directions only.

    Returns
    -------
    RectifiedPair

    Raises
    ------
    CalibrationError
        If the models are in different frames, the baseline is (nearly) zero, the optical axes
        are 90 deg or more apart, the baseline is within ~15 deg of the viewing direction, or the
        cameras share no field of view.

    Examples
    --------
    >>> K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    >>> T = np.eye(4); T[0, 3] = 0.2
    >>> pair = rectify_pair(CAHV.from_intrinsics(K, np.eye(4), width=640, height=480),
    ...                     CAHV.from_intrinsics(K, T, width=640, height=480))
    >>> round(pair.baseline_m, 6), round(pair.focal_px, 3)
    (0.2, 500.0)
    """
    if fov not in ("inside", "all"):
        msg = f"fov: expected 'inside' or 'all', got {fov!r}"
        raise ValueError(msg)
    if not (nominal_range_m > 0):
        msg = f"nominal_range_m: expected a positive range in metres or inf, got {nominal_range_m}"
        raise ValueError(msg)
    if left.frame != right.frame:
        msg = f"rectify_pair: models in different frames ({left.frame!r} and {right.frame!r})"
        raise CalibrationError(msg)
    c_l, a_l = _centre_and_axis(left, "left")
    c_r, a_r = _centre_and_axis(right, "right")
    b = c_r - c_l
    baseline = float(np.linalg.norm(b))
    if baseline < _MIN_BASELINE_M:
        msg = f"rectify_pair: baseline {baseline:.3g} m is (nearly) zero; no stereo pair"
        raise CalibrationError(msg)
    cos_axes = float(np.dot(a_l, a_r))
    if cos_axes <= 0.0:
        angle = np.degrees(np.arccos(np.clip(cos_axes, -1.0, 1.0)))
        msg = f"rectify_pair: optical axes are {angle:.1f} deg apart (at most 90 deg allowed)"
        raise CalibrationError(msg)
    x = b / baseline
    z_mean = (a_l + a_r) / np.linalg.norm(a_l + a_r)
    z = z_mean - np.dot(z_mean, x) * x
    nz = float(np.linalg.norm(z))
    if nz < _MIN_SIN_BASELINE_AXIS:
        angle = np.degrees(np.arcsin(min(nz, 1.0)))
        msg = (
            f"rectify_pair: the baseline is {angle:.1f} deg from the viewing direction "
            f"(at least {np.degrees(np.arcsin(_MIN_SIN_BASELINE_AXIS)):.1f} deg needed)"
        )
        raise CalibrationError(msg)
    z /= nz
    R = np.column_stack([x, np.cross(z, x), z])

    w = left.width if width is None else width
    h = left.height if height is None else height
    if not (
        isinstance(w, int | np.integer) and isinstance(h, int | np.integer) and w > 0 and h > 0
    ):
        msg = f"rectify_pair: image size: expected two positive integers, got {w!r} x {h!r}"
        raise CalibrationError(msg)
    w, h = int(w), int(h)

    centre = _view_centre((left, right), (c_l, c_r), R, fov, nominal_range_m)
    a = _fit_inverse_focal((left, right), (c_l, c_r), R, w, h, fov, nominal_range_m, centre)
    f = 1.0 / a
    # the centre pixel sees normalised (x0, y0): cx = (W-1)/2 - x0 f (exactly the centre at 0)
    cx, cy = (w - 1) / 2.0 - float(centre[0]) * f, (h - 1) / 2.0 - float(centre[1]) * f
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    T_l = np.eye(4)
    T_l[:3, :3], T_l[:3, 3] = R, c_l
    T_r = T_l.copy()
    T_r[:3, 3] = c_r
    T_l.setflags(write=False)
    return RectifiedPair(
        left=CAHV.from_intrinsics(K, T_l, width=w, height=h, frame=left.frame),
        right=CAHV.from_intrinsics(K, T_r, width=w, height=h, frame=left.frame),
        original_left=left,
        original_right=right,
        baseline_m=baseline,
        focal_px=f,
        T_frame_from_rect=T_l,
        nominal_range_m=float(nominal_range_m),
        principal_point_px=None if not np.any(centre) else (cx, cy),
    )
