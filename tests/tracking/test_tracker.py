"""The tracker on synthetic sequences with known affine warps (rovertrack/tracking/tracker.py)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from rovertrack.errors import ShapeError
from rovertrack.pointing import Prediction
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.tracker import Tracker, search_window

SIZE = 320
P0 = np.array([160.0, 160.0])  # the designated pixel of frame 0
# Frame k shows the texture under x -> A_k x + b_k, with A_k = s_k R(theta_k) and the target
# (P0 in frame 0) at TARGETS[k]: tens of pixels of motion and up to 1.2x scale between frames.
SCALES = (1.0, 1.0, 1.12, 1.3, 1.45)
ANGLES = (0.0, 0.01, -0.02, 0.015, 0.0)
TARGETS = ((160.0, 160.0), (183.4, 142.2), (169.2, 163.9), (150.6, 178.3), (175.1, 160.5))
# The predictions are off by tens of pixels; sigma 12 px gives a 36 px window (n_sigma 3).
OFFSETS = ((0.0, 0.0), (21.0, -15.0), (-18.0, 24.0), (26.0, 9.0), (-12.0, -27.0))
SIGMA_PX = 12.0


def texture(rng: np.random.Generator, shape: tuple[int, int] = (SIZE, SIZE)) -> NDArray[np.float32]:
    """A rock-like texture in [0.1, 0.9]: fine and coarse blurred noise."""
    fine = cv2.GaussianBlur(rng.random(shape, dtype=np.float32), (0, 0), 1.5)
    coarse = cv2.GaussianBlur(rng.random(shape, dtype=np.float32), (0, 0), 5.0)
    img = (fine - fine.mean()) / fine.std() + 0.7 * (coarse - coarse.mean()) / coarse.std()
    img = 0.5 + 0.13 * img
    return np.clip(img, 0.1, 0.9).astype(np.float32)


def warp_matrix(k: int) -> NDArray[np.float64]:
    s, a = SCALES[k], ANGLES[k]
    A = s * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    b = np.asarray(TARGETS[k]) - A @ P0
    return np.hstack([A, b[:, None]])


def frame(base: NDArray[np.float32], k: int) -> NDArray[np.float32]:
    M = warp_matrix(k)
    out = cv2.warpAffine(
        base, M, (SIZE, SIZE), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    return np.asarray(out, dtype=np.float32)


def prediction(k: int, offset: tuple[float, float] | None = None) -> Prediction:
    off = OFFSETS[k] if offset is None else offset
    pixel = np.asarray(TARGETS[k]) + np.asarray(off)
    return Prediction("ok", "", pixel, np.diag([SIGMA_PX**2, SIGMA_PX**2]), "cam")


@pytest.fixture(scope="module")
def base() -> NDArray[np.float32]:
    return texture(np.random.default_rng(7))


@pytest.fixture
def tracker(base: NDArray[np.float32]) -> Tracker:
    t = Tracker(TrackerParams())
    t.start(base, P0)
    return t


def run_sequence(t: Tracker, base: NDArray[np.float32], ks: range) -> list:
    out = []
    for k in ks:
        scale = SCALES[k] / SCALES[k - 1]
        out.append(t.update(frame(base, k), prediction(k), frame=k, camera="cam",
                            expected_scale=scale))  # fmt: skip
    return out


# --------------------------------------------------------------------------- accuracy
def test_known_affine_sequence_is_tracked_within_a_tenth_of_a_pixel(
    tracker: Tracker, base: NDArray[np.float32]
) -> None:
    results = run_sequence(tracker, base, range(1, len(SCALES)))
    for k, r in zip(range(1, len(SCALES)), results, strict=True):
        err = float(np.hypot(*(r.pixel - TARGETS[k])))
        assert r.status == "tracked", (k, r.reason)
        assert err < 0.1, (k, err)  # px
        assert r.frame == k and r.camera == "cam" and r.method == "rovertrack"
        assert np.allclose(r.predicted_pixel, np.asarray(TARGETS[k]) + OFFSETS[k])
        assert r.search_half_size == pytest.approx((3 * SIGMA_PX, 3 * SIGMA_PX))
        assert r.ncc_score > 0.8 and r.lk_zncc > 0.9
        assert {"pyramid", "ncc", "lk", "total"} <= set(r.timings_ms)


def test_warp_is_that_of_the_original_template_until_a_reanchor(
    tracker: Tracker, base: NDArray[np.float32]
) -> None:
    results = run_sequence(tracker, base, range(1, len(SCALES)))
    # Frames 1 and 2 are matched against the designation's templates: the warp is the truth.
    for k in (1, 2):
        W = results[k - 1].warp
        assert np.allclose(W[:, :2], warp_matrix(k)[:, :2], atol=0.01), (k, W)
        assert "reanchored" not in results[k - 1].reasons
    # Frame 3 is 1.3x the designation (> reanchor_scale 1.25): new templates are cut there,
    # and frame 4's warp (1.45 / 1.3 = 1.115x) is relative to them.
    assert "reanchored" in results[2].reasons
    assert "reanchored" not in results[3].reasons
    assert np.allclose(tracker.anchor_pixel, results[2].pixel)
    rel = warp_matrix(4)[:, :2] @ np.linalg.inv(warp_matrix(3)[:, :2])
    assert np.allclose(results[3].warp[:, :2], rel, atol=0.01), results[3].warp


def test_expected_scale_is_needed_for_large_scale_steps(base: NDArray[np.float32]) -> None:
    t = Tracker(TrackerParams(reanchor_scale=3.0))
    t.start(base, P0)
    r = t.update(frame(base, 4), prediction(4), frame=4, camera="cam", expected_scale=1.45)
    assert r.status == "tracked" and float(np.hypot(*(r.pixel - TARGETS[4]))) < 0.1


def test_half_saturated_template_is_still_tracked() -> None:
    """Half of the largest template clipped: the saturated pixels are left out, not matched.

    On 8 random textures: all tracked, none over 0.05 px (0.001-0.032 px; on the raw
    intensities 0.001-0.025 px). The anchor image is normalised again without the pixels
    saturated in the new one (templates.consistent): normalised each over its own valid
    pixels, the two differ next to the block and the errors were 0.01-0.11 px.
    """
    errors = []
    for seed in range(7, 15):
        base = texture(np.random.default_rng(seed))
        t = Tracker(TrackerParams())
        t.start(base, P0)
        img = frame(base, 1)
        u, v = (round(x) for x in TARGETS[1])
        h = max(TrackerParams().lk_template_half_px)
        # The left half of the largest template, clipped, but for the two columns next to the
        # centre: LK needs half of a template's samples valid, and a (bicubic) sample next to
        # an invalid pixel is invalid too.
        img[v - h : v + h + 1, u - h : u - 2] = 1.0
        r = t.update(img, prediction(1), frame=1, camera="cam")
        assert r.status == "tracked", (seed, r.reason)
        errors.append(float(np.hypot(*(r.pixel - TARGETS[1]))))
    assert max(errors) < 0.05, errors


def test_masked_pixels_are_ignored(tracker: Tracker, base: NDArray[np.float32]) -> None:
    img = frame(base, 1)
    mask = np.ones(img.shape, dtype=bool)
    u, v = (round(x) for x in TARGETS[1])
    h = max(TrackerParams().lk_template_half_px)
    rng = np.random.default_rng(3)
    garbage = rng.random((h - 2, 2 * h + 1), dtype=np.float32)
    img[v + 3 : v + h + 1, u - h : u + h + 1] = garbage  # the lower half of the templates ...
    mask[v + 3 : v + h + 1, u - h : u + h + 1] = False  # ... is garbage the caller marks invalid
    # Raw intensities, and locally normalised (both images over the pixels valid in both).
    for params in (TrackerParams(normalize_sigma_px=0.0), TrackerParams()):
        t = Tracker(params)
        t.start(base, P0)
        r = t.update(img, prediction(1), frame=1, camera="cam", mask=mask)
        assert r.status == "tracked", r.reason
        assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 0.05, params.normalize_sigma_px


# --------------------------------------------------------------------------- failures
def test_target_replaced_by_noise_is_lost_then_reacquired(
    tracker: Tracker, base: NDArray[np.float32]
) -> None:
    img = frame(base, 1)
    u, v = (round(x) for x in TARGETS[1])
    other = texture(np.random.default_rng(99))
    img[v - 70 : v + 71, u - 70 : u + 71] = other[:141, :141]  # unrelated texture
    r = tracker.update(img, prediction(1), frame=1, camera="cam")
    assert r.status == "lost"
    assert r.reason in ("ncc_below_threshold", "ambiguous")
    assert np.all(np.isnan(r.pixel)) and np.all(np.isnan(r.warp))
    assert r.ncc_score < TrackerParams().ncc_min_score or r.reason == "ambiguous"
    r2 = tracker.update(frame(base, 2), prediction(2), frame=2, camera="cam", expected_scale=1.12)
    assert r2.status == "tracked" and r2.reasons[0] == "reacquired"
    assert float(np.hypot(*(r2.pixel - TARGETS[2]))) < 0.1


def test_lk_failure_keeps_the_ncc_pixel_as_fallback(base: NDArray[np.float32]) -> None:
    t = Tracker(TrackerParams(lk_step_limit_px=0.01))  # no refinement can stay this small
    t.start(base, P0)
    r = t.update(frame(base, 1), prediction(1), frame=1, camera="cam")
    assert r.status == "fallback" and r.reasons[0] == "step_limit"
    assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 2.0  # the NCC answer, px
    assert np.allclose(r.warp[:, 2], r.pixel) and math.isnan(r.lk_zncc)


def test_fallback_never_reanchors_at_the_ncc_pixel(base: NDArray[np.float32]) -> None:
    # The target magnified 1.8x, beyond reanchor_scale**2 = 1.56 (the old re-anchor rule).
    t = Tracker(TrackerParams(lk_step_limit_px=0.01))  # every refinement ends at the step limit
    t.start(base, P0)
    M = np.array([[1.8, 0.0, 0.0], [0.0, 1.8, 0.0]])
    M[:, 2] = np.asarray(TARGETS[1]) - 1.8 * P0
    big = cv2.warpAffine(
        base, M, (SIZE, SIZE), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    r = t.update(big, prediction(1), frame=1, camera="cam", expected_scale=1.8)
    assert r.status == "fallback" and r.reasons == ("step_limit",)
    assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 5.0  # the NCC answer, px
    assert np.allclose(t.anchor_pixel, P0)  # the original templates are kept
    # ... and still match the next image once refinement is possible again.
    t.params = TrackerParams()
    r2 = t.update(big, prediction(1), frame=2, camera="cam")
    assert r2.status == "tracked", r2.reason
    assert float(np.hypot(*(r2.pixel - TARGETS[1]))) < 0.2  # px


def test_normalised_matching_tracks_through_a_shading_change(base: NDArray[np.float32]) -> None:
    # A brightness ramp across the target that turns round between the frames (a moving sun
    # on a rock's flank) on top of a gain: raw and normalised matching against the truth.
    xx = np.mgrid[0:SIZE, 0:SIZE][1].astype(np.float32)
    ramp = 0.0015 * (xx - P0[0])
    shaded = np.clip(0.7 * frame(base, 1) - ramp + 0.15, 0.0, 1.0).astype(np.float32)
    start = np.clip(base + 0.0015 * (xx - P0[0]), 0.0, 1.0).astype(np.float32)
    errors = {}
    for sigma in (0.0, 4.0):
        t = Tracker(TrackerParams(normalize_sigma_px=sigma))
        t.start(start, P0)
        r = t.update(shaded, prediction(1), frame=1, camera="cam")
        assert r.status == "tracked", (sigma, r.reason)
        errors[sigma] = float(np.hypot(*(r.pixel - TARGETS[1])))
    assert errors[4.0] < 0.03  # px; the raw match is pulled by the shading
    assert errors[0.0] > 3 * errors[4.0], errors


def test_reject_last_undoes_the_update(tracker: Tracker, base: NDArray[np.float32]) -> None:
    tracker.update(frame(base, 1), prediction(1), frame=1, camera="cam")
    tracker.reject_last()
    r = tracker.update(frame(base, 1), prediction(1), frame=1, camera="cam")
    assert r.status == "tracked" and r.reason == "reacquired"
    assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 0.1


def test_unprojectable_prediction_is_lost(tracker: Tracker, base: NDArray[np.float32]) -> None:
    nan = Prediction("behind_camera", "behind", np.full(2, np.nan), np.full((2, 2), np.nan), "c")
    r = tracker.update(frame(base, 1), nan, frame=1, camera="cam")
    assert (r.status, r.reason) == ("lost", "not_visible")
    far = prediction(1, offset=(5000.0, 0.0))
    r = tracker.update(frame(base, 1), far, frame=1, camera="cam")
    assert (r.status, r.reason) == ("lost", "outside_image")


def test_window_is_clamped() -> None:
    p = TrackerParams(min_search_half_px=10.0, max_search_half_px=50.0, n_sigma=3.0)
    wide = Prediction("ok", "", np.array([5.0, 5.0]), np.diag([100.0**2, 1.0]), "cam")
    assert search_window(wide, p) == (50.0, 10.0)
    unknown = Prediction("ok", "", np.array([5.0, 5.0]), np.full((2, 2), np.nan), "cam")
    assert search_window(unknown, p) == (50.0, 50.0)


# --------------------------------------------------------------------------- bad input
def test_bad_input(base: NDArray[np.float32]) -> None:
    t = Tracker()
    with pytest.raises(RuntimeError, match="start"):
        t.update(base, prediction(1), frame=1, camera="cam")
    with pytest.raises(ShapeError, match="pixel"):
        t.start(base, [SIZE + 5.0, 10.0])
    with pytest.raises(ShapeError, match="2-D"):
        t.start(np.zeros((4, 4, 3)), [1.0, 1.0])
    t.start(base, P0)
    with pytest.raises(ShapeError, match="mask"):
        t.update(base, prediction(1), frame=1, camera="cam", mask=np.ones((3, 3), bool))
    with pytest.raises(ShapeError, match="expected_scale"):
        t.update(base, prediction(1), frame=1, camera="cam", expected_scale=0.0)
    with pytest.raises(TypeError, match="TrackerParams"):
        Tracker({"ncc_level": 1})  # type: ignore[arg-type]


def test_expected_warp_carries_a_rotation_the_scale_alone_misses(
    base: NDArray[np.float32],
) -> None:
    # The image turns by 15 deg about the target and grows 1.1x (a pointed camera's roll as
    # the rover turns close to the rock): the predicted linear change lets NCC and LK match.
    a = math.radians(15.0)
    E = 1.1 * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    target = np.array([171.3, 152.6])
    M = np.hstack([E, (target - E @ P0)[:, None]])
    img = cv2.warpAffine(
        base, M, (SIZE, SIZE), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    pred = Prediction("ok", "", target + np.array([9.0, -7.0]), np.diag([144.0, 144.0]), "cam")
    with_warp = Tracker(TrackerParams())
    with_warp.start(base, P0)
    r = with_warp.update(img, pred, frame=1, camera="cam", expected_warp=E)
    assert r.status == "tracked", r.reason
    assert float(np.hypot(*(r.pixel - target))) < 0.1
    assert np.allclose(r.warp[:, :2], E, atol=0.01)
    scale_only = Tracker(TrackerParams())
    scale_only.start(base, P0)
    r2 = scale_only.update(img, pred, frame=1, camera="cam", expected_scale=1.1)
    assert r2.status != "tracked" or float(np.hypot(*(r2.pixel - target))) > 0.5
    with pytest.raises(ShapeError, match="expected_warp"):
        with_warp.update(img, pred, frame=2, camera="cam", expected_warp=np.eye(3))


def _context_replaced(base: NDArray[np.float32]) -> NDArray[np.float32]:
    """Frame 1 with the coarse template's context (a 41x41 box around the target) replaced
    by unrelated texture, the 27x27 box the Lucas-Kanade templates see kept: the coarse peak
    falls to ~0.5, under ncc_min_score."""
    img = frame(base, 1)
    u, v = (round(x) for x in TARGETS[1])
    keep = img[v - 13 : v + 14, u - 13 : u + 14].copy()
    img[v - 20 : v + 21, u - 20 : u + 21] = texture(np.random.default_rng(99))[:41, :41]
    img[v - 13 : v + 14, u - 13 : u + 14] = keep
    return img


def test_a_low_coarse_peak_is_kept_only_when_lucas_kanade_verifies_it(
    base: NDArray[np.float32],
) -> None:
    img = _context_replaced(base)
    p = TrackerParams()
    t = Tracker(p)
    t.start(base, P0)
    r = t.update(img, prediction(1), frame=1, camera="cam")
    assert p.ncc_verify_min_score <= r.ncc_score < p.ncc_min_score
    assert r.status == "tracked" and r.reasons[0] == "low_ncc_verified", r.reason
    assert r.lk_zncc >= p.ncc_verify_min_zncc
    assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 0.1
    # Unverified (the refinement's ZNCC under the bound) or with the rule off (the lower
    # bound at ncc_min_score): lost, never a fallback at the low peak.
    changes: list[dict[str, Any]] = [
        {"ncc_verify_min_zncc": 0.999},
        {"ncc_verify_min_score": p.ncc_min_score},
    ]
    for change in changes:
        t = Tracker(p.updated(change, "test"))
        t.start(base, P0)
        r = t.update(img, prediction(1), frame=1, camera="cam")
        assert (r.status, r.reason) == ("lost", "ncc_below_threshold"), change
        assert np.all(np.isnan(r.pixel)) and r.ncc_score < p.ncc_min_score


def test_appearance_change_recuts_the_ncc_template(base: NDArray[np.float32]) -> None:
    # The same geometry, but a shadow falls over the target's context (a moving sun): still
    # tracked; the coarse NCC's template, whose score fell below the bound, is re-cut from this
    # image, while Lucas-Kanade keeps its original templates (its match is unchanged).
    t = Tracker(TrackerParams())
    t.start(base, P0)
    img = frame(base, 1)
    u, v = (round(x) for x in TARGETS[1])
    img[v - 40 : v - 12, u - 40 : u + 40] *= 0.3  # a shadow over the context above it
    r = t.update(img, prediction(1), frame=1, camera="cam")
    assert r.status == "tracked", r.reason
    assert float(np.hypot(*(r.pixel - TARGETS[1]))) < 0.3
    assert r.reasons == ("ncc_reanchored",)
    assert r.ncc_score < TrackerParams().reanchor_min_ncc
    assert np.allclose(t.anchor_pixel, P0)  # the LK templates are the original ones
    # The next image under the same shadow matches the new NCC template well.
    r2 = t.update(img, prediction(1), frame=2, camera="cam")
    assert r2.status == "tracked" and r2.ncc_score > TrackerParams().reanchor_min_ncc
    assert float(np.hypot(*(r2.pixel - TARGETS[1]))) < 0.3
    # A change LK sees (its ZNCC below reanchor_min_zncc) re-cuts every template.
    strict = Tracker(TrackerParams(reanchor_min_zncc=0.9999))
    strict.start(base, P0)
    r3 = strict.update(frame(base, 1), prediction(1), frame=1, camera="cam")
    assert r3.reasons == ("reanchored",) and np.allclose(strict.anchor_pixel, r3.pixel)


def test_a_noisy_target_is_not_recut_at_every_image_but_a_change_is(
    base: NDArray[np.float32],
) -> None:
    # A distant, low-contrast target matches its templates at a modest ZNCC in every image
    # (noise): that alone must not re-cut the templates (each re-cut keeps that image's
    # error), while a drop below the first match's ZNCC (the appearance changed) must.
    rng = np.random.default_rng(11)
    p = TrackerParams(normalize_sigma_px=0.0)
    t = Tracker(p)
    t.start(base, P0)
    scores = []
    for _ in range(3):
        noisy = frame(base, 1) + rng.normal(0.0, 0.06, (SIZE, SIZE)).astype(np.float32)
        r = t.update(noisy, prediction(1), frame=1, camera="cam")
        assert r.status == "tracked", r.reason
        assert "reanchored" not in r.reasons
        scores.append(r.lk_zncc)
    assert max(scores) < 0.97 and min(scores) > p.reanchor_min_zncc  # noise-limited matches
    assert np.allclose(t.anchor_pixel, P0)
    changed = frame(base, 1) + rng.normal(0.0, 0.06, (SIZE, SIZE)).astype(np.float32)
    u, v = (round(x) for x in TARGETS[1])
    changed[v - 10 : v - 3, u - 10 : u + 10] *= 0.6  # a shadow edge inside the templates
    r = t.update(changed, prediction(1), frame=2, camera="cam")
    assert r.status == "tracked", r.reason
    assert r.lk_zncc < scores[0] - p.reanchor_zncc_drop
    assert "reanchored" in r.reasons


# ------------------------------------------------------------ re-anchor rule 4 (retry)
# The target moves by translations only; its texture turns by a fraction a towards another:
# against templates cut at a0, an image at a1 refines with a ZNCC of 0.93 (0 -> 0.2), 0.86
# (0.2 -> 0.5), 0.93 (0.5 -> 0.75) and does not match (0 -> 0.5, 0.2 -> 0.75: the coarse NCC
# under its threshold, or the step limit).
RETRY_TARGETS = ((160.0, 160.0), (183.4, 142.2), (169.2, 163.9), (150.6, 178.3),
                 (175.1, 160.5), (165.3, 150.8))  # fmt: skip


def _turned(base: NDArray[np.float32], other: NDArray[np.float32], k: int, a: float) -> NDArray:
    M = np.hstack([np.eye(2), (np.asarray(RETRY_TARGETS[k]) - P0)[:, None]])

    def moved(img: NDArray[np.float32]) -> NDArray[np.float32]:
        flags, border = cv2.INTER_CUBIC, cv2.BORDER_REFLECT
        return np.asarray(cv2.warpAffine(img, M, (SIZE, SIZE), flags=flags, borderMode=border))

    return np.asarray((1.0 - a) * moved(base) + a * moved(other), dtype=np.float32)


def _retry_run(base: NDArray[np.float32], turns: tuple[float, ...]) -> tuple[Tracker, list]:
    other = texture(np.random.default_rng(99))
    # A refinement under ZNCC 0.8 fails (lk_low_zncc); no re-anchor on appearance.
    t = Tracker(TrackerParams(lk_min_zncc=0.8, reanchor_min_zncc=0.0, reanchor_zncc_drop=2.0))
    t.start(base, P0)
    out = []
    for k, a in enumerate(turns, start=1):
        pred = Prediction(
            "ok",
            "",
            np.asarray(RETRY_TARGETS[k]) + np.array([10.0, -8.0]),
            np.diag([144.0, 144.0]),
            "cam",
        )
        out.append(t.update(_turned(base, other, k, a), pred, frame=k, camera="cam"))
    return t, out


def test_second_failure_in_a_row_retries_from_the_last_tracked_image(
    base: NDArray[np.float32],
) -> None:
    t, (r1, r2, r3) = _retry_run(base, (0.2, 0.5, 0.5))
    assert r1.status == "tracked" and "reanchored" not in r1.reasons, r1.reason
    # The first failure is reported as ever (no retry: the next image may match again).
    assert r2.status != "tracked" and "reanchored_previous" not in r2.reasons, r2.reason
    # The second: templates cut again at frame 1, where it was tracked, and frame 3 matched.
    assert r3.status == "tracked" and r3.reasons[0] == "reanchored_previous", r3.reason
    assert float(np.hypot(*(r3.pixel - RETRY_TARGETS[3]))) < 0.5  # px (the turned texture)
    assert np.allclose(t.anchor_pixel, r1.pixel)
    assert r3.timings_ms["total"] >= r3.timings_ms["first_try"] > 0


def test_without_a_tracked_image_there_is_no_retry(base: NDArray[np.float32]) -> None:
    # The same sequence, but frame 1 already too far gone to be tracked.
    _, rs = _retry_run(base, (0.5, 0.5, 0.5))
    assert all(r.status != "tracked" for r in rs), [r.reason for r in rs]
    assert not any("reanchored_previous" in r.reasons for r in rs)


def test_a_retry_is_undone_by_reject_last_and_never_chained(base: NDArray[np.float32]) -> None:
    t, (r1, _, r3) = _retry_run(base, (0.2, 0.5, 0.5))
    assert r3.reasons[0] == "reanchored_previous"
    t.reject_last()  # e.g. the 3D check refused frame 3's answer
    assert np.allclose(t.anchor_pixel, P0)  # the original templates are back
    # An image tracked by a retry is not where a later retry re-anchors (frames 4-5 would
    # match from frame 3's texture, not from frame 1's): they stay untracked.
    t2, rs = _retry_run(base, (0.2, 0.5, 0.5, 0.75, 0.75))
    assert rs[2].reasons[0] == "reanchored_previous"
    assert all(r.status != "tracked" for r in rs[3:]), [r.reason for r in rs[3:]]
    assert not any("reanchored_previous" in r.reasons for r in rs[3:])
    assert np.allclose(t2.anchor_pixel, r1.pixel)


def _poor_match_run(
    base: NDArray[np.float32], shift_px: float
) -> tuple[Tracker, list, NDArray[np.float64]]:
    """Frames 1-3 of a slowly turning texture, tracked with the default rules; frame 3's first
    try is made a poor match (ZNCC 0.6, ``shift_px`` off its real answer), as a refinement
    caught by a shadow's edge would be. Returns the tracker, the results and frame 3's real
    first-try pixel."""
    other = texture(np.random.default_rng(99))
    t = Tracker(TrackerParams())
    t.start(base, P0)
    real_update = t._update
    first: dict[str, Any] = {}

    def scripted(*args: Any, **kw: Any) -> Any:
        res = real_update(*args, **kw)
        if args[2] == 3 and "pixel" not in first:  # frame 3, first try
            first["pixel"] = res.pixel.copy()
            return dataclasses.replace(
                res, pixel=res.pixel + np.array([shift_px, 0.0]), lk_zncc=0.6
            )
        return res

    t._update = scripted  # type: ignore[method-assign]
    out = []
    for k, a in enumerate((0.02, 0.04, 0.06), start=1):
        pred = Prediction(
            "ok", "", np.asarray(RETRY_TARGETS[k]) + np.array([6.0, -4.0]),
            np.diag([144.0, 144.0]), "cam",
        )  # fmt: skip
        out.append(t.update(_turned(base, other, k, a), pred, frame=k, camera="cam"))
    return t, out, first["pixel"]


def test_a_poor_match_that_a_retry_contradicts_is_replaced(base: NDArray[np.float32]) -> None:
    """Re-anchor rule 5: frame 3 matched poorly and 1.2 px away from where the templates cut
    at frame 2 (its last tracked image) put it: the retry's answer is kept."""
    _, (r1, r2, r3), _ = _poor_match_run(base, 1.2)
    assert r1.status == r2.status == "tracked"
    assert r3.status == "tracked" and r3.reasons[0] == "reanchored_previous", r3.reason
    assert float(np.hypot(*(r3.pixel - RETRY_TARGETS[3]))) < 0.3
    assert r3.lk_zncc > 0.9
    t = r3.timings_ms
    assert t["total"] >= t["first_try"] + t["retry_cut"] and min(t["first_try"], t["retry_cut"]) > 0


def test_a_poor_match_that_a_retry_confirms_stands(base: NDArray[np.float32]) -> None:
    """Rule 5: a retry within reanchor_disagree_px of the first answer leaves it (and the
    templates it left), its time counted."""
    _, (_, _, r3), real = _poor_match_run(base, 0.1)
    assert "reanchored_previous" not in r3.reasons, r3.reason
    np.testing.assert_allclose(r3.pixel, real + np.array([0.1, 0.0]))
    assert r3.lk_zncc == 0.6
    t = r3.timings_ms
    assert t["total"] >= t["retry"] + t["retry_cut"] and min(t["retry"], t["retry_cut"]) > 0
