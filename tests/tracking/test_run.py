"""Tracking simulated traverses end to end (rovertrack/tracking/run.py)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.datasets import Traverse, open_traverse
from rovertrack.errors import ConfigError, DatasetError, ShapeError
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate
from rovertrack.tracking import run as run_module
from rovertrack.tracking import run_body, run_near, run_state
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run import track_traverse
from rovertrack.tracking.tracker import Tracker

# A 3 m approach in 0.5 m steps: 512x512 mast images (the 256x256 of the small preset are too
# coarse for sub-pixel tracking of a rock a few pixels wide), 256x256 hazard images.
CLEAR = ["scenario.step_m=0.5", "scenario.target_range_m=3.0",
         "rover.mast_width_px=512", "rover.mast_height_px=512"]  # fmt: skip
OCCLUDED = ["scenario.step_m=0.5", "scenario.target_range_m=3.0", "scenario.occluded_stops=[2]"]
SEED = 3
# Templates for such small images (a 9x9 to 13x13 template, NCC at full resolution).
PARAMS = TrackerParams(
    lk_template_half_px=(4, 5, 6), lk_levels=1, ncc_level=0, ncc_template_half_px=12
)


def _simulate(path: Path, overrides: list[str]) -> Path:
    simulate(load_config("small", seed=SEED, overrides=overrides), path)
    return path


@pytest.fixture(scope="module")
def clear(tmp_path_factory: pytest.TempPathFactory) -> Traverse:
    return open_traverse(_simulate(tmp_path_factory.mktemp("run") / "clear", CLEAR))


@pytest.fixture(scope="module")
def occluded(tmp_path_factory: pytest.TempPathFactory) -> Traverse:
    return open_traverse(_simulate(tmp_path_factory.mktemp("run") / "occluded", OCCLUDED))


@pytest.fixture(scope="module")
def clear_results(clear: Traverse) -> list[TrackResult]:
    return track_traverse(clear, params=PARAMS)


def error_px(tr: Traverse, r: TrackResult) -> float:
    truth = tr.capture(r.frame, r.camera).target_pixel_true
    assert truth is not None
    return float(np.hypot(*(r.pixel - truth)))


# --------------------------------------------------------------------------- accuracy
def test_every_mast_frame_is_tracked_within_a_pixel(
    clear: Traverse, clear_results: list[TrackResult]
) -> None:
    first = clear_results[0]
    assert (first.status, first.reason, first.frame) == ("tracked", "designated", 0)
    mast = [r for r in clear_results[1:] if r.camera == "mast_left"]
    frames = [c.frame for c in clear.captures if c.camera == "mast_left"]
    assert [r.frame for r in mast] == frames[1:] and len(mast) >= 4
    for r in mast:
        assert r.status == "tracked", (r.frame, r.reason)
        assert error_px(clear, r) < 1.0, (r.frame, error_px(clear, r))  # px
        assert r.check_3d_m < 0.25  # m, from the previous 3D target
        assert {"predict", "pyramid", "ncc", "lk", "check_3d", "total"} <= set(r.timings_ms)


def test_body_camera_is_started_at_the_handoff_and_tracked(
    clear: Traverse, clear_results: list[TrackResult]
) -> None:
    body = [r for r in clear_results if r.camera == "hazcam_front_left"]
    assert len(body) == len([c for c in clear.captures if c.camera == "hazcam_front_left"])
    assert body[0].reasons[0] == "handoff_image" and body[0].status == "tracked"
    for r in body:
        assert r.ok and r.status == "tracked", (r.frame, r.reason)
        # The handoff (mast dense stereo rendered into the hazcam, then matched) carries the
        # mast's own error at the handoff stop: a pixel at most on this short approach.
        assert error_px(clear, r) < 1.0, (r.frame, error_px(clear, r))


# --------------------------------------------------------------------------- failures
def test_occluded_stop_is_flagged_and_reacquired(occluded: Traverse) -> None:
    results = track_traverse(occluded, params=PARAMS)
    mast = {r.frame: r for r in results if r.camera == "mast_left"}
    hidden = [c.frame for c in occluded.captures
              if c.camera == "mast_left" and c.target_visibility == "occluded"]  # fmt: skip
    assert len(hidden) == 1
    f = hidden[0]
    assert mast[f].status in ("lost", "fallback"), mast[f].reason
    assert mast[f].reasons[0] in ("ncc_below_threshold", "ambiguous", "check_3d_failed")
    after = mast[f + 1]
    assert after.status == "tracked" and "reacquired" in after.reasons
    assert error_px(occluded, after) < 1.0
    for r in results:  # no silent failure
        if r.ok and r.status == "tracked":
            assert error_px(occluded, r) < 5.0, (r.frame, r.camera)


class _WrongTracker:
    """Answers the truth, except 80 px above it (farther ground) at frame ``wrong_frame``."""

    def __init__(self, tr: Traverse, wrong_frame: int) -> None:
        self.tr, self.wrong_frame, self.rejected = tr, wrong_frame, 0

    def start(self, image: Any, pixel: Any, *, mask: Any = None) -> None:
        pass

    def update(self, image: Any, prediction: Any, *, frame: int, camera: str,
               mask: Any = None, expected_scale: float = 1.0) -> TrackResult:  # fmt: skip
        truth = self.tr.capture(frame, camera).target_pixel_true
        assert truth is not None
        pixel = truth + (np.array([0.0, -80.0]) if frame == self.wrong_frame else 0.0)
        return TrackResult.create(frame=frame, camera=camera, method="wrong", status="tracked",
                                  pixel=pixel, predicted_pixel=prediction.pixel)  # fmt: skip

    def reject_last(self) -> None:
        self.rejected += 1


def test_3d_check_rejects_a_wrong_match(clear: Traverse, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = _WrongTracker(clear, wrong_frame=2)
    monkeypatch.setattr(run_module, "make_method", lambda method, params: fake)
    results = track_traverse(clear, params=PARAMS, camera_streams=["mast_left"], check_3d=True)
    by_frame = {r.frame: r for r in results}
    bad = by_frame[2]
    assert (bad.status, bad.reason) == ("fallback", "check_3d_failed")
    assert np.allclose(bad.pixel, bad.predicted_pixel)  # the prediction is kept
    assert bad.check_3d_m > PARAMS.check_3d_max_m and fake.rejected == 1
    assert all(by_frame[f].status == "tracked" for f in by_frame if f != 2)
    # Without the check (the baselines' default) the wrong answer stands, unflagged.
    results = track_traverse(clear, params=PARAMS, camera_streams=["mast_left"], check_3d=False)
    assert {r.frame: r for r in results}[2].status == "tracked"


def test_relief_under_the_fine_template_matches_the_truth(clear: Traverse) -> None:
    """The stereo relief of a 13x13 patch at the target against the range maps."""
    import cv2

    from rovertrack.calib.stereo import rectify_pair
    from rovertrack.geometry import apply, invert
    from rovertrack.tracking.view import StereoInputs, StereoView

    caps = [c for c in clear.captures if c.camera == "mast_left"]
    checked = 0
    for cap in (caps[0], caps[-1]):
        right = clear.capture(cap.frame, "mast_right")
        lm, rm = clear.camera_model(cap, "rover"), clear.camera_model(right, "rover")
        inputs = StereoInputs(lm, rm, clear.image(right), rectify_pair(lm, rm))

        def given(inputs: StereoInputs = inputs) -> tuple[StereoInputs, float]:
            return inputs, 0.0

        view = StereoView(clear, cap, clear.image(cap), given)
        t = np.asarray(cap.target_pixel_true)
        o = np.arange(-6, 7, dtype=np.float64)
        gu, gv = np.meshgrid(o, o)
        px = np.vstack([t + np.stack([gu.ravel(), gv.ravel()], -1), t])
        P = view.surface(px)
        assert P is not None and np.all(np.isfinite(P[-1]))
        # The truth: the range map along the true rays, in the estimated world frame.
        depth = clear.depth(cap)
        assert depth is not None
        mt = clear.camera_model(cap, "world", which="true")
        R = cv2.remap(depth.astype(np.float32), px[:, :1].astype(np.float32).T,
                      px[:, 1:].astype(np.float32).T, cv2.INTER_LINEAR).ravel()  # fmt: skip
        ray_o, ray_d = mt.unproject(px)
        true_world = ray_o + R[:, None] * ray_d
        assert cap.T_world_from_rover_true is not None
        est_from_true = cap.T_world_from_rover_est @ invert(cap.T_world_from_rover_true)
        truth = apply(est_from_true, true_world)
        centre = np.asarray(view.project(P[-1:]))[0]
        ok = np.all(np.isfinite(P), axis=1)
        assert ok.mean() > 0.8
        C = mt.unproject([(mt.width - 1) / 2.0, (mt.height - 1) / 2.0])[0]
        C = apply(est_from_true, C)
        r_est = np.linalg.norm(P[ok] - C, axis=1)
        r_true = np.linalg.norm(truth[ok] - C, axis=1)
        rng_m = float(r_true[-1])
        # The centre within 0.5 % of its range; the relief within the template follows the
        # truth (correlated, and its error well under the relief itself).
        assert abs(r_est[-1] - r_true[-1]) < 0.005 * rng_m, (cap.frame, r_est[-1], r_true[-1])
        rel_est, rel_true = r_est - r_est[-1], r_true - r_true[-1]
        assert np.corrcoef(rel_est, rel_true)[0, 1] > 0.8, cap.frame
        assert np.std(rel_est - rel_true) < 0.6 * np.std(rel_true), cap.frame
        assert np.hypot(*(centre - t)) < 3.0  # the estimated pose is close to the truth here
        checked += 1
    assert checked == 2


def test_baseline_names_are_looked_up() -> None:
    assert isinstance(run_module.make_method("rovertrack", PARAMS), Tracker)
    with pytest.raises(ConfigError, match=r"unknown tracking method 'nosuch'.*rovertrack"):
        run_module.make_method("nosuch", PARAMS)


def test_bad_arguments(clear: Traverse, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match="camera_streams"):
        track_traverse(clear, camera_streams=["mast_right"])
    with pytest.raises(ShapeError, match="joint_sigma_rad"):
        track_traverse(clear, joint_sigma_rad=-1.0)
    monkeypatch.setattr(clear, "designation", None)
    with pytest.raises(DatasetError, match="no designation"):
        track_traverse(clear)


class _FixedTracker:
    """Answers the truth + ``offset`` with a fixed status; records its starts."""

    def __init__(self, tr: Traverse, status: str, offset: tuple[float, float]) -> None:
        self.tr, self.status, self.offset, self.starts = tr, status, np.asarray(offset), 0

    def start(self, image: Any, pixel: Any, *, mask: Any = None) -> None:
        self.starts += 1

    def update(self, image: Any, prediction: Any, *, frame: int, camera: str,
               mask: Any = None, expected_scale: float = 1.0) -> TrackResult:  # fmt: skip
        truth = self.tr.capture(frame, camera).target_pixel_true
        assert truth is not None
        pixel = None if self.status == "lost" else truth + self.offset
        return TrackResult.create(frame=frame, camera=camera, method="fixed",
                                  status=self.status,  # type: ignore[arg-type]
                                  reason="" if self.status == "tracked" else "step_limit",
                                  pixel=pixel, predicted_pixel=prediction.pixel)  # fmt: skip


def test_fallback_answers_do_not_move_the_3d_target(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    def predictions(status: str) -> list[np.ndarray]:
        fake = _FixedTracker(clear, status, (0.0, 6.0))
        monkeypatch.setattr(run_module, "make_method", lambda method, params: fake)
        res = track_traverse(clear, params=PARAMS, camera_streams=["mast_left"])
        return [np.asarray(r.predicted_pixel) for r in res[1:]]

    lost, fallback, tracked = predictions("lost"), predictions("fallback"), predictions("tracked")
    # Fallbacks are checked but leave the target at the designation, as lost images do ...
    assert all(np.allclose(a, b, atol=1e-9) for a, b in zip(lost, fallback, strict=True))
    # ... while tracked answers 6 px off move it, and the later predictions with it.
    assert max(float(np.hypot(*(a - b))) for a, b in zip(lost, tracked, strict=True)) > 3.0


def test_body_tracker_starts_only_at_a_verified_handoff(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rovertrack.tracking import handoff_start, ncc

    fakes: list[_FixedTracker] = []

    def make(method: str, params: TrackerParams) -> _FixedTracker:
        fakes.append(_FixedTracker(clear, "tracked", (0.0, 0.0)))
        return fakes[-1]

    monkeypatch.setattr(run_module, "make_method", make)
    failed = ncc.NccMatch("failed", "ncc_below_threshold", np.full(2, np.nan), 0.1, math.nan)
    monkeypatch.setattr(ncc, "ncc_search", lambda *a, **k: failed)
    assert handoff_start.start_body_tracker is run_body.start_body_tracker
    results = track_traverse(clear, params=PARAMS)
    body = [r for r in results if r.camera == "hazcam_front_left"]
    assert body and all(r.status != "tracked" for r in body)
    assert all(r.reason.startswith("handoff_image+ncc_") for r in body if r.ok)
    assert fakes[0].starts == 1 and all(f.starts == 0 for f in fakes[1:])  # mast only


def test_unreadable_image_is_a_result_naming_the_file_and_the_run_goes_on(
    clear: Traverse, clear_results: list[TrackResult], monkeypatch: pytest.MonkeyPatch
) -> None:
    mast = [r for r in clear_results if r.camera == clear.designation.camera]  # type: ignore[union-attr]
    broken = clear.capture(mast[1].frame, mast[1].camera)
    real_image = Traverse.image

    def image(self: Traverse, capture: Any, **kw: Any) -> Any:
        cap = self._get(capture)
        if cap.frame == broken.frame and cap.camera == broken.camera:
            msg = f"{self.where(cap)}: {cap.image}: cannot decode the image (truncated PNG)"
            raise DatasetError(msg)
        return real_image(self, capture, **kw)

    monkeypatch.setattr(Traverse, "image", image)
    results = track_traverse(clear, params=PARAMS)
    assert len(results) == len(clear_results)
    bad = [r for r in results if r.status == "missing_image"]
    assert [(r.frame, r.camera) for r in bad] == [(broken.frame, broken.camera)]
    assert broken.image in bad[0].reason and not bad[0].ok
    assert not np.any(np.isfinite(bad[0].pixel))
    # the images after it still get answers (the first across a doubled step may be a
    # flagged fallback); the tracked ones are within a pixel of the truth
    after = [r for r in results if r.camera == broken.camera and r.frame > broken.frame]
    assert after and all(r.ok for r in after) and after[-1].status == "tracked"
    assert max(error_px(clear, r) for r in after if r.status == "tracked") < 1.0
    # a round trip through the CSV keeps the status
    assert TrackResult.from_row(bad[0].to_row()).status == "missing_image"


def test_relief_correction_moves_only_close_answers(
    clear: Traverse, clear_results: list[TrackResult]
) -> None:
    """Near the rock (relief_correction_max_range_m) the answer may be moved by the offsets
    the links' relief left (0.3 px or more, at most 10 mm on the rock), always said in the
    reason; nothing else changes."""
    off = track_traverse(clear, params=PARAMS.updated({"relief_correction_max_range_m": 0}, "t"))
    assert len(off) == len(clear_results)
    noted = 0
    correction = ("relief_corrected", "relief_uncorrected")
    for a, b in zip(clear_results, off, strict=True):
        assert not any(n.startswith(correction) for n in b.reason.split("+"))
        notes = [n for n in a.reason.split("+") if n.startswith(correction)]
        if notes:
            noted += 1
            cap = clear.capture(a.frame, a.camera)
            model = clear.camera_model(cap, "world", which="true")
            C = model.unproject([(model.width - 1) / 2, (model.height - 1) / 2])[0]
            assert clear.target_world is not None
            assert np.linalg.norm(clear.target_world - C) < 1.6  # the estimate says < 1.5 m
        move = float(np.hypot(*(a.pixel - b.pixel))) if a.status != "lost" else 0.0
        if notes == ["relief_corrected"]:
            model = clear.camera_model(clear.capture(a.frame, a.camera), "world")
            centre = model.unproject([(model.width - 1) / 2, (model.height - 1) / 2])[0]
            assert clear.target_world is not None
            r = float(np.linalg.norm(clear.target_world - centre))
            px_per_m = run_near.focal_towards(model, clear.target_world) / r
            assert 0.3 <= move <= 1.1 * 0.010 * px_per_m, (a.frame, move)
        else:
            assert move == 0.0, (a.frame, a.reason, move)
    assert noted >= 1


def test_the_chain_is_rerun_once_with_the_relief_measured_near_the_rock(
    clear: Traverse, clear_results: list[TrackResult]
) -> None:
    """At the first mast image within relief_rerun_range_m of the target (tracked, verified)
    the runner tracks again from the designation with that image's dense stereo as every
    earlier template's relief, and goes on with that tracker: said once in the reason, timed
    as the runner's own stage; the images before it are as without the rerun, and the
    rerun's answer is tracked, 3D-checked and within a pixel of the truth."""
    off = track_traverse(clear, params=PARAMS.updated({"relief_rerun_range_m": 0}, "t"))
    assert not any("relief_rerun" in r.reason for r in off)
    mast = [r for r in clear_results if r.camera == "mast_left"]
    at = [i for i, r in enumerate(mast) if "relief_rerun" in r.reason.split("+")]
    assert len(at) == 1, [r.reason for r in mast]
    i = at[0]
    rerun = mast[i]
    cap = clear.capture(rerun.frame, rerun.camera)
    model = clear.camera_model(cap, "world")
    centre = model.unproject([(model.width - 1) / 2, (model.height - 1) / 2])[0]
    assert clear.target_world is not None
    r_true = float(np.linalg.norm(clear.target_world - centre))
    assert r_true < 2.1  # the estimate says <= 2 m
    before = clear.camera_model(clear.capture(mast[i - 1].frame, "mast_left"), "world")
    c_before = before.unproject([(before.width - 1) / 2, (before.height - 1) / 2])[0]
    assert float(np.linalg.norm(clear.target_world - c_before)) > 1.9  # the first such image
    off_mast = [r for r in off if r.camera == "mast_left"]
    for a, b in zip(mast[:i], off_mast[:i], strict=True):
        assert a.reason == b.reason
        np.testing.assert_allclose(a.pixel, b.pixel, atol=1e-9)
    assert rerun.status == "tracked" and math.isfinite(rerun.check_3d_m)
    assert error_px(clear, rerun) < 1.0
    assert rerun.timings_ms["relief_rerun"] > 0
    assert rerun.timings_ms["total"] >= rerun.timings_ms["relief_rerun"]


def test_the_rerun_repeats_the_first_runs_3d_rejections(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An earlier image the 3D check rejected in the first run is undone in the rerun too
    (Tracker.reject_last, once per run), so both trackers saw the same images."""
    real_check = run_state.Runner.check
    undone: list[int] = []
    real_reject = Tracker.reject_last

    def check(
        self: Any, res: TrackResult, cap: Any, pred: Any, reject: Any, image: Any = None
    ) -> Any:
        if cap.camera == "mast_left" and cap.frame == 2 and res.ok:
            if reject is not None:
                reject()
            return TrackResult.create(
                frame=res.frame, camera=res.camera, method=res.method, status="fallback",
                reason="check_3d_failed", pixel=np.asarray(pred.pixel),
            )  # fmt: skip
        return real_check(self, res, cap, pred, reject, image)

    def reject(self: Tracker) -> None:
        undone.append(id(self))
        real_reject(self)

    monkeypatch.setattr(run_state.Runner, "check", check)
    monkeypatch.setattr(Tracker, "reject_last", reject)
    got = track_traverse(clear, params=PARAMS)
    assert any("relief_rerun" in r.reason.split("+") for r in got)
    assert len(undone) == 2 and undone[0] != undone[1]  # the first run's and the rerun's


def test_a_rerun_without_near_stereo_leaves_the_first_run(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    """When the near image's dense stereo fails, the reason says so and the first run goes
    on: every answer is the one tracking without the rerun gives."""
    from rovertrack.handoff import stereo

    real = stereo.dense_stereo

    def failing(*args: Any, params: Any = None, **kwargs: Any) -> Any:
        if params is not None and params.roi_half_px == run_near._RERUN_REACH_PX:
            return stereo._failed("all_invalid_disparity", None)
        return real(*args, params=params, **kwargs)

    monkeypatch.setattr(stereo, "dense_stereo", failing)
    got = track_traverse(clear, params=PARAMS)
    off = track_traverse(clear, params=PARAMS.updated({"relief_rerun_range_m": 0}, "t"))
    noted = [r for r in got if "relief_rerun" in r.reason]
    assert len(noted) == 1
    assert "relief_rerun_failed:all_invalid_disparity" in noted[0].reason.split("+")
    for a, b in zip(got, off, strict=True):
        assert (a.frame, a.camera, a.status) == (b.frame, b.camera, b.status)
        if a.ok:
            np.testing.assert_allclose(a.pixel, b.pixel, atol=1e-9)


def test_relief_corrected_answer_moves_the_3d_target(
    clear: Traverse, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A relief-corrected mast answer moves the 3D target with it: the hazard camera's
    handoff (which starts from the target's pixel) lands where the corrected point does."""
    from rovertrack.tracking import relief_correction
    from rovertrack.tracking.relief_correction import LinkSum

    # per run: (the answer's point, the offset) of each correction
    offsets: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}

    def run(size_m: float) -> list[TrackResult]:
        def fake(centres: Any, focal: Any, ends: Any, points: Any, X: Any, **_: Any) -> LinkSum:
            side = np.cross(np.asarray(X) - np.asarray(ends)[-1], [0.0, 0.0, 1.0])
            offsets.setdefault(size_m, []).append(
                (np.asarray(X), size_m * side / np.linalg.norm(side))
            )
            return LinkSum(offsets[size_m][-1][1], 1, len(centres))

        monkeypatch.setattr(relief_correction, "link_offset_sum", fake)
        return track_traverse(clear, params=PARAMS)

    still, moved, refused = run(0.0), run(0.008), run(0.02)  # mm across the line of sight
    assert any("relief_corrected" in r.reason.split("+") for r in moved)
    assert not any("relief_corrected" in r.reason for r in still)
    X, d = offsets[0.008][-1]  # the last mast image's, where the handoff starts
    first = {r.camera: r for r in reversed(moved) if r.camera.startswith("hazcam")}
    first_still = {r.camera: r for r in reversed(still) if r.camera.startswith("hazcam")}
    assert first and first.keys() == first_still.keys()
    for cam, r in first.items():
        model = clear.camera_model(clear.capture(r.frame, cam), "world")
        expected = np.asarray(model.project(np.stack([X - d, X])))
        want = float(np.hypot(*(expected[0] - expected[1])))
        got = float(np.hypot(*(r.pixel - first_still[cam].pixel)))
        assert want > 1.0 and abs(got - want) < 0.3 * want, (cam, got, want)
    # 20 mm is more than a chain's relief leaves: refused, said, and nothing moves
    noted = [r for r in refused if "relief_correction" in r.timings_ms]
    assert noted and all("relief_uncorrected:too_large" in r.reason for r in noted)
    for a, b in zip(refused, still, strict=True):
        assert (a.status, a.frame) == (b.status, b.frame)
        if a.ok:
            np.testing.assert_allclose(a.pixel, b.pixel, atol=1e-9)
