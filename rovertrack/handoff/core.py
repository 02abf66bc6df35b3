"""The handoff on arrays and models: a cloud into a body camera, matched; a registration.

:func:`image_handoff` is the paper's handoff (section 4): the mast's dense stereo cloud,
already in the body image's rover frame, is rendered into the body camera through its logged
model (:func:`~rovertrack.handoff.reproject.render_points`); the target's 3D point projected
through the same model is its pixel in that synthetic image; a masked template match
(:func:`~rovertrack.handoff.match.match_synthetic`) finds that template in the real image.
Calibration errors move the synthetic view and its target alike, so the match sees through
them.

:func:`registration_model` registers the body pair's own stereo cloud to the mast cloud
(:func:`rovertrack.registration.register`, the paper's suggested improvement) and returns the
corrected body model. Both are pure: files are the caller's business
(:mod:`~rovertrack.handoff.handoff`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.handoff.match import MatchParams, MatchResult, match_synthetic
from rovertrack.handoff.reproject import Rendering, render_points

__all__ = ["ImageHandoff", "image_handoff", "move_points", "registration_model"]


def move_points(T_to_from_from: ArrayLike, points: ArrayLike) -> FloatArray:
    """``points`` (N, 3) moved by a rigid ``T`` (no copy when ``T`` is the identity: a handoff
    at the stop where the mast cloud was made).

    Examples
    --------
    >>> T = np.eye(4); T[0, 3] = 1.0
    >>> move_points(T, [[0.0, 0.0, 0.0]]).tolist()
    [[1.0, 0.0, 0.0]]
    """
    T = np.asarray(T_to_from_from, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64)
    if np.array_equal(T, np.eye(4)):
        return P
    out: FloatArray = P @ T[:3, :3].T + T[:3, 3]
    return out


@dataclass(frozen=True, eq=False)
class ImageHandoff:
    """What :func:`image_handoff` found.

    Attributes
    ----------
    match : MatchResult
    rendering : Rendering
        The synthetic body image and its data mask.
    synthetic_pixel : (2,) ndarray of float64
        The target's pixel in the synthetic image (NaN when it does not project).
    timings_ms : dict of str to float
        ``"render"`` and ``"match"``.
    """

    match: MatchResult
    rendering: Rendering
    synthetic_pixel: FloatArray
    timings_ms: dict[str, float] = field(default_factory=dict)


def image_handoff(
    points: ArrayLike,
    intensities: ArrayLike,
    body_model: CameraModel,
    body_image: NDArray[Any],
    target_point: ArrayLike,
    prior_pixel: ArrayLike,
    search_half_px: tuple[float, float],
    *,
    body_mask: NDArray[np.bool_] | None = None,
    params: MatchParams | None = None,
    render_options: dict[str, Any] | None = None,
) -> ImageHandoff:
    """Hand a 3D target over to a body camera by matching a synthetic view of it.

    Parameters
    ----------
    points : (N, 3) array_like, metres
        The source cloud (mast dense stereo) in ``body_model``'s frame; NaN rows skipped.
    intensities : (N,) array_like
    body_model : CameraModel
        The body camera as the rover knows it, in the frame of ``points``.
    body_image : (H, W) ndarray
        The real body image.
    target_point : (3,) array_like, metres
        The target, same frame.
    prior_pixel : (2,) array_like
        Search-window centre in the body image (the geometric handoff).
    search_half_px : (float, float)
        Half width and height of the window.
    body_mask : (H, W) ndarray of bool, optional
        Valid pixels of the body image (unsaturated).
    params : MatchParams, optional
    render_options : dict, optional
        Keyword options of :func:`~rovertrack.handoff.reproject.render_points`.

    Returns
    -------
    ImageHandoff
        ``match.status == "failed"`` with reason ``"target_not_in_synthetic"`` when the
        target does not project into the body camera, ``"empty_overlap"`` when no source
        point does.
    """
    t0 = time.perf_counter()
    rendering = render_points(points, intensities, body_model, **(render_options or {}))
    t_render = 1e3 * (time.perf_counter() - t0)
    with np.errstate(invalid="ignore"):
        syn_px = np.asarray(body_model.project(np.asarray(target_point, dtype=np.float64)))
    nan2 = np.full(2, np.nan)

    def failed(reason: str) -> ImageHandoff:
        m = MatchResult(
            "failed", reason, nan2, np.nan, nan2, np.nan, np.nan, np.full((2, 3), np.nan), 0.0
        )
        return ImageHandoff(m, rendering, syn_px, {"render": t_render, "match": 0.0})

    if rendering.n_points == 0 or not rendering.mask.any():
        return failed("empty_overlap")
    W, H = body_model.image_size
    if not (
        np.all(np.isfinite(syn_px))
        and -0.5 <= syn_px[0] <= W - 0.5
        and -0.5 <= syn_px[1] <= H - 0.5
    ):
        return failed("target_not_in_synthetic")
    if not np.all(np.isfinite(np.asarray(prior_pixel, dtype=np.float64))):
        return failed("no_prior")
    t1 = time.perf_counter()
    match = match_synthetic(
        rendering.image,
        rendering.mask,
        syn_px,
        body_image,
        prior_pixel,
        search_half_px,
        image_mask=body_mask,
        params=params,
    )
    t_match = 1e3 * (time.perf_counter() - t1)
    return ImageHandoff(match, rendering, syn_px, {"render": t_render, "match": t_match})


def registration_model(
    body_points: ArrayLike,
    mast_points: ArrayLike,
    body_model: CameraModel,
    *,
    body_colors: ArrayLike | None = None,
    mast_colors: ArrayLike | None = None,
    method: str = "auto",
    voxel_m: float = 0.01,
) -> tuple[CameraModel | None, Any]:
    """The body model corrected by registering the body cloud to the mast cloud.

    Parameters
    ----------
    body_points : (N, 3) array_like, metres
        The body pair's stereo cloud computed with the logged body models (frame ``rover'``
        of :mod:`rovertrack.registration.correction`).
    mast_points : (M, 3) array_like, metres
        The mast cloud, same rover frame as the body image's pose.
    body_model : CameraModel
        The logged body model in that frame.
    body_colors, mast_colors : array_like, optional
        Intensities (for colored ICP).
    method : str
        :func:`rovertrack.registration.register`'s method.
    voxel_m : float

    Returns
    -------
    model : CameraModel or None
        The corrected model (``None`` when registration is not available or its status is
        not ``"ok"``).
    result : RegistrationResult or str
        The registration's result, or the reason it did not run
        (``"registration_not_available: ..."``).
    """
    try:
        from rovertrack.registration import corrected_model, register
    except ImportError as err:  # the package is optional (helper R's stage)
        return None, f"registration_not_available: {err}"
    b = np.asarray(body_points, dtype=np.float64)
    m = np.asarray(mast_points, dtype=np.float64)
    res = register(
        b,
        m,
        method=method,  # type: ignore[arg-type]
        source_colors=body_colors,
        target_colors=mast_colors,
        voxel_m=voxel_m,
    )
    if res.status != "ok":
        return None, res
    return corrected_model(body_model, res), res
