"""A stop's point cloud from a traverse: dense stereo of its stereo pairs, or the rendered truth.

:func:`stereo_cloud` runs the handoff's dense stereo (:func:`rovertrack.handoff.stereo.
dense_stereo`: rectification, OpenCV SGBM, triangulation) over the whole left image of every
stereo pair imaged at the stop (the body hazard pairs, as Morphin used, and the mast pair where
it was imaged), in the rover frame, with a first-order range sigma per point
(``range * sigma_disparity / disparity``). :func:`true_cloud` unprojects the captures' range
maps (the simulator writes the rendered ones) through the same cameras, for evaluation only.
Neither needs anything the rover would not have, except the range maps of :func:`true_cloud`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.errors import DatasetError

if TYPE_CHECKING:
    from rovertrack.calib.stereo import RectificationCache
    from rovertrack.datasets import Capture, Traverse
    from rovertrack.handoff.stereo import StereoParams

__all__ = ["StopCloud", "stereo_cloud", "stop_pairs", "true_cloud"]

CloudStatus = Literal["ok", "failed"]


@dataclass(frozen=True, eq=False)
class StopCloud:
    """The points one stop's cameras saw, in the rover frame of that stop.

    Attributes
    ----------
    stop : int
    status : {"ok", "failed"}
    reason : str
        ``""``; ``"no_stereo_pair"`` (no pair imaged at the stop), ``"no_depth"`` (no range
        map, :func:`true_cloud`) or the stereo's reasons joined with ``+``.
    points_rover : (N, 3) ndarray of float64, metres
    range_sigma_m : (N,) ndarray of float64
        First-order range standard deviation (0 for the truth).
    pairs : tuple of str
        The stereo pairs (rig names) the points come from.
    T_world_from_rover_est : (4, 4) ndarray of float64
        The stop's estimated pose (of its left captures).
    T_world_from_rover_true : (4, 4) ndarray of float64 or None
    stereo_ms : float
        Time of the dense stereo (image reading excluded), milliseconds.
    """

    stop: int
    status: CloudStatus
    reason: str
    points_rover: FloatArray = field(repr=False)
    range_sigma_m: FloatArray = field(repr=False)
    pairs: tuple[str, ...]
    T_world_from_rover_est: FloatArray = field(repr=False)
    T_world_from_rover_true: FloatArray | None = field(repr=False)
    stereo_ms: float = 0.0

    @property
    def ok(self) -> bool:
        """True when there are points."""
        return self.status == "ok"


def stop_pairs(
    tr: Traverse, stop: int, pairs: tuple[str, ...] | None = None
) -> list[tuple[str, Capture, Capture]]:
    """The stereo pairs imaged at ``stop``: ``(pair name, left capture, right capture)``.

    The last frame at the stop holding both cameras of a pair is used. ``pairs`` names the rig's
    pairs to consider (default: all, body pairs first).

    Raises
    ------
    DatasetError
        For a pair name the rig does not have.
    """
    rig_pairs = dict(tr.rig.stereo_pairs)
    names = tuple(rig_pairs) if pairs is None else pairs
    for n in names:
        if n not in rig_pairs:
            msg = f"{tr.path}: no stereo pair {n!r} in the rover; pairs: {sorted(rig_pairs)}"
            raise DatasetError(msg)
    if pairs is None:  # body pairs (what Morphin read) before the mast's
        mast = set(tr.rig.mast_cameras)
        names = tuple(sorted(names, key=lambda n: rig_pairs[n][0] in mast))
    at_stop = [c for c in tr.captures if c.stop == stop]
    out = []
    for n in names:
        left, right = rig_pairs[n]
        frames = sorted(
            {c.frame for c in at_stop if c.camera == left}
            & {c.frame for c in at_stop if c.camera == right}
        )
        if frames:
            out.append((n, tr.capture(frames[-1], left), tr.capture(frames[-1], right)))
    return out


def _empty(
    stop: int, reason: str, T_est: FloatArray, T_true: FloatArray | None, pairs: tuple[str, ...]
) -> StopCloud:
    return StopCloud(stop, "failed", reason, np.zeros((0, 3)), np.zeros(0), pairs, T_est, T_true)


def _pose(tr: Traverse, stop: int) -> tuple[FloatArray, FloatArray | None]:
    caps = [c for c in tr.captures if c.stop == stop]
    if not caps:
        msg = (
            f"{tr.path}: no capture at stop {stop}; stops: {sorted({c.stop for c in tr.captures})}"
        )
        raise DatasetError(msg)
    return caps[-1].T_world_from_rover_est, caps[-1].T_world_from_rover_true


def stereo_cloud(
    tr: Traverse,
    stop: int,
    *,
    pairs: tuple[str, ...] | None = None,
    params: StereoParams | None = None,
    sigma_disparity_px: float = 0.25,
    min_depression_rad: float = 0.02,
    cache: RectificationCache | None = None,
) -> StopCloud:
    """Dense stereo of every stereo pair imaged at ``stop``, in the rover frame.

    Parameters
    ----------
    tr : Traverse
    stop : int
    pairs : tuple of str, optional
        Rig pair names to use (default: every pair imaged at the stop).
    params : StereoParams, optional
        Default: the whole image (``roi_half_px=None``), depths from half the left camera's
        height above the rover frame's origin (its ground), at least 0.3 m: the mast sees no
        ground nearer than its height, and SGBM over the ~800 disparities down to 0.3 m left
        most of a 1024x1024 mast pair without a disparity (90 % valid from 0.6 m).
    sigma_disparity_px : float
        Disparity noise behind the per-point range sigma.
    min_depression_rad : float
        Only points seen along rays at least this far below the rover's horizontal are kept:
        rays at or above it see the far field and the sky (distant hills that a 0.1 m
        baseline ranges to a few px of disparity, often metres wrong and then inside the map);
        every obstacle lower than the camera is seen below it.
    cache : RectificationCache, optional
        Rectifications kept from stop to stop (the body pairs never change).

    Returns
    -------
    StopCloud
        ``failed`` with a reason when no pair was imaged or no disparity passed.

    Raises
    ------
    DatasetError
        For an unknown pair, a stop without captures or an unreadable image.
    """
    import dataclasses

    from rovertrack.calib.stereo import rectify_pair
    from rovertrack.handoff.stereo import StereoParams, dense_stereo

    p0 = StereoParams(roi_half_px=None) if params is None else params
    T_est, T_true = _pose(tr, stop)
    found = stop_pairs(tr, stop, pairs)
    if not found:
        return _empty(stop, "no_stereo_pair", T_est, T_true, ())
    pts, sig, used, why = [], [], [], []
    ms = 0.0
    for name, cl, cr in found:
        ml, mr = tr.camera_model(cl, "rover"), tr.camera_model(cr, "rover")
        il, ir = tr.image(cl), tr.image(cr)
        t0 = time.perf_counter()
        pair = cache(ml, mr) if cache is not None else rectify_pair(ml, mr)
        p = p0
        if params is None:
            height = -float(np.asarray(pair.left.c)[2])  # z down
            p = dataclasses.replace(p0, min_depth_m=max(0.3, 0.5 * height))
        sc = dense_stereo(il, ir, ml, mr, params=p, pair=pair)
        if sc.ok:
            v = sc.valid
            ray = sc.points - np.asarray(pair.left.c)
            r_all = np.linalg.norm(ray, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                v = v & (ray[:, 2] >= np.sin(min_depression_rad) * r_all)  # z down
            P = sc.points[v]
            d = sc.disparity.ravel()[v].astype(np.float64)
            r = r_all[v]
            pts.append(P)
            sig.append(r * sigma_disparity_px / d)
            used.append(name)
        else:
            why.append(f"{name}:{sc.reason}")
        ms += 1e3 * (time.perf_counter() - t0)
    if not pts:
        return _empty(stop, "+".join(why), T_est, T_true, ())
    return StopCloud(
        stop,
        "ok",
        "+".join(why),
        np.concatenate(pts),
        np.concatenate(sig),
        tuple(used),
        T_est,
        T_true,
        ms,
    )


def true_cloud(
    tr: Traverse, stop: int, *, pairs: tuple[str, ...] | None = None, step_px: int = 2
) -> StopCloud:
    """The stop's true cloud: the left captures' range maps unprojected (every ``step_px``-th
    pixel), through the cameras at their true joint angles, in the rover frame.

    Returns
    -------
    StopCloud
        ``failed`` with ``"no_depth"`` when no left capture has a range map (``"no_stereo_pair"``
        when no pair was imaged).
    """
    if step_px < 1:
        msg = f"step_px: expected an integer >= 1, got {step_px}"
        raise ValueError(msg)
    T_est, T_true = _pose(tr, stop)
    found = stop_pairs(tr, stop, pairs)
    if not found:
        return _empty(stop, "no_stereo_pair", T_est, T_true, ())
    pts, used = [], []
    for name, cl, _ in found:
        depth = tr.depth(cl)
        if depth is None:
            continue
        model = tr.camera_model(cl, "rover", "true")
        h, w = depth.shape
        vv, uu = np.mgrid[0:h:step_px, 0:w:step_px]
        rng = depth[vv, uu].astype(np.float64).ravel()
        o, d = model.unproject(np.stack([uu.ravel(), vv.ravel()], -1).astype(np.float64))
        P = np.asarray(o) + rng[:, None] * np.asarray(d)
        pts.append(P[np.all(np.isfinite(P), axis=1)])
        used.append(name)
    if not pts:
        return _empty(stop, "no_depth", T_est, T_true, ())
    P = np.concatenate(pts)
    return StopCloud(stop, "ok", "", P, np.zeros(len(P)), tuple(used), T_est, T_true)
