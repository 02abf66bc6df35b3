"""The rovertrack tracker: one target in one camera stream (the paper's section 3).

:class:`Tracker` is pure arrays in, :class:`~rovertrack.tracking.result.TrackResult` out.
:meth:`Tracker.start` cuts the ORIGINAL templates on the designation image; :meth:`Tracker.update`
takes a new image and the prediction of the target's pixel there and runs: the search window
(the prediction's ``n_sigma`` box, clamped); the coarse masked NCC of the large template at
``ncc_level``, resampled through the current affine estimate; pyramidal affine Lucas-Kanade of
each ``lk_template_half_px`` size against its original template, combined (``lk_combine``); the
fine stage (:mod:`rovertrack.tracking.fine`). Status: LK ok -> ``"tracked"``; NCC only ->
``"fallback"`` (NCC pixel, LK's reason); NCC failed -> ``"lost"``; a low NCC peak is kept only
when LK verifies it (``low_ncc_verified``). Saturated or masked pixels are invalid in both stages.

Templates are never replaced frame to frame: the warp of the original template is updated
(the predicted change, ``expected_warp`` or ``expected_scale``, applied first). After a tracked
image only, they are re-cut at the tracked pixel by the re-anchor rules: 1 scale
(``reanchor_scale``), 2 appearance (``reanchor_zncc_drop``, ``reanchor_min_zncc``), 3 the coarse
template alone (``reanchor_min_ncc``), 4 a retry from the last tracked image at a second miss,
5 a retry of a poor match (``reanchor_disagree_px``); reasons say which (``reanchored``,
``ncc_reanchored``, ``reanchored_previous``). A fallback never re-cuts. The 3D check is the
runner's (:func:`rovertrack.tracking.run.track_traverse`), which undoes a rejected update with
:meth:`Tracker.reject_last`. Why each rule and default: docs/decisions.md#reanchor-rules and
the entries around it; speed: docs/decisions.md#speed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.tracking import fine as fine_stage
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult, TrackStatus
from rovertrack.tracking.templates import (
    Anchor,
    consistent,
    cut_anchor,
    cut_crop,
    ncc_template,
    pyramid_levels,
)

if TYPE_CHECKING:
    from rovertrack.pointing import Prediction
    from rovertrack.tracking.fine import FineTemplate, ViewGeometry
    from rovertrack.tracking.lk import LKResult

__all__ = ["Tracker", "TrackerLike", "TrackerParams", "median_answer", "search_window"]

# LK statuses -> the reason a fallback carries.
_LK_REASONS = {
    "step_limit": "step_limit",
    "diverged": "lk_diverged",
    "outside_image": "outside_image",
    "singular": "lk_singular",
}
# Convergence threshold of the Lucas-Kanade iterations, pixels.
_LK_EPS_PX = 0.01
# Distances to the median closer than this are a tie (pixels): far above the rounding of
# pixel coordinates (~1e-12 px at 4096 px), far below anything Lucas-Kanade resolves.
_TIE_PX = 1e-9


def median_answer(pixels: ArrayLike) -> tuple[int, FloatArray]:
    """The per-coordinate median of the template sizes' answers and the size nearest to it.

    Parameters
    ----------
    pixels : (n, 2) array_like
        The ``(u, v)`` answers of the sizes that ended "ok", in increasing template size, px.

    Returns
    -------
    index : int
        The answer nearest to the median; of answers equally near (within ``_TIE_PX``), the
        largest size. Two answers are always equally near their median (its midpoint), so
        without the tie rule float rounding (1e-15 px) would pick the size, and with it the
        reported warp and ZNCC.
    median : (2,) ndarray of float64
        The median, px.

    Raises
    ------
    ShapeError
        Unless ``pixels`` is a non-empty (n, 2) array of finite values.
    """
    P = np.asarray(pixels, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] == 0 or P.shape[1] != 2 or not np.all(np.isfinite(P)):
        msg = f"pixels: expected a non-empty (n, 2) array of finite values, got shape {P.shape}"
        raise ShapeError(msg)
    med = np.median(P, axis=0)
    d = np.hypot(*(P - med).T)
    near = np.flatnonzero(d <= float(d.min()) + _TIE_PX)
    return int(near[-1]), np.asarray(med, dtype=np.float64)


class TrackerLike(Protocol):
    """What every method of the runner has: :class:`Tracker`'s ``start`` and ``update``."""

    def start(
        self, image: NDArray[Any], pixel: ArrayLike, *, mask: NDArray[np.bool_] | None = None
    ) -> None:
        """Cut the templates (or initialise) on the designation image at ``pixel``."""

    def update(
        self,
        image: NDArray[Any],
        prediction: Prediction,
        *,
        frame: int,
        camera: str,
        mask: NDArray[np.bool_] | None = None,
        expected_scale: float = 1.0,
    ) -> TrackResult:
        """Find the target in a new image of the same camera, from the prediction."""
        ...


class SearchParams(Protocol):
    """What :func:`search_window` reads (:class:`TrackerParams` and the baselines' params)."""

    @property
    def n_sigma(self) -> float: ...
    @property
    def min_search_half_px(self) -> float: ...
    @property
    def max_search_half_px(self) -> float: ...


def search_window(prediction: Prediction, params: SearchParams) -> tuple[float, float]:
    """Half width and half height (pixels) of the search window around ``prediction``.

    The box of the ``params.n_sigma`` ellipse, each half clamped to
    ``[min_search_half_px, max_search_half_px]`` (the largest when the covariance is unknown).

    Examples
    --------
    >>> from rovertrack.pointing import Prediction
    >>> p = Prediction("ok", "", np.array([50.0, 50.0]), np.diag([400.0, 1.0]), "cam")
    >>> search_window(p, TrackerParams(n_sigma=3.0, min_search_half_px=8.0))
    (60.0, 8.0)
    """
    lo, hi = params.min_search_half_px, params.max_search_half_px
    hu, hv = prediction.search_half_size(n_sigma=params.n_sigma, min_px=lo)
    return tuple(  # type: ignore[return-value]
        hi if not math.isfinite(h) else float(min(max(h, lo), hi)) for h in (hu, hv)
    )


def _check_image(image: Any, name: str = "image") -> NDArray[np.float32]:
    arr = np.asarray(image)
    real = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    if arr.ndim != 2 or not real or min(arr.shape) < 4:
        msg = f"{name}: expected a 2-D numeric image of at least 4x4, got shape {arr.shape} of "
        msg += f"{arr.dtype}"
        raise ShapeError(msg)
    return np.asarray(arr, dtype=np.float32)


def _check_pixel(pixel: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    try:
        p = np.array(pixel, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"pixel: expected (u, v), got {type(pixel).__name__}"
        raise ShapeError(msg) from err
    h, w = shape
    if p.shape != (2,) or not (
        np.all(np.isfinite(p)) and -0.5 <= p[0] <= w - 0.5 and -0.5 <= p[1] <= h - 0.5
    ):
        msg = f"pixel: expected a finite (u, v) on the {w}x{h} image, got {p.tolist()}"
        raise ShapeError(msg)
    return p


@dataclass(frozen=True)
class _State:
    anchor: Anchor
    A: FloatArray  # linear part of the current warp
    lost: bool
    # The coarse NCC's own anchor when it was re-cut alone, and the warp A at that moment.
    ncc: Anchor | None = None
    ncc_warp: FloatArray | None = None
    # The refined ZNCC of the first tracked image since the templates were cut (NaN before).
    zncc_ref: float = math.nan
    # The fine stage's small template and its relief (cut with every anchor).
    fine: FineTemplate | None = None

    def moved(self, A: FloatArray, *, lost: bool, zncc_ref: float | None = None) -> _State:
        """The same templates with another warp."""
        ref = self.zncc_ref if zncc_ref is None else zncc_ref
        return dataclasses.replace(self, A=A, lost=lost, zncc_ref=ref)


def _with_time_of(
    kept: TrackResult, other: TrackResult, key: str, cut: Mapping[str, float]
) -> TrackResult:
    """``kept`` with the time of the other try of its image added: the other's total as
    ``key``, and the retry's templates' cutting (``cut``: :meth:`Tracker._retry_state`) as
    ``"retry_cut"``, both in the total; the stereo inputs of both (the runner's, left out of
    the tracker's time) too."""
    t = dict(kept.timings_ms)
    t[key] = float(other.timings_ms.get("total", 0.0))
    t["retry_cut"] = float(cut.get("total", 0.0))
    t["total"] = float(t.get("total", 0.0)) + t[key] + t["retry_cut"]
    for extra in (other.timings_ms, cut):
        if "stereo_inputs" in extra:
            t["stereo_inputs"] = float(t.get("stereo_inputs", 0.0)) + float(extra["stereo_inputs"])
    return dataclasses.replace(kept, timings_ms=t)


@dataclass(frozen=True, eq=False)
class _LastTracked:
    """The last image tracked against templates cut before it: where a retry re-anchors."""

    image: NDArray[np.float32]
    mask: NDArray[np.bool_] | None
    pixel: FloatArray
    A: FloatArray  # the warp's linear part there (from the templates' anchor)
    geometry: ViewGeometry | None
    retried: bool = False  # tracked by a retry itself: no retry re-anchors there


class Tracker:
    """Track one target in one camera stream (see the module docstring).

    Parameters
    ----------
    params : TrackerParams
    method_name : str
        Written to every result's ``method``.

    Examples
    --------
    A texture shifted by (7.3, -4.6) px, predicted 6 px off:

    >>> from rovertrack.pointing import Prediction
    >>> rng = np.random.default_rng(0)
    >>> import cv2
    >>> img = cv2.GaussianBlur(rng.random((160, 160)).astype(np.float32), (0, 0), 2.0)
    >>> M = np.array([[1.0, 0.0, 7.3], [0.0, 1.0, -4.6]])
    >>> moved = cv2.warpAffine(img, M, (160, 160), flags=cv2.INTER_CUBIC)
    >>> t = Tracker(TrackerParams(lk_template_half_px=(8, 12), min_search_half_px=12.0))
    >>> t.start(img, [80.0, 80.0])
    >>> pred = Prediction("ok", "", np.array([83.0, 80.0]), np.diag([9.0, 9.0]), "cam")
    >>> r = t.update(moved, pred, frame=1, camera="cam")
    >>> r.status, bool(np.hypot(*(r.pixel - [87.3, 75.4])) < 0.1)
    ('tracked', True)
    """

    def __init__(
        self, params: TrackerParams | None = None, *, method_name: str = "rovertrack"
    ) -> None:
        if params is None:
            params = TrackerParams()
        if not isinstance(params, TrackerParams):
            msg = f"params: expected TrackerParams, got {type(params).__name__}"
            raise TypeError(msg)
        self.params = params
        self.method_name = str(method_name)
        self._state: _State | None = None
        self._saved: _State | None = None
        self._last: _LastTracked | None = None
        self._saved_last: _LastTracked | None = None
        # Whether the previous image was not tracked (fallback, lost or rejected).
        self._missed = False

    # ------------------------------------------------------------------ state
    @property
    def started(self) -> bool:
        """Whether :meth:`start` has cut the templates."""
        return self._state is not None

    @property
    def anchor_pixel(self) -> FloatArray:
        """Level-0 pixel of the anchor image the templates were cut at (NaN before start)."""
        return np.full(2, np.nan) if self._state is None else self._state.anchor.pixel.copy()

    def _checked(
        self, image: Any, mask: NDArray[np.bool_] | None
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_] | None]:
        img = _check_image(image)
        if mask is None:
            return img, None
        m = np.asarray(mask)
        if m.shape != img.shape:
            msg = f"mask: expected shape {img.shape} (the image's), got {m.shape}"
            raise ShapeError(msg)
        return img, m.astype(np.bool_, copy=False)

    def start(
        self,
        image: NDArray[Any],
        pixel: ArrayLike,
        *,
        mask: NDArray[np.bool_] | None = None,
        geometry: ViewGeometry | None = None,
    ) -> None:
        """Cut the original templates from the designation image at ``pixel`` (u, v).

        ``geometry``: the image's (:class:`~rovertrack.tracking.fine.ViewGeometry`), to measure
        the relief under the fine template (ignored with ``lk_relief=False``).

        Raises
        ------
        ShapeError
            For an image that is not 2-D, a mask of another shape, a pixel off the image.
        """
        img, m = self._checked(image, mask)
        q = _check_pixel(pixel, img.shape)
        anchor = cut_anchor(img, m, q, self.params)
        fine = fine_stage.cut(anchor.small, q, self._relief_source(geometry), anchor=anchor)
        self._state = _State(anchor, np.eye(2), lost=False, fine=fine)
        self._saved = None
        self._last = self._saved_last = None
        self._missed = False

    def reanchor(
        self,
        image: NDArray[Any],
        pixel: ArrayLike,
        *,
        mask: NDArray[np.bool_] | None = None,
        geometry: ViewGeometry | None = None,
    ) -> None:
        """Cut new templates from ``image`` at ``pixel``; the warp restarts at identity."""
        self.start(image, pixel, mask=mask, geometry=geometry)

    def _relief_source(self, geometry: ViewGeometry | None) -> ViewGeometry | None:
        return geometry if self.params.lk_relief else None

    def reject_last(self) -> None:
        """Undo the last :meth:`update` (e.g. rejected by the 3D check) and count it as lost.

        The templates and warp go back to what they were before it, and the next tracked
        image is reported as ``"reacquired"``. Does nothing before the first update.
        """
        if self._saved is not None:
            self._state = self._saved.moved(self._saved.A, lost=True)
            self._saved = None
            self._last = self._saved_last
            self._missed = True

    def _out_of_scale(self, A: FloatArray, bound: float | None = None) -> bool:
        """Whether a singular value of ``A`` leaves ``[1 / bound, bound]`` (reanchor_scale)."""
        sv = np.linalg.svd(A, compute_uv=False)
        r = self.params.reanchor_scale if bound is None else bound
        return bool(float(sv[0]) > r or float(sv[-1]) < 1.0 / r)

    # ------------------------------------------------------------------ stages
    def _refine(
        self,
        state: _State,
        pyr: Sequence[NDArray[np.float32]],
        masks: Sequence[NDArray[np.bool_]],
        warp0: FloatArray,
        moved: Any,
    ) -> tuple[FloatArray | None, float, str]:
        """LK with every template size, then the fine stage; (warp or None, zncc, reason)."""
        from rovertrack.tracking.lk import track_affine

        p = self.params
        anchor = state.anchor
        start = warp0[:, 2]
        good: list[LKResult] = []
        reasons: list[str] = []
        options: dict[str, Any] = {
            "max_iterations": p.lk_max_iterations,
            "eps_px": _LK_EPS_PX,
            "step_limit_px": p.lk_step_limit_px,
            "affine": p.lk_affine,
            "robust": p.lk_robust,
        }
        # A crop with every pixel valid needs no per-sample mask lookups.
        used = None if all(bool(m.all()) for m in masks) else masks
        for i, template in enumerate(anchor.lk):
            res = track_affine(template, pyr, warp0, masks=used, **options)
            if res.status == "outside_image" and anchor.lk_fine:
                # Masks lose pixels at every coarser level (erosion): a template that keeps
                # half its pixels at level 0 may have too few at level 1. Retry at level 0.
                top = None if used is None else used[:1]
                res = track_affine(anchor.lk_fine[i], pyr[:1], warp0, masks=top, **options)
            W = np.asarray(res.warp, dtype=np.float64)
            coarse_only = (
                res.status == "step_limit"
                and 0 not in res.limited_levels
                and float(res.zncc) >= p.reanchor_min_zncc
            )
            if res.status != "ok" and not coarse_only:
                reasons.append(_LK_REASONS.get(res.status, f"lk_{res.status}"))
            elif (
                not np.all(np.isfinite(W))
                or float(np.hypot(*(W[:, 2] - start))) > p.lk_max_offset_px
            ):
                reasons.append("lk_diverged")
            elif not float(res.zncc) >= p.lk_min_zncc:
                reasons.append("lk_low_zncc")
            else:
                good.append(res)
        if not good:
            return None, math.nan, reasons[-1] if reasons else "lk_diverged"
        if p.lk_combine == "largest" or len(good) == 1:
            chosen = good[-1]  # templates are in increasing size
            W = np.array(chosen.warp, dtype=np.float64)
        else:
            pixels = np.array([np.asarray(r.warp)[:, 2] for r in good], dtype=np.float64)
            i, med = median_answer(pixels)
            chosen = good[i]
            W = np.array(chosen.warp, dtype=np.float64)
            W[:, 2] = med
        W, _ = fine_stage.refine(state.fine, pyr, used, W, p, moved)
        return W, float(chosen.zncc), ""

    # ------------------------------------------------------------------ update
    def update(
        self,
        image: NDArray[Any],
        prediction: Prediction,
        *,
        frame: int,
        camera: str,
        mask: NDArray[np.bool_] | None = None,
        expected_scale: float = 1.0,
        expected_warp: ArrayLike | None = None,
        geometry: ViewGeometry | None = None,
    ) -> TrackResult:
        """Find the target in a new image of the stream.

        Parameters
        ----------
        image : (H, W) ndarray
            Intensities in [0, 1] (float) or raw counts.
        prediction : Prediction
            Where the target should be and its covariance
            (:func:`~rovertrack.pointing.predict_pixel`).
        frame : int
        camera : str
            Copied to the result.
        mask : (H, W) ndarray of bool, optional
            True where pixels are valid (saturated ones are invalid in any case).
        expected_scale : float
            Predicted ratio of the target's apparent size here to its size in the previous
            image (e.g. previous range / current range); scales the warp before the search.
        expected_warp : (2, 2) array_like, optional
            The predicted linear change of the target's image since the previous image
            (:func:`~rovertrack.tracking.warp_prediction.predict_warp`: scale, rotation,
            foreshortening); when given (finite, positive determinant) it multiplies the warp
            instead of ``expected_scale``.
        geometry : ViewGeometry, optional
            This image's geometry (:class:`~rovertrack.tracking.fine.ViewGeometry`): with it
            (and ``lk_relief``) the fine stage follows the relief measured under its template,
            the large templates' warp is predicted from it, and new fine templates get theirs.

        Returns
        -------
        TrackResult
            ``status`` tracked / fallback / lost (see the module docstring).

        Raises
        ------
        RuntimeError
            Before :meth:`start`.
        ShapeError
            For a bad image or mask, or a non-positive ``expected_scale``.
        """
        if self._state is None:
            msg = "Tracker.update: start() has not cut the templates yet"
            raise RuntimeError(msg)
        s = float(expected_scale)
        if not (math.isfinite(s) and s > 0):
            msg = f"expected_scale: expected a finite positive ratio, got {expected_scale!r}"
            raise ShapeError(msg)
        before, last, missed = self._state, self._last, self._missed
        self._saved_last = last
        res = self._update(image, prediction, frame, camera, mask, s, expected_warp, geometry)
        self._missed = res.status != "tracked"
        failed = res.status == "fallback" or (
            res.status == "lost" and res.reason not in ("not_visible", "outside_image")
        )
        # Re-anchor rule 5: a match too unlike its templates to be trusted: its ZNCC is under
        # reanchor_min_zncc and has dropped by more than reanchor_zncc_drop below the
        # templates' first match (the image would re-anchor there, keeping its error).
        p = self.params
        poor = (
            res.status == "tracked"
            and bool(res.lk_zncc < p.reanchor_min_zncc)
            and bool(res.lk_zncc < before.zncc_ref - p.reanchor_zncc_drop)
        )
        if not ((failed and missed) or poor) or last is None or last.retried:
            return res
        # Rule 4: the second image in a row that templates older than the last tracked image
        # did not match (NCC or Lucas-Kanade); they are cut again there (at its tracked pixel)
        # and this image is tried once more. Rule 5: the same for a poor match.
        retry, cut_ms = self._retry_state(last)
        state_after_first, last_after_first = self._state, self._last
        self._state = retry.moved(
            self._predicted_A(before, expected_warp, s) @ np.linalg.inv(last.A), lost=False
        )
        again = self._update(image, prediction, frame, camera, mask, 1.0, None, geometry)
        self._saved = before  # a rejected answer undoes the retry too
        if poor:
            moved = float(np.hypot(*(np.asarray(again.pixel) - np.asarray(res.pixel))))
            if not (
                again.status == "tracked"
                and bool(again.lk_zncc > res.lk_zncc)
                and moved > p.reanchor_disagree_px
            ):
                # The retry confirms the first answer (or does no better): it stands, with
                # what it did to the templates.
                self._state, self._last = state_after_first, last_after_first
                return _with_time_of(res, again, "retry", cut_ms)
        elif again.status != "tracked":
            # Tried once from that image: the templates stay, the next retry waits for a new
            # tracked image.
            self._state, self._last = state_after_first, None
            return _with_time_of(res, again, "retry", cut_ms)
        self._missed = False
        if self._last is not None and self._last is not last:
            # Tracked by the retry: a later retry does not re-anchor on it (one unverified link
            # at most, never a frame-to-frame chain).
            self._last = dataclasses.replace(self._last, retried=True)
        reason = "+".join(n for n in ("reanchored_previous", again.reason) if n)
        return dataclasses.replace(_with_time_of(again, res, "first_try", cut_ms), reason=reason)

    def _retry_state(self, last: _LastTracked) -> tuple[_State, dict[str, float]]:
        """Templates cut at the last tracked image, and the timings of cutting them
        (``"total"``; ``"relief"`` and ``"stereo_inputs"`` as :func:`fine.cut` counts them)."""
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        anchor = cut_anchor(last.image, last.mask, last.pixel.copy(), self.params)
        fine = fine_stage.cut(anchor.small, last.pixel, last.geometry, timings, anchor=anchor)
        timings["total"] = 1e3 * (time.perf_counter() - t0)
        return _State(anchor, np.eye(2), lost=False, fine=fine), timings

    @staticmethod
    def _predicted_A(state: _State, expected_warp: ArrayLike | None, s: float) -> FloatArray:
        """The warp's predicted linear part: the expected change (when finite, with a positive
        determinant) or else the scale ``s``, times the present warp's."""
        if expected_warp is not None:
            E = np.asarray(expected_warp, dtype=np.float64)
            if E.shape != (2, 2):
                msg = f"expected_warp: expected a (2, 2) linear map, got shape {E.shape}"
                raise ShapeError(msg)
            if np.all(np.isfinite(E)) and float(np.linalg.det(E)) > 0:
                return np.asarray(E @ state.A, dtype=np.float64)
        return np.asarray(state.A * s, dtype=np.float64)

    def _update(
        self,
        image: NDArray[Any],
        prediction: Prediction,
        frame: int,
        camera: str,
        mask: NDArray[np.bool_] | None,
        s: float,
        expected_warp: ArrayLike | None,
        geometry: ViewGeometry | None,
    ) -> TrackResult:
        """One attempt of :meth:`update` with the present templates."""
        from rovertrack.tracking.ncc import ncc_search
        from rovertrack.tracking.pyramid import from_level, to_level

        t0 = time.perf_counter()
        p, state = self.params, self._state
        assert state is not None  # update() checked
        self._saved = state
        A_pred = self._predicted_A(state, expected_warp, s)
        geometry = self._relief_source(geometry)
        moved = fine_stage.motion(state.fine, geometry)
        # The patch's own linear map (its relief and the view's change): the first guess when
        # it agrees closely with the plane-facing one, else the second.
        A_other = fine_stage.predicted_linear(state.fine, moved, A_pred)
        if A_other is not None and fine_stage.agrees(A_other, A_pred):
            A_pred, A_other = A_other, A_pred
        timings: dict[str, float] = {}
        half = search_window(prediction, p)
        common: dict[str, Any] = {
            "frame": frame,
            "camera": camera,
            "method": self.method_name,
            "predicted_pixel": prediction.pixel,
            "search_half_size": half,
            "template_half_px": float(max(p.lk_template_half_px)),
        }

        def done(status: TrackStatus, reason: str, state_new: _State, **kw: Any) -> TrackResult:
            self._state = state_new
            timings["total"] = 1e3 * (time.perf_counter() - t0)
            return TrackResult.create(
                status=status, reason=reason, timings_ms=timings, **common, **kw
            )

        lost_state = state.moved(A_pred, lost=True)
        if not np.all(np.isfinite(prediction.pixel)):
            return done("lost", "not_visible", lost_state)

        t = time.perf_counter()
        img, m = self._checked(image, mask)
        grow = float(np.linalg.svd(A_pred, compute_uv=False)[0])
        margin = max(p.ncc_template_half_px, max(p.lk_template_half_px) * max(grow, 1.0))
        margin += p.lk_max_offset_px + 4 * 2 ** (pyramid_levels(p) - 1) + 4
        size = math.sqrt(float(np.linalg.det(A_pred)))
        reach = (half[0] + margin, half[1] + margin)
        crop = cut_crop(img, m, prediction.pixel, reach, p, scale=size)
        timings["pyramid"] = 1e3 * (time.perf_counter() - t)
        if crop is None:
            return done("lost", "outside_image", lost_state)
        masks, origin = crop.masks, crop.origin

        t = time.perf_counter()
        L = p.ncc_level

        def coarse(A: FloatArray) -> Any:
            if state.ncc is not None and state.ncc_warp is not None:
                tpl, tmask = ncc_template(state.ncc, A @ np.linalg.inv(state.ncc_warp), p)
            else:
                tpl, tmask = ncc_template(state.anchor, A, p)
            return ncc_search(
                crop.lk_images[L],
                tpl,
                to_level(prediction.pixel - origin, L),
                (half[0] / 2**L, half[1] / 2**L),
                image_mask=masks[L],
                template_mask=tmask,
                min_score=min(p.ncc_min_score, p.ncc_verify_min_score),
                ambiguity_margin=p.ncc_ambiguity_margin,
            )

        def good(m: Any) -> bool:
            return bool(m.status == "ok" and m.score >= p.ncc_min_score)

        match = coarse(A_pred)
        if not good(match) and A_other is not None:
            # The other linear map (see above) may be the one that matches.
            other = coarse(A_other)
            if other.status == "ok" and (match.status != "ok" or other.score > match.score):
                match, A_pred, A_other = other, A_other, A_pred
        timings["ncc"] = 1e3 * (time.perf_counter() - t)
        if match.status != "ok":
            return done("lost", match.reason or "ncc_failed", lost_state, ncc_score=match.score)
        # A peak under ncc_min_score (but at least ncc_verify_min_score) is refined, and kept
        # only when Lucas-Kanade verifies it (module docstring: re-acquisition).
        low = not good(match)
        ncc_local = np.asarray(from_level(match.pixel, L), dtype=np.float64)
        ncc_px = ncc_local + origin

        t = time.perf_counter()
        # Pixels invalid in one image only (saturation, a mask) near the target: both images
        # normalised again over the pixels valid in both (templates.consistent).
        matched, images = state, crop.lk_images
        both = consistent(state.anchor, crop, A_pred, ncc_local, p)
        if both is not None:
            again, crop_both = both
            matched = dataclasses.replace(
                state, anchor=again, fine=fine_stage.recut(state.fine, again)
            )
            images, masks = crop_both.lk_images, crop_both.masks
            timings["consistent"] = 1e3 * (time.perf_counter() - t)
            t = time.perf_counter()
        W, zncc, lk_reason = self._refine(
            matched, images, masks, np.hstack([A_pred, ncc_local[:, None]]), moved
        )
        if W is None and A_other is not None:
            # E.g. the steeper view of a tilted patch changes its foreshortening more than the
            # plane-facing prediction says (the last stops of an approach).
            W, zncc, lk_reason = self._refine(
                matched, images, masks, np.hstack([A_other, ncc_local[:, None]]), moved
            )
        timings["lk"] = 1e3 * (time.perf_counter() - t)
        warp0 = np.hstack([A_pred, ncc_px[:, None]])
        if low and (W is None or not zncc >= p.ncc_verify_min_zncc):
            return done("lost", "ncc_below_threshold", lost_state, ncc_score=match.score)
        if W is None:
            return done(
                "fallback",
                lk_reason,
                state.moved(A_pred, lost=False),
                pixel=ncc_px,
                warp=warp0,
                ncc_pixel=ncc_px,
                ncc_score=match.score,
            )

        W[:, 2] += origin
        notes = ["reacquired"] if state.lost else []
        if low:
            notes.append("low_ncc_verified")
        A_new = W[:, :2].copy()
        ref = zncc if math.isnan(state.zncc_ref) else state.zncc_ref
        faded = zncc < ref - p.reanchor_zncc_drop or zncc < p.reanchor_min_zncc
        # The last image tracked against older templates, where a retry would re-anchor
        # (none when the templates are cut here).
        self._last = _LastTracked(img, m, W[:, 2].copy(), A_new, geometry)
        if self._out_of_scale(A_new) or faded:
            anchor = cut_anchor(img, m, W[:, 2].copy(), p)
            fine = fine_stage.cut(anchor.small, W[:, 2], geometry, timings, anchor=anchor)
            new = _State(anchor, np.eye(2), lost=False, fine=fine)
            notes.append("reanchored")
            self._last = None
        elif match.score < p.reanchor_min_ncc:
            # Only the coarse search's template is re-cut (from this image's crop, normalised
            # at the present scale): its drift cannot reach the answer, which Lucas-Kanade
            # refines against its own templates.
            ncc = Anchor(
                pixel=W[:, 2].copy(),
                origin=origin,
                ncc_image=np.ascontiguousarray(crop.lk_images[L], dtype=np.float32),
                ncc_valid=np.asarray(masks[L], dtype=np.float32),
                lk=(),
                lk_fine=(),
            )
            new = dataclasses.replace(
                state, A=A_new, lost=False, ncc=ncc, ncc_warp=A_new, zncc_ref=ref
            )
            notes.append("ncc_reanchored")
        else:
            new = state.moved(A_new, lost=False, zncc_ref=ref)
        return done(
            "tracked",
            "+".join(notes),
            new,
            pixel=W[:, 2],
            warp=W,
            ncc_pixel=ncc_px,
            ncc_score=match.score,
            lk_zncc=zncc,
        )
