"""The Open3D side of registration: clouds, pyramids, ICP variants, FPFH + RANSAC.

Every function imports Open3D itself, so that importing :mod:`rovertrack.registration` stays
cheap; nothing outside this package imports Open3D for registration. Arrays in, arrays out:
callers see numpy transforms and numbers, never Open3D objects, except the opaque
:class:`Level` that carries one scale of a cloud between these functions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rovertrack.calib.base import FloatArray

__all__ = [
    "Level",
    "downsample",
    "evaluate",
    "fpfh_ransac",
    "icp_colored",
    "icp_point_to_plane",
    "motion",
    "points",
    "pyramid",
]

# Normals from neighbours within this many voxels (and at most _NORMAL_NN of them).
_NORMAL_RADIUS_VOXELS = 2.5
_NORMAL_NN = 30
# FPFH descriptors over this many voxels of the feature scale (Rusu et al. 2009 use ~5x the
# normal radius); at most _FPFH_NN neighbours.
_FPFH_RADIUS_VOXELS = 5.0
_FPFH_NN = 100


def _o3d() -> Any:
    import open3d as o3d

    return o3d


@dataclass(frozen=True)
class Level:
    """One scale of a cloud: an Open3D point cloud with normals (and colours) and its voxel."""

    cloud: Any
    voxel_m: float

    def __len__(self) -> int:
        return len(self.cloud.points)


def _cloud(points: FloatArray, colors: FloatArray | None) -> Any:
    o3d = _o3d()
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    if colors is not None:
        rgb = colors if colors.ndim == 2 else np.repeat(colors[:, None], 3, axis=1)
        pc.colors = o3d.utility.Vector3dVector(np.ascontiguousarray(rgb, dtype=np.float64))
    return pc


def downsample(
    points: FloatArray, colors: FloatArray | None, voxel_m: float
) -> tuple[FloatArray, FloatArray | None]:
    """Voxel centroids of a cloud (and the mean colour of each voxel).

    Returns
    -------
    points : (M, 3) ndarray of float64, metres
    colors : (M,) or (M, 3) ndarray of float64 (as given), or None
    """
    pc = _cloud(points, colors).voxel_down_sample(voxel_m)
    p = np.asarray(pc.points, dtype=np.float64)
    if colors is None:
        return p, None
    c = np.asarray(pc.colors, dtype=np.float64)
    return p, (c if colors.ndim == 2 else c[:, 0].copy())


def pyramid(
    points: FloatArray,
    colors: FloatArray | None,
    voxels_m: tuple[float, ...],
    up: FloatArray,
    *,
    normals_at: tuple[int, ...] | None = None,
) -> list[Level]:
    """A cloud at several voxel sizes, finest first, with normals turned towards ``up``.

    Parameters
    ----------
    points : (N, 3) ndarray of float64, metres
        Already downsampled to ``voxels_m[0]`` (see :func:`downsample`): it is level 0.
    colors : (N,) or (N, 3) ndarray of float64 in [0, 1], or None
        Intensities are copied into the three channels Open3D expects.
    voxels_m : tuple of float, increasing
        Voxel sizes; each coarser level is made from the level before it.
    up : (3,) ndarray of float64
        Normals are flipped to have a non-negative component along ``up`` (their sign is
        otherwise arbitrary; FPFH and point-to-plane need them consistent in both clouds).
    normals_at : tuple of int, optional
        The levels that get normals (all by default). ICP needs them only on the target,
        FPFH on both clouds at its level; they are the largest cost of a pyramid.
    """
    o3d = _o3d()
    levels: list[Level] = []
    pc = _cloud(points, colors)
    for k, v in enumerate(voxels_m):
        if k:
            pc = pc.voxel_down_sample(v)
        if normals_at is not None and k not in normals_at:
            levels.append(Level(pc, float(v)))
            continue
        pc.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(
                radius=_NORMAL_RADIUS_VOXELS * v, max_nn=_NORMAL_NN
            )
        )
        if len(pc.points):
            n = np.asarray(pc.normals)
            flip = n @ up < 0.0
            n[flip] *= -1.0  # a view on Open3D's buffer: flips in place
        levels.append(Level(pc, float(v)))
    return levels


def points(level: Level) -> FloatArray:
    """The points of a level, ``(N, 3)`` float64 metres (a copy)."""
    return np.array(level.cloud.points, dtype=np.float64)


def evaluate(
    source: Level, target: Level, T: FloatArray, max_distance_m: float
) -> dict[str, float]:
    """Open3D's fitness and inlier RMSE of ``T`` in both directions.

    Returns
    -------
    dict
        ``fitness_source``, ``rmse_source``, ``pairs_source`` (source points with a target
        partner within ``max_distance_m``), the same with ``_target`` for the other direction.
        RMSE is NaN without partners.
    """
    reg = _o3d().pipelines.registration
    fwd = reg.evaluate_registration(source.cloud, target.cloud, max_distance_m, T)
    back = reg.evaluate_registration(target.cloud, source.cloud, max_distance_m, np.linalg.inv(T))
    out: dict[str, float] = {}
    for key, r in (("source", fwd), ("target", back)):
        pairs = len(r.correspondence_set)
        out[f"fitness_{key}"] = float(r.fitness)
        out[f"rmse_{key}"] = float(r.inlier_rmse) if pairs else float("nan")
        out[f"pairs_{key}"] = float(pairs)
    return out


def _criteria(max_iterations: int) -> Any:
    reg = _o3d().pipelines.registration
    return reg.ICPConvergenceCriteria(
        relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=max_iterations
    )


def motion(points: FloatArray, T_a: FloatArray, T_b: FloatArray) -> float:
    """Largest distance between a point moved by ``T_a`` and by ``T_b``, metres."""
    if not len(points):
        return 0.0
    d = points @ (T_b[:3, :3] - T_a[:3, :3]).T + (T_b[:3, 3] - T_a[:3, 3])
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))


def _pairs(source: Level, target: Level, T: FloatArray, distance_m: float) -> int:
    """Source points of ``source`` with a partner in ``target`` within the distance."""
    reg = _o3d().pipelines.registration
    return len(
        reg.evaluate_registration(source.cloud, target.cloud, distance_m, T).correspondence_set
    )


def _coarse_to_fine(
    sources: list[Level],
    targets: list[Level],
    T_init: FloatArray,
    distances_m: tuple[float, ...],
    step: Callable[[int, float, FloatArray], FloatArray],
    *,
    min_level_points: int,
    keep_fraction: float,
) -> FloatArray:
    """Run ``step(level, distance, T) -> T`` for the distances from the largest down.

    Distance ``k`` runs on level ``k`` when both clouds have at least ``min_level_points``
    points there, else on the nearest finer level that has (level 0 at the end): on a few
    dozen voxels of a small, nearly flat patch the normals are noise and the point-to-plane
    system is singular along the ground, so ICP wanders off. A step after which fewer than
    ``keep_fraction`` of the partners it started with remain (at its distance, on its level)
    made the alignment worse and is refused: the transform stays where it was.
    """
    T = np.array(T_init, dtype=np.float64)
    for k in range(len(distances_m) - 1, -1, -1):
        j = next(
            (
                i
                for i in range(k, 0, -1)
                if min(len(sources[i]), len(targets[i])) >= min_level_points
            ),
            0,
        )
        if min(len(sources[j]), len(targets[j])) < 3:
            continue
        before = _pairs(sources[j], targets[j], T, distances_m[k])
        T_new = step(j, distances_m[k], T)
        if _pairs(sources[j], targets[j], T_new, distances_m[k]) >= keep_fraction * before:
            T = T_new
    return T


def icp_point_to_plane(
    sources: list[Level],
    targets: list[Level],
    T_init: FloatArray,
    distances_m: tuple[float, ...],
    *,
    max_iterations: int,
    min_level_points: int,
    keep_fraction: float,
) -> FloatArray:
    """Coarse-to-fine point-to-plane ICP with a Tukey kernel; the refined transform.

    Correspondences up to ``distances_m[k]`` on level ``k`` of both pyramids (the kernel's
    scale is half of it), coarse to fine; small levels and wild steps as in
    :func:`_coarse_to_fine`.
    """
    reg = _o3d().pipelines.registration

    def step(k: int, d: float, T: FloatArray) -> FloatArray:
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.5 * d))
        r = reg.registration_icp(
            sources[k].cloud, targets[k].cloud, d, T, est, _criteria(max_iterations)
        )
        return np.array(r.transformation, dtype=np.float64)

    return _coarse_to_fine(
        sources, targets, T_init, distances_m, step,
        min_level_points=min_level_points, keep_fraction=keep_fraction,
    )  # fmt: skip


def icp_colored(
    sources: list[Level],
    targets: list[Level],
    T_init: FloatArray,
    distances_m: tuple[float, ...],
    *,
    max_iterations: int,
    lambda_geometric: float,
    min_level_points: int,
    keep_fraction: float,
) -> FloatArray:
    """Coarse-to-fine colored ICP (Park, Zhou and Koltun 2017); the refined transform.

    Intensity gradients pin the motion along flat, textured ground that point-to-plane ICP
    leaves loose; ``lambda_geometric`` weighs the geometric term against the photometric one.
    """
    reg = _o3d().pipelines.registration

    def step(k: int, d: float, T: FloatArray) -> FloatArray:
        est = reg.TransformationEstimationForColoredICP(
            lambda_geometric=lambda_geometric, kernel=reg.TukeyLoss(k=0.5 * d)
        )
        r = reg.registration_colored_icp(
            sources[k].cloud, targets[k].cloud, d, T, est, _criteria(max_iterations)
        )
        return np.array(r.transformation, dtype=np.float64)

    return _coarse_to_fine(
        sources, targets, T_init, distances_m, step,
        min_level_points=min_level_points, keep_fraction=keep_fraction,
    )  # fmt: skip


def fpfh_ransac(
    source: Level,
    target: Level,
    T_init: FloatArray,
    *,
    distance_m: float,
    seed: int,
    max_iterations: int,
    confidence: float,
) -> tuple[FloatArray, int]:
    """Global registration: FPFH features matched by RANSAC on one level of each cloud.

    The source is moved by ``T_init`` first (so that normals and features are computed in a
    frame close to the target's) and the answer composed back. Open3D's random generator is
    seeded with ``seed`` before the search.

    Returns
    -------
    T_target_from_source : (4, 4) ndarray of float64
    pairs : int
        RANSAC's inlier correspondences (0: no transform found; ``T_init`` is returned).
    """
    o3d = _o3d()
    reg = o3d.pipelines.registration
    v = source.voxel_m
    param = o3d.geometry.KDTreeSearchParamHybrid(radius=_FPFH_RADIUS_VOXELS * v, max_nn=_FPFH_NN)
    src = o3d.geometry.PointCloud(source.cloud).transform(T_init)
    f_src = reg.compute_fpfh_feature(src, param)
    f_tgt = reg.compute_fpfh_feature(target.cloud, param)
    checkers = [
        reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
        reg.CorrespondenceCheckerBasedOnDistance(distance_m),
    ]
    o3d.utility.random.seed(int(seed))
    r = reg.registration_ransac_based_on_feature_matching(
        src,
        target.cloud,
        f_src,
        f_tgt,
        True,
        distance_m,
        reg.TransformationEstimationPointToPoint(False),
        3,
        checkers,
        reg.RANSACConvergenceCriteria(max_iterations, confidence),
    )
    pairs = len(r.correspondence_set)
    if pairs == 0:
        return np.array(T_init, dtype=np.float64), 0
    return np.asarray(r.transformation, dtype=np.float64) @ T_init, pairs
