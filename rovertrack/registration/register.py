"""Rigid registration of two terrain point clouds (Deans et al. 2003): :func:`register`.

The body (hazard) camera stereo cloud is aligned with the mast stereo cloud; the transform
that aligns them corrects the body camera's extrinsic (see
:mod:`rovertrack.registration.correction`). Steps:

1. drop NaN rows; crop each cloud to the other's bounding box (under the prior) grown by
   ``crop_margin_m``, so that a hazard camera's 50 m wide view shrinks to the mast
   footprint; voxel centroids at ``voxel_m``;
2. voxel pyramids (``voxel_m`` x 1, 2, 4) with normals, turned the same way in both clouds;
3. the chosen method, coarse to fine: point-to-plane ICP, colored ICP, or FPFH + RANSAC
   (global, independent of the prior) followed by point-to-plane ICP; ``"auto"`` starts
   from the prior and searches globally only when the prior looks poor: when its fitness on
   the coarsest level is below ``min_fitness`` the global search replaces ICP from the prior;
   when the local result is not ``"ok"`` or ICP moved some point farther than twice its
   coarsest correspondence distance (it started outside its basin), the global answer is
   computed too and the better of the two (more partners, then lower RMSE) is kept.
   Each ICP distance runs on the coarsest level with enough points (a small body-camera
   patch has only a few dozen 4 cm voxels, on which point-to-plane ICP wanders off), and a
   step that loses partners is refused;
4. fitness and RMSE on the finest level in both directions; the status.

Low fitness, too few points and empty overlap are results (status and reason), not
exceptions; only bad arguments raise.
"""

from __future__ import annotations

import time
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ConfigError
from rovertrack.geometry.se3 import check_T
from rovertrack.registration import _open3d as o3r
from rovertrack.registration._options import METHODS, Settings, settings
from rovertrack.registration.clouds import as_cloud, bounds, box_mask
from rovertrack.registration.result import RegistrationResult, RegistrationStatus

__all__ = ["METHODS", "Method", "register"]

Method = Literal["auto", "point_to_plane", "colored", "fpfh_ransac"]
assert get_args(Method) == METHODS

# The global search runs on this pyramid level (2: voxels of 4 x voxel_m).
_GLOBAL_LEVEL = 2
# "auto" distrusts an ICP answer that moved a point farther than this many coarsest
# correspondence distances from where the prior put it (it started outside its basin).
_BASIN_DISTANCES = 2.0
# ICP runs a coarse distance on a finer level where a cloud has fewer points than this, and
# refuses a step that keeps fewer than this fraction of the partners it started with.
_MIN_LEVEL_POINTS = 500
_KEEP_FRACTION = 0.95
# RANSAC's inlier distance, in voxels of its level.
_RANSAC_DISTANCE_VOXELS = 1.5


def _up_axes(target: FloatArray, T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A common normal orientation: the target's least-variance axis, and it in the source."""
    c = np.cov(target.T) if len(target) > 3 else np.eye(3)
    w, vecs = np.linalg.eigh(c)
    up_t = vecs[:, int(np.argmin(w))]
    up_t = up_t if up_t[int(np.argmax(np.abs(up_t)))] > 0 else -up_t
    return T[:3, :3].T @ up_t, up_t


def _crop_masks(
    source: FloatArray, target: FloatArray, T: FloatArray, margin_m: float | None
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Keep the source points inside the target's box (under ``T``) grown by the margin, and
    the target points inside the box of those kept source points, grown the same."""
    if margin_m is None or not len(source) or not len(target):
        return np.ones(len(source), dtype=bool), np.ones(len(target), dtype=bool)
    keep_s = box_mask(source, *bounds(target), margin_m=margin_m, T=T)
    if not keep_s.any():
        return keep_s, np.zeros(len(target), dtype=bool)
    keep_t = box_mask(target, *bounds(source[keep_s], T), margin_m=margin_m)
    return keep_s, keep_t


def _select(
    points: FloatArray, colors: FloatArray | None, keep: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray | None]:
    """The kept rows (no copy when all are kept)."""
    if keep.all():
        return points, colors
    return points[keep], None if colors is None else colors[keep]


def _status(ev: dict[str, float], o: Settings) -> tuple[RegistrationStatus, str, float, float, int]:
    """Status, reason and the (fitness, rmse, pairs) of the better covered direction."""
    side = "source" if ev["fitness_source"] >= ev["fitness_target"] else "target"
    fitness, rmse, pairs = ev[f"fitness_{side}"], ev[f"rmse_{side}"], int(ev[f"pairs_{side}"])
    if pairs == 0:
        return "poor", "no_overlap", 0.0, float("nan"), 0
    why = []
    if fitness < o.min_fitness:
        why.append("low_fitness")
    if rmse > o.max_rmse_m:
        why.append("high_rmse")
    return ("poor" if why else "ok"), "+".join(why), fitness, rmse, pairs


def register(
    source_points: ArrayLike,
    target_points: ArrayLike,
    *,
    T_target_from_source_init: ArrayLike | None = None,
    method: Method = "auto",
    source_colors: ArrayLike | None = None,
    target_colors: ArrayLike | None = None,
    voxel_m: float = 0.01,
    max_correspondence_m: float | None = None,
    min_fitness: float = 0.5,
    max_rmse_m: float | None = None,
    crop_margin_m: float | None = 0.5,
    min_points: int = 50,
    max_iterations: int = 50,
    ransac_iterations: int = 100_000,
    ransac_confidence: float = 0.999,
    lambda_geometric: float = 0.968,
    seed: int = 0,
) -> RegistrationResult:
    """Align a source cloud with a target cloud: the rigid ``T_target_from_source``.

    Parameters
    ----------
    source_points, target_points : (N, 3), (M, 3) array_like of float64, metres
        The clouds, each in its own frame; rows with NaN are dropped.
    T_target_from_source_init : (4, 4) array_like, optional
        The prior (identity by default): for the handoff, the body cloud in the rover frame
        as the logged extrinsic puts it is already "in the target frame" and the prior is
        the identity.
    method : {"auto", "point_to_plane", "colored", "fpfh_ransac"}
        ``"point_to_plane"``: ICP from the prior; ``"colored"``: colored ICP from the prior
        (needs both colour arrays); ``"fpfh_ransac"``: FPFH + RANSAC (global, the prior only
        crops and orients), then point-to-plane ICP; ``"auto"``: point-to-plane from the
        prior, and FPFH + RANSAC then ICP when the prior looks poor (see the module
        docstring; the better answer is kept).
    source_colors, target_colors : (N,), (M,) or (N, 3), (M, 3) array_like in [0, 1], optional
        Intensities or RGB of the points (used by ``"colored"``).
    voxel_m : float
        Finest voxel size, metres; the pyramid has voxels of 1, 2 and 4 times it. The default,
        1 cm, is what keeps the answer within 0.1 deg of the truth on simulated handoff clouds:
        with 2 cm voxels the voxel centroids alone bias the optimum by 0.03-0.05 deg
        (``bench/bench_registration.py``).
    max_correspondence_m : float, optional
        Largest distance between partners at the finest level, metres (``2 * voxel_m`` by
        default); coarser levels use 2 and 4 times it. Fitness and RMSE are measured with it.
    min_fitness : float
        Below this fitness the status is ``"poor"`` with reason ``"low_fitness"``.
    max_rmse_m : float, optional
        Above this inlier RMSE the status is ``"poor"`` (``"high_rmse"``); default half of
        ``max_correspondence_m``.
    crop_margin_m : float or None
        Margin of the mutual bounding-box crop, metres; it must cover the prior's error.
        None: no crop.
    min_points : int
        Fewer points than this in either cloud after cropping and downsampling: ``"failed"``,
        ``"too_few_points"``.
    max_iterations : int
        ICP iterations per pyramid level.
    ransac_iterations, ransac_confidence : int, float
        Open3D's RANSAC convergence criteria.
    lambda_geometric : float
        Weight of the geometric term in colored ICP, in [0, 1].
    seed : int
        Seed of Open3D's random generator, set before the RANSAC search.

    Returns
    -------
    RegistrationResult
        With ``status`` ``"ok"``, ``"poor"`` or ``"failed"`` and a ``reason``.

    Raises
    ------
    ShapeError
        A cloud or a colour array of the wrong shape (naming the argument), a prior that is
        not a rigid transform.
    ConfigError
        An unknown method, a non-positive size, ``method="colored"`` without colours.

    Notes
    -----
    Open3D runs RANSAC on several threads. With the seed set, repeated runs here give the
    same answer (``tests/registration/test_register.py``), but Open3D reports cases where
    thread scheduling changes which hypothesis wins (isl-org/Open3D#7475); such answers
    differ within the RANSAC distance, and the ICP refinement that follows brings them to
    the same minimum within its tolerance.
    """
    t0 = time.perf_counter()
    o = settings(
        method, voxel_m, max_correspondence_m, max_rmse_m, crop_margin_m, min_fitness,
        lambda_geometric, ransac_confidence, min_points, max_iterations, ransac_iterations, seed,
    )  # fmt: skip
    T0 = (
        np.eye(4)
        if T_target_from_source_init is None
        else check_T(T_target_from_source_init, "T_target_from_source_init")
    )
    src, src_c = as_cloud(
        source_points, source_colors, name="source_points", colors_name="source_colors"
    )
    tgt, tgt_c = as_cloud(
        target_points, target_colors, name="target_points", colors_name="target_colors"
    )
    if method == "colored" and (src_c is None or tgt_c is None):
        msg = "method='colored': needs source_colors and target_colors"
        raise ConfigError(msg)
    if method != "colored":
        src_c = tgt_c = None  # only colored ICP uses them; converting them costs time

    def failed(reason: str, n_s: int, n_t: int) -> RegistrationResult:
        ms = {"total": 1e3 * (time.perf_counter() - t0)}
        return RegistrationResult(T0, 0.0, float("nan"), 0, str(method), "failed", reason,
                                  n_source=n_s, n_target=n_t, timings_ms=ms)  # fmt: skip

    timings: dict[str, float] = {}
    voxels, dists, n_min = o.voxels_m, o.distances_m, o.min_points
    if len(src) < n_min or len(tgt) < n_min:
        return failed("too_few_points", len(src), len(tgt))
    keep_s, keep_t = _crop_masks(src, tgt, T0, o.crop_margin_m)
    if keep_s.sum() < n_min or keep_t.sum() < n_min:  # enough points, but not near each other
        return failed("no_overlap", int(keep_s.sum()), int(keep_t.sum()))
    src, src_c = o3r.downsample(*_select(src, src_c, keep_s), voxels[0])
    tgt, tgt_c = o3r.downsample(*_select(tgt, tgt_c, keep_t), voxels[0])
    if len(src) < n_min or len(tgt) < n_min:
        return failed("too_few_points", len(src), len(tgt))
    up_s, up_t = _up_axes(tgt, T0)
    ps = o3r.pyramid(src, src_c, voxels, up_s, normals_at=(_GLOBAL_LEVEL,))
    pt = o3r.pyramid(tgt, tgt_c, voxels, up_t)
    n_s, n_t = len(ps[0]), len(pt[0])
    timings["prepare"] = 1e3 * (time.perf_counter() - t0)

    t = time.perf_counter()
    prior = o3r.evaluate(ps[0], pt[0], T0, dists[0])
    prior_fit = max(prior["fitness_source"], prior["fitness_target"])
    prior_rmse = _status(prior, o)[3]
    coarse = o3r.evaluate(ps[-1], pt[-1], T0, dists[-1])
    prior_poor = max(coarse["fitness_source"], coarse["fitness_target"]) < o.min_fitness
    timings["prior"] = 1e3 * (time.perf_counter() - t)

    def local(T_init: FloatArray, colored: bool) -> FloatArray:
        if colored:
            return o3r.icp_colored(ps, pt, T_init, dists, max_iterations=o.max_iterations,
                                   lambda_geometric=o.lambda_geometric,
                                   min_level_points=_MIN_LEVEL_POINTS,
                                   keep_fraction=_KEEP_FRACTION)  # fmt: skip
        return o3r.icp_point_to_plane(ps, pt, T_init, dists, max_iterations=o.max_iterations,
                                      min_level_points=_MIN_LEVEL_POINTS,
                                      keep_fraction=_KEEP_FRACTION)  # fmt: skip

    def global_search() -> tuple[FloatArray, int]:
        t = time.perf_counter()
        T, pairs = o3r.fpfh_ransac(
            ps[_GLOBAL_LEVEL], pt[_GLOBAL_LEVEL], T0,
            distance_m=_RANSAC_DISTANCE_VOXELS * voxels[_GLOBAL_LEVEL], seed=o.seed,
            max_iterations=o.ransac_iterations, confidence=o.ransac_confidence,
        )  # fmt: skip
        timings["global"] = timings.get("global", 0.0) + 1e3 * (time.perf_counter() - t)
        return T, pairs

    t = time.perf_counter()
    T_g, pairs = T0, 0
    if method == "fpfh_ransac" or (method == "auto" and prior_poor):
        T_g, pairs = global_search()
        if pairs == 0 and method == "fpfh_ransac":
            return failed("no_global_match", n_s, n_t)
        t = time.perf_counter()
    if pairs:
        T, used = local(T_g, False), "fpfh_ransac+point_to_plane"
    else:  # local methods, and "auto" whose prior looked poor but found no global match
        colored = method == "colored"
        T, used = local(T0, colored), "colored" if colored else "point_to_plane"
    ev = o3r.evaluate(ps[0], pt[0], T, dists[0])
    timings["refine"] = 1e3 * (time.perf_counter() - t)
    if (
        method == "auto"
        and not prior_poor
        and (
            _status(ev, o)[0] != "ok"
            or o3r.motion(o3r.points(ps[-1]), T0, T) > _BASIN_DISTANCES * dists[-1]
        )
    ):  # a poor prior: the local answer is suspect, search globally and keep the better
        T_g, pairs = global_search()
        if pairs:
            t = time.perf_counter()
            T_r = local(T_g, False)
            ev_r = o3r.evaluate(ps[0], pt[0], T_r, dists[0])
            timings["refine"] += 1e3 * (time.perf_counter() - t)
            if _better(ev_r, ev):
                T, ev, used = T_r, ev_r, "fpfh_ransac+point_to_plane"
    status, reason, fitness, rmse, n_pairs = _status(ev, o)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    return RegistrationResult(
        T, fitness, rmse, n_pairs, used, status, reason,
        fitness_source=ev["fitness_source"], fitness_target=ev["fitness_target"],
        n_source=n_s, n_target=n_t, prior_fitness=prior_fit, prior_rmse_m=prior_rmse,
        timings_ms=timings,
    )  # fmt: skip


def _better(a: dict[str, float], b: dict[str, float]) -> bool:
    """Whether evaluation ``a`` beats ``b``: more partners, then a lower RMSE."""
    pa = max(a["pairs_source"], a["pairs_target"])
    pb = max(b["pairs_source"], b["pairs_target"])
    if pa != pb:
        return pa > pb
    ra = min(a["rmse_source"], a["rmse_target"])
    rb = min(b["rmse_source"], b["rmse_target"])
    return bool(ra < rb)
