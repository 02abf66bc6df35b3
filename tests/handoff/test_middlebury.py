"""Issue 6 on real stereo: the Middlebury motorcycle pair that scikit-image ships.

The left image is the "mast" view, the right the "body" view (a rectified pinhole pair: the
right pixel of left pixel (u, v) is (u - d, v)). From the left image and a disparity map (the
ground truth, and ours from SGBM) the left image is rendered into the right camera
(rovertrack/handoff/reproject.py) and 100 random textured targets drawn over the whole image
are matched into the real right image (rovertrack/handoff/match.py, the handoff's matching
defaults); at least 95 % must land within 1 px of the ground-truth correspondence, and a target
whose disparity disagrees with its neighbourhood (rovertrack.handoff.stereo.disparity_support)
is not reported.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from numpy.typing import NDArray

from rovertrack.calib.cahv import CAHV
from rovertrack.handoff.match import MatchParams, match_synthetic
from rovertrack.handoff.reproject import Rendering, render_points
from rovertrack.handoff.stereo import (
    MIN_DISPARITY_SUPPORT,
    disparity_support,
    plane_disparity,
    sgbm_disparity,
)

F_PX, B_M = 1000.0, 0.1  # any rectified pinhole pair: only f B / d enters
N_TARGETS = 100
PARAMS = MatchParams()  # the handoff's own: 24 px NCC and 16 px LK half sizes, 2 levels


@lru_cache(maxsize=1)
def _pair() -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    data = pytest.importorskip("skimage.data")
    left, right, disp = data.stereo_motorcycle()

    def gray(rgb: NDArray[np.uint8]) -> NDArray[np.float32]:
        return (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0

    gt = np.where(np.isfinite(disp), disp, np.nan).astype(np.float32)
    return gray(left), gray(right), gt


def _models(w: int, h: int) -> tuple[CAHV, CAHV]:
    K = np.array([[F_PX, 0.0, (w - 1) / 2.0], [0.0, F_PX, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[0, 3] = B_M
    return (
        CAHV.from_intrinsics(K, np.eye(4), width=w, height=h),
        CAHV.from_intrinsics(K, T, width=w, height=h),
    )


def _points(disp: NDArray[np.float32]) -> NDArray[np.float64]:
    h, w = disp.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(disp > 0, F_PX * B_M / disp, np.nan)
    x = (u - (w - 1) / 2.0) / F_PX * z
    y = (v - (h - 1) / 2.0) / F_PX * z
    return np.stack([x, y, z], axis=-1).reshape(-1, 3)


def _render(left: NDArray[np.float32], disp: NDArray[np.float32]) -> Rendering:
    h, w = left.shape
    _, right_model = _models(w, h)
    return render_points(_points(disp), left.ravel(), right_model)


def _targets(seed: int) -> NDArray[np.int64]:
    """Textured surface pixels of the left image, seen (not occluded) in the right image.

    A target is a point of a surface: the ground truth is defined and within 1.5 px of its
    value over the 11x11 pixels around it (not a depth edge's mixed pixel or a thin
    structure, where the ground truth itself is a guess between two surfaces). It must be
    the visible surface at its right pixel: its distance from the right camera's centre is
    the rendering's there (``Rendering.depth`` is a distance, not z: compared with z, only
    targets within ~8 deg of the axis qualified).
    """
    import cv2

    left, _, gt = _pair()
    h, w = left.shape
    mean = cv2.blur(left, (15, 15))
    std = np.sqrt(np.maximum(cv2.blur(left * left, (15, 15)) - mean * mean, 0.0))
    truth = _render(left, gt)
    points = _points(gt).reshape(h, w, 3)
    right_centre = np.array([B_M, 0.0, 0.0])
    rng = np.random.default_rng(seed)
    out: list[tuple[int, int]] = []
    m = 32
    while len(out) < N_TARGETS:
        u, v = int(rng.integers(m, w - m)), int(rng.integers(m, h - m))
        d = float(gt[v, u])
        if not np.isfinite(d) or std[v, u] < 0.05 or u - d < m:
            continue
        around = gt[v - 5 : v + 6, u - 5 : u + 6]
        if not (np.all(np.isfinite(around)) and np.all(np.abs(around - d) < 1.5)):
            continue
        ur = round(u - d)
        dist = float(np.linalg.norm(points[v, u] - right_centre))
        if not (truth.mask[v, ur] and abs(truth.depth[v, ur] - dist) < 0.01 * dist):
            continue
        out.append((u, v))
    return np.array(out, dtype=np.int64)


@lru_cache(maxsize=2)
def _disparity(source: str) -> NDArray[np.float32]:
    left, right, gt = _pair()
    if source == "truth":
        return gt
    return sgbm_disparity(left, right, min_disparity=0, num_disparities=80, block_size=5)


@pytest.mark.parametrize("source", ["truth", "sgbm"])
def test_targets_are_handed_off_within_a_pixel(source: str) -> None:
    left, right, gt = _pair()
    disp = _disparity(source)
    syn = _render(left, disp)
    rng = np.random.default_rng(7)
    errors, flagged = [], []
    targets = _targets(seed=6)
    assert targets[:, 0].min() < 0.15 * left.shape[1] and targets[:, 0].max() > 0.85 * left.shape[1]
    for u, v in targets:
        d_target = plane_disparity(disp, (u, v), radius_px=6.0)
        if not np.isfinite(d_target):
            errors.append(np.inf)
            continue
        target_syn = np.array([u - d_target, v], dtype=np.float64)  # where the cloud put it
        prior = target_syn + rng.uniform(-4.0, 4.0, size=2)  # a calibration-like error
        m = match_synthetic(syn.image, syn.mask, target_syn, right, prior, (10.0, 10.0),
                            params=PARAMS)  # fmt: skip
        truth = np.array([u - float(gt[v, u]), v], dtype=np.float64)
        err = float(np.hypot(*(m.pixel - truth))) if m.ok else np.inf
        if disparity_support(disp, (u, v)) < MIN_DISPARITY_SUPPORT:  # not reported
            flagged.append((err, abs(d_target - float(gt[v, u]))))
            err = np.inf
        errors.append(err)
    errs = np.asarray(errors)
    within = float(np.mean(errs < 1.0))
    assert within >= 0.95, (source, within, np.sort(errs)[-5:])  # px
    assert np.all((errs < 5.0) | np.isinf(errs)), np.sort(errs)[-5:]  # none reported 5 px off
    if source == "truth":
        assert not flagged  # the true disparities agree with their neighbourhoods
    else:  # SGBM's edge-fattened target: its disparity 8.7 px off, its answer 8.5 px off
        assert 1 <= len(flagged) <= 2 and all(d > 2.0 for _, d in flagged), flagged


def test_sgbm_disparity_is_close_to_the_ground_truth() -> None:
    _, _, gt = _pair()
    ours = _disparity("sgbm")
    both = np.isfinite(gt) & np.isfinite(ours)
    assert both.mean() > 0.6
    err = np.abs(ours[both] - gt[both])
    assert np.median(err) < 0.5 and np.mean(err < 2.0) > 0.85  # px


def test_the_handoff_can_fail_without_the_synthetic_view() -> None:
    """The check has teeth: a wrong disparity (uniformly 5 px off) misplaces every target."""
    left, right, gt = _pair()
    wrong = gt + 5.0
    syn = _render(left, wrong)
    hits = 0
    for u, v in _targets(seed=6)[:10]:
        target_syn = np.array([u - float(gt[v, u]), v])  # trusting the true disparity
        m = match_synthetic(syn.image, syn.mask, target_syn, right, target_syn, (10.0, 10.0),
                            params=PARAMS)  # fmt: skip
        truth = np.array([u - float(gt[v, u]), v])
        hits += bool(m.ok and np.hypot(*(m.pixel - truth)) < 1.0)
    assert hits <= 2
