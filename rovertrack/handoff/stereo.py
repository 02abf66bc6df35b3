"""Dense stereo of a camera pair: a coloured point cloud in the pair's frame.

:func:`dense_stereo` rectifies both images (:func:`~rovertrack.calib.stereo.rectify_pair`;
only the rectified rows and columns of a region of interest are resampled, so a handoff does
not pay for the whole frame), runs OpenCV's semi-global matcher (``StereoSGBM``, mode
``SGBM_3WAY``) on them and turns the disparities into 3D points with
:func:`sgbm_disparity` and the rectified geometry (``z = f B / d``).

Filtering: SGBM's own left-right consistency check (``disp12MaxDiff``: the disparity of the
right image is computed from the same cost volume and a left pixel whose right match points
back farther than ``lr_max_diff_px`` is invalid), its uniqueness ratio, and its speckle filter
(connected regions of fewer than ``speckle_window_px`` pixels whose disparity varies by at most
``speckle_range_px`` are removed). Sub-pixel: SGBM fits a parabola to the costs around the best
disparity and returns 1/16 px steps; a further refinement (e.g. a 1-D Lucas-Kanade on each
row) was not added: on the Middlebury motorcycle pair the handoff lands within 1 px with
SGBM's disparities already (``tests/handoff/test_middlebury.py``), and the template match of
the handoff averages the per-pixel disparity noise over hundreds of pixels.

Failures are values: :class:`StereoCloud` has a ``status`` and a ``reason``
(``"no_overlap"``: the region of interest sees nothing of the rectified pair;
``"all_invalid_disparity"``: no pixel passed the filters), and
:meth:`StereoCloud.target_point` says when the target's disparity disagrees with its
neighbourhood (:func:`disparity_support`): SGBM fattens a near surface over the far one beside
it in patches that pass its own left-right check, and a target placed by such a patch lands
its template's texture pixels off in the synthetic view (one Middlebury target 9 px off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.stereo import RectifiedPair, rectify_pair
from rovertrack.errors import ShapeError
from rovertrack.handoff.disparity import (
    MIN_DISPARITY_SUPPORT,
    disparity_support,
    plane_disparity,
)

__all__ = [
    "MIN_DISPARITY_SUPPORT",
    "StereoCloud",
    "StereoParams",
    "dense_stereo",
    "disparity_support",
    "plane_disparity",
    "sgbm_disparity",
]

StereoStatus = Literal["ok", "failed"]

# Rays of central models are evaluated this far out (metres) to find their original pixel.
_FAR_M = 1e7
# The neighbourhood of a target's disparity support, rectified pixels.
_SUPPORT_RADIUS_PX = 6.0


@dataclass(frozen=True)
class StereoParams:
    """Parameters of :func:`dense_stereo`; ``None`` means "derived" (see :meth:`resolved`).

    Attributes
    ----------
    min_depth_m : float
        Nearest depth (along the rectified axis, metres) to match: it sets the largest
        disparity ``f B / min_depth_m``. Default 0.3 m (a hazard camera sees the ground from
        0.5 m; a mast camera the ground from ~1 m).
    max_depth_m : float
        Farthest depth to match (``inf``: disparities down to 0). Farther surfaces get wrong
        or no disparities; they are behind everything that matters for a handoff.
    block_size : int or None
        SGBM's matching block (odd). Default: 5 px for images up to 640 px wide, 7 px beyond
        (the same patch of scene at the two resolutions of the rig).
    p1, p2 : int or None
        SGBM's smoothness penalties for disparity changes of 1 and of more than 1; default
        ``8 * block_size**2`` and ``32 * block_size**2`` (OpenCV's recommendation).
    uniqueness_pct : int
        The best cost must beat the second best by this percentage (default 10).
    lr_max_diff_px : int
        Left-right consistency tolerance, pixels (``disp12MaxDiff``; < 0 disables it).
    speckle_window_px : int or None
        Largest speckle region removed, pixels; default ``(width / 10)**2 / 10``
        (100 px at 1024 px wide). 0 disables the filter.
    speckle_range_px : int
        Largest disparity variation inside a speckle region, pixels (default 2).
    roi_half_px : int or None
        Half size of the square region of interest around ``centre`` (left original
        pixels) when one is given to :func:`dense_stereo`; ``None``: the whole image.
    stretch_percentiles : (float, float)
        The images are mapped to 8 bits (SGBM's input) by stretching these percentiles of the
        left region to 0 and 255 (both images with the same map).
    """

    min_depth_m: float = 0.3
    max_depth_m: float = math.inf
    block_size: int | None = None
    p1: int | None = None
    p2: int | None = None
    uniqueness_pct: int = 10
    lr_max_diff_px: int = 1
    speckle_window_px: int | None = None
    speckle_range_px: int = 2
    roi_half_px: int | None = 128
    stretch_percentiles: tuple[float, float] = (0.5, 99.5)

    def __post_init__(self) -> None:
        if not (self.min_depth_m > 0 and self.max_depth_m > self.min_depth_m):
            msg = (
                f"StereoParams: expected 0 < min_depth_m < max_depth_m, got "
                f"{self.min_depth_m} and {self.max_depth_m}"
            )
            raise ValueError(msg)
        if self.block_size is not None and (self.block_size < 1 or self.block_size % 2 == 0):
            msg = f"StereoParams.block_size: expected an odd integer >= 1, got {self.block_size}"
            raise ValueError(msg)
        if self.roi_half_px is not None and self.roi_half_px < 8:
            msg = f"StereoParams.roi_half_px: expected None or >= 8 px, got {self.roi_half_px}"
            raise ValueError(msg)

    def resolved(self, focal_px: float, baseline_m: float, width: int) -> dict[str, int]:
        """Concrete SGBM settings for a rectified pair.

        Returns
        -------
        dict
            ``min_disparity``, ``num_disparities`` (a multiple of 16), ``block_size``,
            ``p1``, ``p2``, ``speckle_window``.

        Examples
        --------
        >>> s = StereoParams(min_depth_m=1.0, max_depth_m=4.0).resolved(1000.0, 0.2, 1024)
        >>> s["min_disparity"], s["num_disparities"], s["block_size"], s["p1"]
        (49, 160, 7, 392)
        """
        fb = focal_px * baseline_m
        d_max = math.ceil(fb / self.min_depth_m) + 1
        d_min = 0 if not math.isfinite(self.max_depth_m) else int(fb / self.max_depth_m) - 1
        d_min = max(d_min, 0)
        num = int(16 * math.ceil(max(d_max - d_min, 16) / 16))
        bs = self.block_size if self.block_size is not None else (5 if width <= 640 else 7)
        sw = self.speckle_window_px
        if sw is None:
            sw = round((width / 10.0) ** 2 / 10.0)
        return {
            "min_disparity": d_min,
            "num_disparities": num,
            "block_size": bs,
            "p1": self.p1 if self.p1 is not None else 8 * bs * bs,
            "p2": self.p2 if self.p2 is not None else 32 * bs * bs,
            "speckle_window": sw,
        }


@dataclass(frozen=True, eq=False)
class StereoCloud:
    """The 3D points of a region of the left image of a stereo pair.

    One entry per rectified pixel of the region (valid or not).

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        ``""`` when ok; ``"no_overlap"`` or ``"all_invalid_disparity"``.
    points : (N, 3) ndarray of float64, metres in the models' frame
        NaN where not ``valid``.
    intensities : (N,) ndarray of float32
        The left image at each point (bilinear, image units).
    pixels_left : (N, 2) ndarray of float64
        Each point's pixel ``(u, v)`` in the ORIGINAL left image.
    valid : (N,) ndarray of bool
        The disparity passed the filters and the pixel sees the original left image.
    disparity : (h, w) ndarray of float32, pixels
        The rectified disparity of the region (NaN where invalid).
    box : (int, int, int, int)
        The region ``(u0, v0, u1, v1)`` in rectified pixels (``u1``, ``v1`` exclusive).
    pair : RectifiedPair or None
    """

    status: StereoStatus
    reason: str
    points: FloatArray
    intensities: NDArray[np.float32]
    pixels_left: FloatArray
    valid: NDArray[np.bool_]
    disparity: NDArray[np.float32]
    box: tuple[int, int, int, int]
    pair: RectifiedPair | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True when some points are valid."""
        return self.status == "ok"

    @property
    def n_valid(self) -> int:
        """Number of valid points."""
        return int(self.valid.sum())

    def point_at(self, pixel_left: ArrayLike, *, radius_px: float = 12.0) -> FloatArray:
        """:meth:`target_point`'s point, whatever its neighbourhood says."""
        return self.target_point(pixel_left, radius_px=radius_px, min_support=0.0)[0]

    def target_point(
        self,
        pixel_left: ArrayLike,
        *,
        radius_px: float = 12.0,
        min_support: float = MIN_DISPARITY_SUPPORT,
    ) -> tuple[FloatArray, str]:
        """The cloud's 3D point under an original left pixel, from a local disparity plane.

        The disparities within ``radius_px`` (rectified pixels) of the pixel's rectified
        position are fitted by a plane ``d = a + b du + c dv`` (least squares) and the point
        is triangulated from its value there. The handoff's target must be placed by the same
        disparities that place its template's texture in the synthetic view: a separately
        triangulated target (its own 2 mm of range noise at 1.3 m) lands ~0.5 px off in a
        hazard camera ~1 m to the side.

        Its disparity must agree with its neighbourhood: at least ``min_support`` of the valid
        disparities within 6 px (:func:`disparity_support`).

        Returns
        -------
        point : (3,) ndarray of float64, metres
            NaN when fewer than 10 valid disparities lie within the radius.
        reason : str
            ``""``; ``"no_target_disparity"`` (the point is NaN); or
            ``"target_disparity_inconsistent"`` (the point is given, but must not be trusted).
        """
        nan3 = np.full(3, np.nan)
        pair = self.pair
        if pair is None or not self.ok:
            return nan3, "no_target_disparity"
        q = np.asarray(pixel_left, dtype=np.float64).reshape(2)
        o, d = pair.original_left.unproject(q)
        with np.errstate(invalid="ignore"):
            r = np.asarray(pair.left.project(np.asarray(o) + _FAR_M * np.asarray(d)))
        if not np.all(np.isfinite(r)):
            return nan3, "no_target_disparity"
        u0, v0, _, _ = self.box
        at = (r[0] - u0, r[1] - v0)
        disp = plane_disparity(self.disparity, at, radius_px=radius_px)
        if not disp > 0:
            return nan3, "no_target_disparity"
        support = disparity_support(self.disparity, at, radius_px=_SUPPORT_RADIUS_PX)
        why = "" if support >= min_support else "target_disparity_inconsistent"
        cx, cy = pair.principal_point
        z = pair.focal_px * pair.baseline_m / disp
        x = (r[0] - cx) / pair.focal_px
        y = (r[1] - cy) / pair.focal_px
        T = pair.T_frame_from_rect
        out: FloatArray = T[:3, :3] @ np.array([x * z, y * z, z]) + T[:3, 3]
        return out, why


def _failed(reason: str, pair: RectifiedPair | None) -> StereoCloud:
    return StereoCloud(
        "failed",
        reason,
        np.zeros((0, 3)),
        np.zeros(0, np.float32),
        np.zeros((0, 2)),
        np.zeros(0, np.bool_),
        np.zeros((0, 0), np.float32),
        (0, 0, 0, 0),
        pair,
    )


def _to_uint8(
    a: NDArray[np.float32], b: NDArray[np.float32], lo_hi: tuple[float, float]
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    finite = a[np.isfinite(a)]
    if finite.size == 0:
        lo, hi = 0.0, 1.0
    else:
        lo, hi = (float(x) for x in np.percentile(finite, lo_hi))
    scale = 255.0 / max(hi - lo, 1e-6)
    out = []
    for x in (a, b):
        y = np.nan_to_num((x - lo) * scale, nan=0.0)
        out.append(np.clip(np.rint(y), 0, 255).astype(np.uint8))
    return out[0], out[1]


def sgbm_disparity(
    rect_left: NDArray[Any],
    rect_right: NDArray[Any],
    *,
    min_disparity: int,
    num_disparities: int,
    block_size: int = 5,
    p1: int | None = None,
    p2: int | None = None,
    uniqueness_pct: int = 10,
    lr_max_diff_px: int = 1,
    speckle_window: int = 100,
    speckle_range_px: int = 2,
    stretch_percentiles: tuple[float, float] = (0.5, 99.5),
    pad_left: int | None = None,
) -> NDArray[np.float32]:
    """Disparity ``u_left - u_right`` of rectified images by SGBM (3-way), NaN where invalid.

    OpenCV leaves the first ``min_disparity + num_disparities`` columns without a disparity
    (their right pixel may fall off the image for some disparity); both images are padded on
    the left by ``pad_left`` black columns, cut off again afterwards, so those columns get one
    wherever their match lies inside the right image (on Middlebury Aloe, the leftmost 224
    columns had none); the pixels whose match is off the right image get a wrong one then,
    which a left-right check against the mirrored pair's disparities removes.

    Parameters
    ----------
    rect_left, rect_right : (H, W) ndarray
        Rectified images (any real dtype; NaN = no data, matched as black).
    min_disparity, num_disparities : int
        The disparities searched are ``[min, min + num)``; ``num`` a positive multiple of 16.
    block_size, p1, p2, uniqueness_pct, lr_max_diff_px, speckle_window, speckle_range_px
        See :class:`StereoParams`.
    stretch_percentiles : (float, float)
        Percentiles of the left image mapped to 0 and 255 for SGBM's 8-bit input.
    pad_left : int, optional
        Columns of padding; default ``min_disparity + num_disparities`` (0: none, for a
        caller whose images already hold that many columns left of what it needs).

    Returns
    -------
    (H, W) ndarray of float32
        Sub-pixel disparity (SGBM's 1/16 px), NaN where SGBM found none.

    Raises
    ------
    ShapeError
        For images that are not 2-D or not of one shape.
    ValueError
        For ``num_disparities`` that is not a positive multiple of 16.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> right = rng.random((64, 96)).astype(np.float32)
    >>> left = np.roll(right, 12, axis=1)
    >>> d = sgbm_disparity(left, right, min_disparity=0, num_disparities=32)
    >>> float(np.nanmedian(d[:, 40:]))
    12.0
    >>> float(np.nanmedian(d[:, 12:32]))  # the padded border: its matches are in the image
    12.0
    """
    import cv2

    a, b = np.asarray(rect_left), np.asarray(rect_right)
    if a.ndim != 2 or a.shape != b.shape:
        msg = (
            f"rect_left, rect_right: expected two 2-D images of one shape, got {a.shape}, {b.shape}"
        )
        raise ShapeError(msg)
    if num_disparities < 16 or num_disparities % 16:
        msg = f"num_disparities: expected a positive multiple of 16, got {num_disparities}"
        raise ValueError(msg)
    la, lb = _to_uint8(a.astype(np.float32), b.astype(np.float32), stretch_percentiles)
    pad = int(min_disparity) + int(num_disparities) if pad_left is None else int(pad_left)
    if pad < 0:
        msg = f"pad_left: expected a number of columns >= 0, got {pad_left}"
        raise ValueError(msg)
    if pad:
        la, lb = (np.pad(x, ((0, 0), (pad, 0))) for x in (la, lb))
    sg = cv2.StereoSGBM.create(
        minDisparity=int(min_disparity),
        numDisparities=int(num_disparities),
        blockSize=int(block_size),
        P1=int(8 * block_size**2 if p1 is None else p1),
        P2=int(32 * block_size**2 if p2 is None else p2),
        disp12MaxDiff=int(lr_max_diff_px),
        uniquenessRatio=int(uniqueness_pct),
        speckleWindowSize=int(speckle_window),
        speckleRange=int(speckle_range_px),
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = np.asarray(sg.compute(la, lb), dtype=np.int16)[:, pad:]
    d = raw.astype(np.float32) / 16.0
    invalid = raw < 16 * int(min_disparity)
    d[invalid] = np.nan
    if pad:
        la, lb = la[:, pad:], lb[:, pad:]
        reach = int(min_disparity) + int(num_disparities)
        _check_border(d, sg, la, lb, int(min_disparity), reach, pad, lr_max_diff_px)
    return d


def _check_border(
    d: NDArray[np.float32],
    sg: Any,
    la: NDArray[np.uint8],
    lb: NDArray[np.uint8],
    min_disparity: int,
    reach: int,
    pad: int,
    lr_max_diff_px: int,
) -> None:
    """Left-right check of the columns only the padding gave a disparity (in place).

    A left pixel whose true match lies off the right image (left of its first column) still
    gets a disparity once padded, a wrong one inside the image; OpenCV's own left-right check
    does not reject it. The right image's disparities of the first ``reach`` columns, from
    SGBM on the mirrored pair (the right image as reference), must give it back within
    ``max(lr_max_diff_px, 1)`` px, else it is invalid.
    """
    h, w = d.shape
    first = max(reach - pad, 0)
    last = min(reach, w)
    if first >= last:
        return
    n = min(w, 2 * reach)
    raw = np.asarray(sg.compute(lb[:, :n][:, ::-1].copy(), la[:, :n][:, ::-1].copy()))
    d_right = (raw.astype(np.float32) / 16.0)[:, ::-1]
    d_right[raw[:, ::-1] < 16 * min_disparity] = np.nan
    if n - reach < reach:  # right columns without a disparity of their own
        d_right[:, max(n - reach, 0) :] = np.nan
    block = d[:, first:last]
    u = np.arange(first, last, dtype=np.float64)[None, :]
    with np.errstate(invalid="ignore"):
        x_r = np.rint(u - block)
    ok = np.isfinite(x_r) & (x_r >= 0) & (x_r < n)
    rows = np.broadcast_to(np.arange(h)[:, None], block.shape)
    back = np.full(block.shape, np.nan, np.float32)
    back[ok] = d_right[rows[ok], x_r[ok].astype(np.int64)]
    tol = max(int(lr_max_diff_px), 1)
    with np.errstate(invalid="ignore"):
        block[~(np.abs(back - block) <= tol)] = np.nan


def _rect_box(
    pair: RectifiedPair, centre: FloatArray | None, half: int | None
) -> tuple[int, int, int, int] | None:
    """The rectified box that holds the original left box ``centre +- half`` (or all)."""
    w, h = pair.image_size
    if centre is None or half is None:
        return 0, 0, w, h
    orig = pair.original_left
    t = np.linspace(-half, half, 33)
    edge = np.concatenate(
        [
            np.stack([centre[0] + t, np.full_like(t, centre[1] - half)], -1),
            np.stack([centre[0] + t, np.full_like(t, centre[1] + half)], -1),
            np.stack([np.full_like(t, centre[0] - half), centre[1] + t], -1),
            np.stack([np.full_like(t, centre[0] + half), centre[1] + t], -1),
        ]
    )
    ow, oh = orig.image_size
    edge[:, 0] = np.clip(edge[:, 0], 0, ow - 1)
    edge[:, 1] = np.clip(edge[:, 1], 0, oh - 1)
    o, d = orig.unproject(edge)
    with np.errstate(invalid="ignore"):
        q = pair.left.project(np.asarray(o) + _FAR_M * np.asarray(d))
    q = q[np.all(np.isfinite(q), axis=1)]
    if len(q) == 0:
        return None
    u0, v0 = (int(max(math.floor(x) - 1, 0)) for x in q.min(axis=0))
    u1 = int(min(math.ceil(q[:, 0].max()) + 2, w))
    v1 = int(min(math.ceil(q[:, 1].max()) + 2, h))
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


def _tables(
    pair: RectifiedPair, which: Literal["left", "right"], box: tuple[int, int, int, int]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``cv2.remap`` tables (original u, v) of the rectified pixels of ``box`` only."""
    rect, orig = (
        (pair.left, pair.original_left) if which == "left" else (pair.right, pair.original_right)
    )
    u0, v0, u1, v1 = box
    cx, cy = pair.principal_point
    f = pair.focal_px
    # Rectified rays directly (K and the common orientation), as rectify_pair built them.
    x = (np.arange(u0, u1, dtype=np.float64) - cx) / f
    y = (np.arange(v0, v1, dtype=np.float64) - cy) / f
    xx, yy = np.meshgrid(x, y)
    R = pair.T_frame_from_rect[:3, :3]
    d = np.stack([xx.ravel(), yy.ravel(), np.ones(xx.size)], axis=1) @ R.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = pair.nominal_range_m if math.isfinite(pair.nominal_range_m) else _FAR_M
    with np.errstate(invalid="ignore"):
        uv = orig.project(np.asarray(rect.c) + r * d)
    shape = (v1 - v0, u1 - u0)
    return (
        uv[:, 0].astype(np.float32).reshape(shape),
        uv[:, 1].astype(np.float32).reshape(shape),
    )


def _remap(img: NDArray[np.float32], mx: NDArray[np.float32], my: NDArray[np.float32]) -> Any:
    import cv2

    return cv2.remap(
        img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
    )


def dense_stereo(
    image_left: NDArray[Any],
    image_right: NDArray[Any],
    model_left: CameraModel,
    model_right: CameraModel,
    *,
    params: StereoParams | None = None,
    centre: FloatArray | None = None,
    saturation: float = 0.999,
    pair: RectifiedPair | None = None,
) -> StereoCloud:
    """3D points of a stereo pair (of the region around ``centre`` of the left image).

    Parameters
    ----------
    image_left, image_right : (H, W) ndarray
        Original images (float in [0, 1]), of the models' sizes.
    model_left, model_right : CameraModel
        In one frame (e.g. the rover's); the points are in that frame.
    params : StereoParams, optional
    centre : (2,) ndarray, optional
        Left original pixel the region of interest (``params.roi_half_px``) is centred on;
        None: the whole image.
    saturation : float
        Left pixels at or above it are invalid points.
    pair : RectifiedPair, optional
        The rectification of the two models, when the caller has it.

    Returns
    -------
    StereoCloud

    Raises
    ------
    ShapeError
        For images not of their models' sizes.
    CalibrationError
        When the two models are no stereo pair (:func:`rectify_pair`).
    """
    p = StereoParams() if params is None else params
    for name, img, m in (
        ("image_left", image_left, model_left),
        ("image_right", image_right, model_right),
    ):
        if np.shape(img) != (m.height, m.width):
            msg = f"{name}: expected shape ({m.height}, {m.width}) (its model), got {np.shape(img)}"
            raise ShapeError(msg)
    pair = rectify_pair(model_left, model_right) if pair is None else pair
    c = None if centre is None else np.asarray(centre, dtype=np.float64)
    box = _rect_box(pair, c, p.roi_half_px if c is not None else None)
    if box is None:
        return _failed("no_overlap", pair)
    w, _ = pair.image_size
    s = p.resolved(pair.focal_px, pair.baseline_m, w)
    d_hi = s["min_disparity"] + s["num_disparities"]
    u0, v0, u1, v1 = box
    # The right image needs the columns u - d for every disparity: widen both crops leftwards.
    wide = (max(u0 - d_hi, 0), v0, u1, v1)
    lx, ly = _tables(pair, "left", wide)
    rx, ry = _tables(pair, "right", wide)
    left = np.asarray(image_left, dtype=np.float32)
    rl = _remap(left, lx, ly)
    rr = _remap(np.asarray(image_right, dtype=np.float32), rx, ry)
    if not np.isfinite(rl).any():
        return _failed("no_overlap", pair)
    disp = sgbm_disparity(
        rl,
        rr,
        min_disparity=s["min_disparity"],
        num_disparities=s["num_disparities"],
        block_size=s["block_size"],
        p1=s["p1"],
        p2=s["p2"],
        uniqueness_pct=p.uniqueness_pct,
        lr_max_diff_px=p.lr_max_diff_px,
        speckle_window=s["speckle_window"],
        speckle_range_px=p.speckle_range_px,
        stretch_percentiles=p.stretch_percentiles,
        pad_left=max(d_hi - (u0 - wide[0]), 0),  # the image's own columns where it has them
    )
    k = u0 - wide[0]
    disp = disp[:, k:]
    inten = rl[:, k:]
    mx, my = lx[:, k:], ly[:, k:]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(disp) & (disp > 0) & np.isfinite(inten) & (inten < saturation)
    valid &= np.isfinite(mx) & np.isfinite(my)
    fx = pair.focal_px
    cx, cy = pair.principal_point
    uu = (np.arange(u0, u1, dtype=np.float64) - cx) / fx
    vv = (np.arange(v0, v1, dtype=np.float64) - cy) / fx
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(valid, fx * pair.baseline_m / disp.astype(np.float64), np.nan)
    p_rect = np.stack([uu[None, :] * z, vv[:, None] * z, z], axis=-1).reshape(-1, 3)
    T = pair.T_frame_from_rect
    pts = p_rect @ T[:3, :3].T + T[:3, 3]
    v_flat = valid.ravel()
    pts[~v_flat] = np.nan
    pix = np.stack([mx.ravel(), my.ravel()], -1).astype(np.float64)
    status: StereoStatus = "ok" if v_flat.any() else "failed"
    return StereoCloud(
        status,
        "" if v_flat.any() else "all_invalid_disparity",
        pts,
        np.nan_to_num(inten.ravel(), nan=0.0).astype(np.float32),
        pix,
        v_flat,
        np.where(valid, disp, np.nan).astype(np.float32),
        box,
        pair,
    )
