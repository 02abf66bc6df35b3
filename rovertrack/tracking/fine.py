"""The tracker's last stage: a small template, translation only, through the patch's relief.

Why. A template cut at the target and matched into the next image lands where its texture's
average motion goes. A rock's patch is not flat, and as the camera approaches it looks down at
it more steeply: the nearer and farther parts of the patch move apart (parallax) and no affine
warp follows them. On the simulated approaches a template cut at the TRUE pixel and matched
with the true warp ends 0.1-1 px m off per stop (px times range: the same error in metres on
the rock), with the same sign at every stop for one rock, growing with the template's size;
each re-anchor keeps it, and ~10 re-anchors over 10 m left the last images 1.5-3 px off.

What. After the pyramidal affine Lucas-Kanade of the large templates (which find the target
robustly, with its context), :func:`refine` matches one small template
(``lk_fine_half_px``, level 0 only, translation only, its own step limit
``lk_fine_step_px``) from their answer and takes its translation:

* it is cut with the large templates (at the designation and at every re-anchor); its linear
  part is the large templates' answer, or the patch's own linear map when its relief is known;
* when the runner gives the view's geometry (:class:`ViewGeometry`: the current camera's
  projection, and the 3D points of pixels of the image the template is cut from, from its
  stereo pair: :func:`~rovertrack.tracking.relief.patch_points`), each template pixel is
  matched where its own 3D point projects: the warp is ``A x + t + o(x)`` with ``o`` the
  non-affine part of the predicted motion (:func:`~rovertrack.tracking.relief.parallax_offsets`),
  ``t`` the target's pixel. Pixels of another surface (the ground behind a rim) are left out;
* its steps are weighted by Tukey's biweight (``lk_fine_robust``;
  :func:`~rovertrack.tracking.lk.track_affine`, ``robust``): pixels whose motion the relief
  does not predict (another surface the stereo pair did not separate) lose their weight;
* a refinement that fails (step limit, low ZNCC, too few pixels) keeps the large templates'
  answer;
* with ``lk_fine_symmetric`` the answer is the mean of that forward match and a backward one:
  the new image's patch, cut at the forward answer, matched into the anchor image (through
  the inverse warp, its relief offsets carried over) gives where the anchor's centre lands,
  the forward way. The two are biased differently: forward, a template from the farther,
  blurrier image is matched into a sharper one, backward the other way; on the simulated
  approaches their errors (true-pixel templates two stops apart, seed07) averaged -0.19 and
  +0.01 px m along the image's v, and their mean kept 0.09 px m of it. A backward match that
  fails leaves the forward answer.

With the relief the tracker also predicts the large templates' warp from the patch's linear
map (:func:`predicted_linear`): first when it agrees closely with the plane-facing prediction,
else as the second guess, tried when the first fails, within ``_MAX_DEVIATION`` of it (the
foreshortening a steeper view gives a tilted surface, which the plane-facing prediction
misses and the step limit then refuses at the last stops).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.relief import parallax_offsets

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rovertrack.tracking.lk_template import AffineTemplate
    from rovertrack.tracking.params import TrackerParams
    from rovertrack.tracking.templates import Anchor

__all__ = [
    "FineTemplate",
    "ViewGeometry",
    "agrees",
    "cut",
    "motion",
    "predicted_linear",
    "recut",
    "refine",
]

# Relative differences (Frobenius) between the patch's linear map and the plane-facing
# prediction (the simulated 1024x1024 approaches: median 0.013, 99th percentile 0.08; the
# 256x256 images of the tests, whose template covers 4x more of the rock: 0.04-0.18): below
# the first the patch's is tried first, below the second it is the second guess. The second
# guess is tried only when the first fails (NCC or Lucas-Kanade), so its bound only keeps out
# maps no surface gives: a face seen 77 deg from its normal at a handoff stop differed by 0.37
# from the plane-facing map (0.25 refused it, and the image was lost).
_AGREE = 0.1
_MAX_DEVIATION = 1.0
# Convergence of the refinement, pixels.
_EPS_PX = 0.01


class ViewGeometry(Protocol):
    """The geometry of one image, as the runner knows it (estimated poses and joints).

    ``io_ms``: the time the last :meth:`surface` spent on inputs that are not the tracker's
    own work (reading the partner image, rectifying the pair), left out of its timings.
    """

    io_ms: float

    def project(self, points: FloatArray) -> FloatArray:
        """Pixels (N, 2) of world points (N, 3) in this image (NaN where they do not project)."""
        ...

    def surface(self, pixels: FloatArray) -> FloatArray | None:
        """World points (N, 3) seen at pixels (N, 2) of this image, NaN where unknown.

        None when nothing is known (no stereo partner, no match).
        """
        ...


@dataclass(frozen=True, eq=False)
class FineTemplate:
    """The small template and what it needs.

    Attributes
    ----------
    template : AffineTemplate
        Level 0 only.
    points : (N + 1, 3) ndarray or None
        World points of its pixels (its grid, then its centre), NaN where unknown.
    anchor_image, anchor_mask : ndarray or None
        The matched (locally normalised) level-0 crop it was cut from, in the template's
        coordinates, and its validity: the backward match's image.
    """

    template: AffineTemplate
    points: FloatArray | None = None
    anchor_image: NDArray[np.float32] | None = None
    anchor_mask: NDArray[np.bool_] | None = None
    _known: dict[bytes, AffineTemplate] = field(default_factory=dict, repr=False)

    def with_known(self, known: NDArray[np.bool_]) -> AffineTemplate:
        """The template over the pixels ``known`` (N,) only (its normal equations made once
        per set: the same pixels are known at every image until a point leaves the view)."""
        if known.all():
            return self.template
        key = np.packbits(known).tobytes()
        if key not in self._known:
            self._known[key] = self.template.without(~known)
        return self._known[key]

    @property
    def grid(self) -> FloatArray:
        """The template's pixel offsets from its centre (N, 2), level-0 pixels."""
        lv = self.template._levels[0]
        return np.stack([lv.grid_u, lv.grid_v], axis=-1).astype(np.float64)


def cut(
    template: AffineTemplate | None,
    pixel: ArrayLike,
    geometry: ViewGeometry | None,
    timings: dict[str, float] | None = None,
    *,
    anchor: Anchor | None = None,
) -> FineTemplate | None:
    """A new fine template cut at ``pixel``, its relief measured when ``geometry`` is given.

    ``anchor``: the templates it is cut with, whose level-0 crop the backward match uses.
    """
    import time

    if template is None:
        return None
    c = np.asarray(pixel, dtype=np.float64)
    source: dict[str, Any] = {}
    if anchor is not None:
        source = {"anchor_image": anchor.image0, "anchor_mask": anchor.mask0}
    fine = FineTemplate(template, **source)
    if geometry is None:
        return fine
    t0 = time.perf_counter()
    P = geometry.surface(np.vstack([c + fine.grid, c]))
    if timings is not None:
        # Reading the partner image and rectifying the pair are the runner's (shared with the
        # 3D check of the same image), not the tracker's: "stereo_inputs", which the metrics
        # leave out of the tracker's time as they do the 3D check.
        shared = float(geometry.io_ms)
        ms = 1e3 * (time.perf_counter() - t0) - shared
        timings["relief"] = timings.get("relief", 0.0) + ms
        timings["stereo_inputs"] = timings.get("stereo_inputs", 0.0) + shared
    if P is None:
        return fine
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (len(fine.grid) + 1, 3) or not np.all(np.isfinite(P[-1])):
        return fine
    return FineTemplate(template, P, **source)


def recut(fine: FineTemplate | None, anchor: Anchor) -> FineTemplate | None:
    """``fine`` with its template and anchor image cut again from ``anchor`` (the same pixel
    and grid: :func:`~rovertrack.tracking.templates.consistent`), its relief kept."""
    if fine is None or anchor.small is None:
        return fine
    return FineTemplate(
        anchor.small, fine.points, anchor_image=anchor.image0, anchor_mask=anchor.mask0
    )


def motion(
    fine: FineTemplate | None, geometry: ViewGeometry | None
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None:
    """The relief's predicted motion into this image: (offsets (N, 2), J (2, 2), known (N,))."""
    if fine is None or fine.points is None or geometry is None:
        return None
    P = fine.points
    known = np.all(np.isfinite(P), axis=1)
    F = np.full((len(P), 2), np.nan)
    F[known] = np.asarray(geometry.project(P[known]), dtype=np.float64)
    known &= np.all(np.isfinite(F), axis=1)
    grid_known = known[:-1]
    if not known[-1] or int(grid_known.sum()) < 10:
        return None
    got = parallax_offsets(fine.grid[grid_known], np.vstack([F[:-1][grid_known], F[-1]]))
    if got is None:
        return None
    offsets = np.zeros((len(grid_known), 2))
    offsets[grid_known] = got[0]
    return offsets, got[1], grid_known


def predicted_linear(
    fine: FineTemplate | None, moved: Any, A_pred: FloatArray
) -> FloatArray | None:
    """The large templates' linear map from the patch's, when it agrees with ``A_pred``."""
    if fine is None or moved is None:
        return None
    Aj = np.asarray(moved[1], dtype=np.float64)
    deviation = float(np.linalg.norm(Aj - A_pred) / np.linalg.norm(A_pred))
    if not (math.isfinite(deviation) and deviation < _MAX_DEVIATION) or not np.linalg.det(Aj) > 0:
        return None
    return Aj


def agrees(A: FloatArray, B: FloatArray) -> bool:
    """Whether two linear maps differ by less than ``_AGREE`` (relative, Frobenius)."""
    return float(np.linalg.norm(A - B) / np.linalg.norm(B)) < _AGREE


def refine(
    fine: FineTemplate | None,
    pyr: Sequence[NDArray[np.float32]],
    masks: Sequence[NDArray[np.bool_]] | None,
    W: FloatArray,
    params: TrackerParams,
    moved: tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None,
) -> tuple[FloatArray, bool]:
    """``W`` with the fine template's translation, and whether it refined (else ``W``)."""

    if fine is None:
        return W, False
    template, offsets = fine.template, None
    A0 = W[:, :2]
    if moved is not None:
        offsets, A0, known = moved
        template = fine.with_known(known)
    top = None if masks is None else masks[0]
    t = _match(template, pyr[0], top, np.hstack([A0, W[:, 2:]]), offsets, params)
    if t is None:
        return W, False
    out = np.array(W, dtype=np.float64)
    out[:, 2] = t
    if params.lk_fine_symmetric:
        forward = np.hstack([A0, out[:, 2:]])
        back = _backward(fine, pyr[0], top, forward, offsets, params)
        if back is not None:
            out[:, 2] = 0.5 * (out[:, 2] + back)
    return out, True


def _backward(
    fine: FineTemplate,
    image: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    W: FloatArray,
    offsets: FloatArray | None,
    params: TrackerParams,
) -> FloatArray | None:
    """The forward answer as the backward match gives it, or None when that match fails.

    The new image's patch around the forward answer ``t`` (``W = [A | t]``, ``A`` the linear
    map the forward match used) is matched into
    the anchor image from the anchor's centre ``c``, through ``A^-1``, translation only;
    offsets ``o`` of the forward motion ``A x + t + o(x)`` become ``-A^-1 o(A^-1 y)`` at the
    patch's offsets ``y``. Landing at ``c + d`` puts the anchor's centre at ``t - A d``.
    """
    import cv2

    from rovertrack.tracking.lk import make_template

    if fine.anchor_image is None:
        return None
    h = fine.template.half_sizes[0]
    t, A = W[:, 2], W[:, :2]
    H, Wd = image.shape
    if not (h + 2 <= t[0] <= Wd - h - 3 and h + 2 <= t[1] <= H - h - 3):
        return None
    patch = make_template(image, t, h, levels=1, mask=mask)
    if not patch.usable[0]:
        return None
    A_inv = np.linalg.inv(A)
    offsets_back = None
    if offsets is not None:
        # The forward offsets as a (n, n) two-channel image over the anchor's grid, sampled
        # where the patch's offsets come from.
        lv, lp = fine.template._levels[0], patch._levels[0]
        n = 2 * lv.half + 1
        field = np.asarray(offsets, dtype=np.float32).reshape(n, n, 2)
        x0 = np.stack([lp.grid_u, lp.grid_v], axis=-1).astype(np.float64) @ A_inv.T
        mx = (x0[:, 0] - float(lv.grid_u.min())).astype(np.float32)[None]
        my = (x0[:, 1] - float(lv.grid_v.min())).astype(np.float32)[None]
        o = cv2.remap(field, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        offsets_back = -(np.asarray(o, dtype=np.float64) @ A_inv.T)
    c = np.asarray(fine.template.centre, dtype=np.float64)
    landed = _match(
        patch, fine.anchor_image, fine.anchor_mask, np.hstack([A_inv, c[:, None]]),
        offsets_back, params,
    )  # fmt: skip
    if landed is None:
        return None
    return np.asarray(t - A @ (landed - c), dtype=np.float64)


def _match(
    template: AffineTemplate,
    image: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    warp0: FloatArray,
    offsets: FloatArray | None,
    params: TrackerParams,
) -> FloatArray | None:
    """The fine stage's match: translation only from ``warp0``, its own step limit; the
    template's centre in ``image``, or None when it fails or its ZNCC is under the floor."""
    from rovertrack.tracking.lk import track_affine

    res = track_affine(
        template,
        [image],
        warp0,
        masks=None if mask is None else [mask],
        max_iterations=params.lk_max_iterations,
        eps_px=_EPS_PX,
        step_limit_px=params.lk_fine_step_px,
        affine=False,
        offsets=offsets,
        robust=params.lk_fine_robust,
    )
    if res.status != "ok" or not float(res.zncc) >= params.lk_fine_min_zncc:
        return None
    return np.asarray(res.warp, dtype=np.float64)[:, 2].copy()
