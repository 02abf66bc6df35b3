"""Points with intensities rendered into a camera through its exact model, with a z-buffer.

:func:`render_points` projects every point through the camera's model (CAHV, CAHVOR, the
CAHVORE fish-eye, pinhole: whatever :meth:`~rovertrack.calib.base.CameraModel.project` does)
and splats it bilinearly over the four pixels around its sub-pixel position (weights
``(1 - |du|)(1 - |dv|)``), so that the synthetic image keeps the sub-pixel positions of the
texture instead of rounding them to the pixel grid (a rounding that, averaged over a template,
still leaves a few tenths of a pixel of bias).

Visibility: per pixel, the nearest depth among the points that give it a weight of at least
``1/4`` (each point gives that to the pixel nearest it) is the surface there; the points
farther than ``depth_tol_rel`` of that depth behind it are hidden and left out. The image is
the weighted mean of the remaining points; a pixel with a total weight under ``min_weight``
has no data.

Holes: where the source cloud is sparser than the target camera's pixels (a surface seen at a
grazing angle by the source, farther points), isolated pixels get no point. A hole-filling
pass (``fill_passes`` times) fills a pixel without data from the mean of its 3x3 neighbours
when at least ``fill_min_neighbours`` of the 8 have data: small holes close, large areas the
source never saw (occlusions, stereo failures) stay invalid (the paper's black pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import ShapeError

__all__ = ["Rendering", "render_points"]


@dataclass(frozen=True, eq=False)
class Rendering:
    """A synthetic image of a camera.

    Attributes
    ----------
    image : (H, W) ndarray of float32
        Intensities; 0 where ``mask`` is False.
    mask : (H, W) ndarray of bool
        True where points were rendered (or a small hole was filled).
    depth : (H, W) ndarray of float32, metres
        Distance of the visible surface from the camera centre; NaN without data.
    n_points : int
        Points that projected into the image.
    """

    image: NDArray[np.float32]
    mask: NDArray[np.bool_]
    depth: NDArray[np.float32]
    n_points: int

    @property
    def coverage(self) -> float:
        """Fraction of the image with data."""
        return float(self.mask.mean()) if self.mask.size else 0.0


def _fill_small_holes(
    image: FloatArray, weight_ok: NDArray[np.bool_], passes: int, min_neighbours: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    import cv2

    img, ok = image.copy(), weight_ok.copy()
    kernel = np.ones((3, 3), np.float64)
    kernel[1, 1] = 0.0
    for _ in range(passes):
        okf = ok.astype(np.float64)
        count = cv2.filter2D(okf, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        total = cv2.filter2D(np.where(ok, img, 0.0), -1, kernel, borderType=cv2.BORDER_CONSTANT)
        fill = ~ok & (count >= min_neighbours - 0.5)
        if not fill.any():
            break
        img[fill] = total[fill] / count[fill]
        ok = ok | fill
    return img, ok


def render_points(
    points: ArrayLike,
    intensities: ArrayLike,
    model: CameraModel,
    *,
    depth_tol_rel: float = 0.03,
    min_weight: float = 0.05,
    fill_passes: int = 2,
    fill_min_neighbours: int = 5,
) -> Rendering:
    """Render coloured points into ``model``'s image (bilinear splat, z-buffer, small holes).

    Parameters
    ----------
    points : (N, 3) array_like of float, metres in ``model``'s frame
        Non-finite points are skipped.
    intensities : (N,) array_like of float
    model : CameraModel
        The camera to render (its exact projection, distortion included).
    depth_tol_rel : float
        Points farther than ``(1 + depth_tol_rel)`` times a pixel's nearest depth are hidden.
    min_weight : float
        Least total splat weight for a pixel to have data.
    fill_passes : int
        Hole-filling passes (0: none); each closes holes about one pixel wider.
    fill_min_neighbours : int
        Of the 8 neighbours, how many must have data for a hole pixel to be filled.

    Returns
    -------
    Rendering

    Raises
    ------
    ShapeError
        For points not (N, 3) or intensities not (N,).

    Examples
    --------
    >>> from rovertrack.calib.cahv import CAHV
    >>> K = np.array([[100.0, 0, 15.5], [0, 100.0, 15.5], [0, 0, 1]])
    >>> cam = CAHV.from_intrinsics(K, np.eye(4), width=32, height=32)
    >>> g = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, 81), np.linspace(-0.2, 0.2, 81)), -1)
    >>> pts = np.concatenate([g.reshape(-1, 2), np.ones((81 * 81, 1))], axis=1)
    >>> r = render_points(pts, np.full(len(pts), 0.5), cam)
    >>> bool(r.mask[8:24, 8:24].all()), float(r.image[16, 16])
    (True, 0.5)
    """
    P = np.asarray(points, dtype=np.float64)
    inten = np.asarray(intensities, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        msg = f"points: expected shape (N, 3), got {P.shape}"
        raise ShapeError(msg)
    if inten.shape != (len(P),):
        msg = f"intensities: expected shape ({len(P)},) (one per point), got {inten.shape}"
        raise ShapeError(msg)
    W, H = model.image_size
    keep = np.all(np.isfinite(P), axis=1) & np.isfinite(inten)
    P, inten = P[keep], inten[keep]
    empty = Rendering(
        np.zeros((H, W), np.float32),
        np.zeros((H, W), np.bool_),
        np.full((H, W), np.nan, np.float32),
        0,
    )
    if len(P) == 0:
        return empty
    with np.errstate(invalid="ignore"):
        uv = model.project(P)
    o, _ = model.unproject([(W - 1) / 2.0, (H - 1) / 2.0])
    dist = np.linalg.norm(P - np.asarray(o), axis=1)
    inside = (
        np.all(np.isfinite(uv), axis=1)
        & (uv[:, 0] > -1.0)
        & (uv[:, 0] < W)
        & (uv[:, 1] > -1.0)
        & (uv[:, 1] < H)
    )
    uv, dist, inten = uv[inside], dist[inside], inten[inside]
    n = len(uv)
    if n == 0:
        return empty
    # Work in the bounding box of the projected points only (a handoff cloud covers a small
    # part of a fish-eye image).
    bu0 = max(int(np.floor(uv[:, 0].min())), 0)
    bv0 = max(int(np.floor(uv[:, 1].min())), 0)
    bu1 = min(int(np.floor(uv[:, 0].max())) + 2, W)
    bv1 = min(int(np.floor(uv[:, 1].max())) + 2, H)
    bw, bh = bu1 - bu0, bv1 - bv0
    u0 = np.floor(uv[:, 0]).astype(np.int64) - bu0
    v0 = np.floor(uv[:, 1]).astype(np.int64) - bv0
    fu, fv = uv[:, 0] - (u0 + bu0), uv[:, 1] - (v0 + bv0)
    cols = np.concatenate([u0, u0 + 1, u0, u0 + 1])
    rows = np.concatenate([v0, v0, v0 + 1, v0 + 1])
    w = np.concatenate([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv])
    z = np.tile(dist, 4)
    val = np.tile(inten, 4)
    ok = (cols >= 0) & (cols < bw) & (rows >= 0) & (rows < bh) & (w > 0)
    idx = (rows * bw + cols)[ok]
    w, z, val = w[ok], z[ok], val[ok]
    zmin = np.full(bh * bw, np.inf)
    strong = w >= 0.25
    np.minimum.at(zmin, idx[strong], z[strong])
    front = z <= zmin[idx] * (1.0 + depth_tol_rel)
    idx, w, z, val = idx[front], w[front], z[front], val[front]
    sw = np.bincount(idx, weights=w, minlength=bh * bw)
    swi = np.bincount(idx, weights=w * val, minlength=bh * bw)
    swz = np.bincount(idx, weights=w * z, minlength=bh * bw)
    has = sw >= min_weight
    with np.errstate(invalid="ignore", divide="ignore"):
        img = np.where(has, swi / sw, 0.0).reshape(bh, bw)
        dep = np.where(has, swz / sw, np.nan).reshape(bh, bw)
    mask = has.reshape(bh, bw)
    if fill_passes > 0:
        passes, need = int(fill_passes), int(fill_min_neighbours)
        img, mask_f = _fill_small_holes(img, mask, passes, need)
        dep_f, _ = _fill_small_holes(np.nan_to_num(dep), mask, passes, need)
        dep = np.where(mask_f, dep_f, np.nan)
        mask = mask_f
    out_img = np.zeros((H, W), np.float32)
    out_mask = np.zeros((H, W), np.bool_)
    out_dep = np.full((H, W), np.nan, np.float32)
    out_img[bv0:bv1, bu0:bu1] = np.where(mask, img, 0.0)
    out_mask[bv0:bv1, bu0:bu1] = mask
    out_dep[bv0:bv1, bu0:bu1] = dep
    return Rendering(out_img, out_mask, out_dep, n)
