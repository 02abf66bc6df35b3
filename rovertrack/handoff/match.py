"""Masked matching of the synthetic body-camera image against the real one.

A template around the target in the synthetic image (:mod:`~rovertrack.handoff.reproject`)
is searched for in the real body image, ignoring the pixels without data on BOTH sides:

1. coarse: :func:`~rovertrack.tracking.ncc.ncc_search` with ``template_mask`` (the synthetic
   image's data mask) and ``image_mask`` (the body image's unsaturated pixels). Its masked
   score is Padfield's (2012) masked NCC: every sum (count, means, variances, cross term) is
   taken over the pixels valid in both the template and the image window, so a position is
   scored exactly as the zero-mean NCC of the overlap (``cv2.matchTemplate`` masks only the
   template). The window is the geometric prior's (:mod:`~rovertrack.handoff.geometric`).
2. fine: masked inverse-compositional affine Lucas-Kanade
   (:func:`~rovertrack.tracking.lk.make_template` with the synthetic mask,
   :func:`~rovertrack.tracking.lk.track_affine` with the body image's pyramid masks), from the
   NCC answer. The synthetic image is rendered in the body camera's geometry, so the warp
   starts at the identity and only corrects what the calibration got wrong.

The target's pixel in the synthetic image (``target_pixel``) need not be a pixel centre: the
NCC template is cut around the nearest pixel and the offset carried over; the LK template is
centred on it exactly. Failures are values (:class:`MatchResult`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.tracking import ncc as _ncc

__all__ = ["MatchParams", "MatchResult", "match_synthetic"]

MatchStatus = Literal["ok", "ncc_only", "failed"]


@dataclass(frozen=True)
class MatchParams:
    """Parameters of :func:`match_synthetic` (pixels are full-resolution body pixels).

    Attributes
    ----------
    ncc_template_half_px : int
        Half size of the NCC template. The paper: "as large as possible given the projection"
        (the synthetic view is the body camera's own, so context helps rather than hurts).
    lk_template_half_px : int
        Half size of the Lucas-Kanade template.
    lk_levels : int
        Pyramid levels of the refinement.
    min_valid_fraction : float
        Least fraction of the NCC template with synthetic data.
    ncc_min_score, ambiguity_margin : float
        As :func:`~rovertrack.tracking.ncc.ncc_search`.
    lk_min_zncc : float
        Least zero-mean NCC of the refined match.
    lk_max_offset_px : float
        Farthest the refinement may move from the NCC answer.
    lk_step_limit_px : float
        Lucas-Kanade's step limit per level (:func:`~rovertrack.tracking.lk.track_affine`).
    """

    ncc_template_half_px: int = 24
    lk_template_half_px: int = 16
    lk_levels: int = 2
    min_valid_fraction: float = 0.5
    ncc_min_score: float = 0.6
    ambiguity_margin: float = 0.03
    lk_min_zncc: float = 0.6
    lk_max_offset_px: float = 3.0
    lk_step_limit_px: float = 2.0


@dataclass(frozen=True, eq=False)
class MatchResult:
    """The outcome of :func:`match_synthetic`.

    Attributes
    ----------
    status : {"ok", "ncc_only", "failed"}
        ``"ncc_only"``: NCC matched but the refinement did not (``pixel`` is NCC's).
    reason : str
        ``""`` when ok; e.g. ``"template_without_data"``, ``"ncc_below_threshold"``,
        ``"ncc_ambiguous"``, ``"lk_step_limit"``, ``"lk_low_zncc"``, ``"lk_moved_too_far"``.
    pixel : (2,) ndarray of float64
        The target in the body image (NaN when failed).
    score : float
        The refined match's ZNCC when ok, else NCC's peak.
    ncc_pixel : (2,) ndarray of float64
    ncc_score : float
    lk_zncc : float
    warp : (2, 3) ndarray of float64
        LK's ``[A | t]`` (NaN unless ok).
    valid_fraction : float
        Fraction of the NCC template with synthetic data.
    """

    status: MatchStatus
    reason: str
    pixel: FloatArray
    score: float
    ncc_pixel: FloatArray
    ncc_score: float
    lk_zncc: float
    warp: FloatArray
    valid_fraction: float

    @property
    def ok(self) -> bool:
        """True when a pixel was found (refined or NCC only)."""
        return self.status != "failed"


def _nan2() -> FloatArray:
    return np.full(2, np.nan)


def _cut(
    image: NDArray[np.float32], mask: NDArray[np.bool_], centre: NDArray[np.int64], half: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """The (2 half + 1)^2 window around an integer centre; outside the image is invalid."""
    H, W = image.shape
    n = 2 * half + 1
    tpl = np.zeros((n, n), np.float32)
    tm = np.zeros((n, n), np.bool_)
    u0, v0 = int(centre[0]) - half, int(centre[1]) - half
    a0, b0 = max(v0, 0), max(u0, 0)
    a1, b1 = min(v0 + n, H), min(u0 + n, W)
    if a0 < a1 and b0 < b1:
        tpl[a0 - v0 : a1 - v0, b0 - u0 : b1 - u0] = image[a0:a1, b0:b1]
        tm[a0 - v0 : a1 - v0, b0 - u0 : b1 - u0] = mask[a0:a1, b0:b1]
    return tpl, tm


def match_synthetic(
    synthetic: NDArray[Any],
    synthetic_mask: NDArray[np.bool_],
    target_pixel: ArrayLike,
    image: NDArray[Any],
    prior_pixel: ArrayLike,
    search_half_px: tuple[float, float],
    *,
    image_mask: NDArray[np.bool_] | None = None,
    params: MatchParams | None = None,
) -> MatchResult:
    """Find the synthetic image's target in the real image (masked NCC, then masked LK).

    Parameters
    ----------
    synthetic : (H, W) ndarray
        The synthetic body image (:func:`~rovertrack.handoff.reproject.render_points`).
    synthetic_mask : (H, W) ndarray of bool
        True where it has data.
    target_pixel : (2,) array_like
        The target's (u, v) in the synthetic image.
    image : (H', W') ndarray
        The real body image.
    prior_pixel : (2,) array_like
        Predicted target (u, v) in ``image``: the centre of the search window.
    search_half_px : (float, float)
        Half width and height of the window of candidate target pixels.
    image_mask : (H', W') ndarray of bool, optional
        True where ``image`` is valid (e.g. unsaturated).
    params : MatchParams, optional

    Returns
    -------
    MatchResult

    Raises
    ------
    ShapeError
        For a mask not of its image's shape or pixels that are not two finite numbers.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> import cv2
    >>> real = cv2.GaussianBlur(rng.random((120, 120)).astype(np.float32), (0, 0), 1.5)
    >>> syn = np.roll(real, (3, -5), axis=(0, 1))  # the synthetic view is off by (-5, 3) px
    >>> mask = np.ones(syn.shape, bool); mask[:, :55] = False  # no data on its left half
    >>> m = match_synthetic(syn, mask, (60.0, 60.0), real, (60.0, 60.0), (10.0, 10.0))
    >>> m.status, np.round(m.pixel, 2).tolist()
    ('ok', [65.0, 57.0])
    """
    p = MatchParams() if params is None else params
    syn = np.asarray(synthetic, dtype=np.float32)
    img = np.asarray(image, dtype=np.float32)
    smask = np.asarray(synthetic_mask, dtype=np.bool_)
    if smask.shape != syn.shape:
        msg = (
            f"synthetic_mask: expected shape {syn.shape} (the synthetic image's), got {smask.shape}"
        )
        raise ShapeError(msg)
    imask = np.isfinite(img) if image_mask is None else np.asarray(image_mask, dtype=np.bool_)
    if imask.shape != img.shape:
        msg = f"image_mask: expected shape {img.shape} (the image's), got {imask.shape}"
        raise ShapeError(msg)
    t = np.asarray(target_pixel, dtype=np.float64)
    c = np.asarray(prior_pixel, dtype=np.float64)
    for name, x in (("target_pixel", t), ("prior_pixel", c)):
        if x.shape != (2,) or not np.all(np.isfinite(x)):
            msg = f"{name}: expected two finite numbers (u, v), got {x!r:.60}"
            raise ShapeError(msg)

    def failed(reason: str, score: float = math.nan, frac: float = math.nan) -> MatchResult:
        n2 = _nan2()
        return MatchResult(
            "failed", reason, n2, score, n2, score, math.nan, np.full((2, 3), np.nan), frac
        )

    ti = np.rint(t).astype(np.int64)
    tpl, tmask = _cut(syn, smask, ti, p.ncc_template_half_px)
    frac = float(tmask.mean())
    if frac < p.min_valid_fraction:
        return failed("template_without_data", frac=frac)
    off = t - ti  # target relative to the template's centre pixel
    match = _ncc.ncc_search(
        img,
        tpl,
        c - off,
        search_half_px,
        image_mask=imask,
        template_mask=tmask,
        min_score=p.ncc_min_score,
        ambiguity_margin=p.ambiguity_margin,
    )
    if not match.ok:
        why = match.reason if match.reason.startswith("ncc_") else f"ncc_{match.reason}"
        return failed(why, match.score, frac)
    ncc_px = np.asarray(match.pixel) + off

    from rovertrack.tracking.lk import make_template, track_affine
    from rovertrack.tracking.pyramid import build_pyramid

    def ncc_only(reason: str, zncc: float = math.nan) -> MatchResult:
        return MatchResult(
            "ncc_only",
            reason,
            ncc_px.copy(),
            match.score,
            ncc_px,
            match.score,
            zncc,
            np.full((2, 3), np.nan),
            frac,
        )

    H, W = syn.shape
    if not (-0.5 <= t[0] <= W - 0.5 and -0.5 <= t[1] <= H - 0.5):
        return ncc_only("lk_target_outside_synthetic")
    levels = int(p.lk_levels)
    lk_tpl = make_template(syn, t, int(p.lk_template_half_px), levels=levels, mask=smask)
    # The pyramid of the real image around the answer only.
    r = int(p.lk_template_half_px * 2 + p.lk_max_offset_px + 4 * 2**levels)
    cu, cv = (round(float(x)) for x in ncc_px)
    v0, v1 = max(cv - r, 0), min(cv + r + 1, img.shape[0])
    u0, u1 = max(cu - r, 0), min(cu + r + 1, img.shape[1])
    if v0 >= v1 or u0 >= u1:
        return ncc_only("lk_outside_image")
    pyr, masks = build_pyramid(img[v0:v1, u0:u1], levels, mask=imask[v0:v1, u0:u1])
    origin = np.array([u0, v0], dtype=np.float64)
    warp0 = np.hstack([np.eye(2), (ncc_px - origin)[:, None]])
    lk = track_affine(lk_tpl, pyr, warp0, masks=masks, step_limit_px=p.lk_step_limit_px)
    if lk.status != "ok":
        return ncc_only(f"lk_{lk.status}", lk.zncc)
    if not (lk.zncc >= p.lk_min_zncc):
        return ncc_only("lk_low_zncc", lk.zncc)
    px = lk.pixel + origin
    if float(np.hypot(*(px - ncc_px))) > p.lk_max_offset_px:
        return ncc_only("lk_moved_too_far", lk.zncc)
    warp = lk.warp.copy()
    warp[:, 2] = px
    return MatchResult(
        "ok", "", px, float(lk.zncc), ncc_px, match.score, float(lk.zncc), warp, frac
    )
