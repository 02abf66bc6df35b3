"""Tests of rovertrack.evaluation.metrics (errors against ground truth, failure counts)."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rovertrack.evaluation.metrics import image_errors, summarize


class FakeTraverse:
    def __init__(self, caps: dict[tuple[int, str], Any]) -> None:
        self.caps = caps

    def capture(self, frame: int, camera: str) -> Any:
        return self.caps[(frame, camera)]


def _cap(stop: int, stage: str, truth: list[float] | None, vis: str) -> Any:
    px = None if truth is None else np.array(truth)
    return SimpleNamespace(stop=stop, stage=stage, target_pixel_true=px, target_visibility=vis)


def _res(frame: int, camera: str, status: str, pixel: list[float], ms: float = 2.0) -> Any:
    return SimpleNamespace(
        frame=frame,
        camera=camera,
        status=status,
        reason="",
        pixel=np.array(pixel),
        timings_ms={"total": ms + 1.5, "predict": 0.5, "check_3d": 1.0},
    )


def test_errors_and_failure_counts() -> None:
    tr = FakeTraverse(
        {
            (1, "mast_left"): _cap(1, "approach", [100.0, 100.0], "visible"),
            (2, "mast_left"): _cap(2, "approach", [110.0, 100.0], "visible"),
            (3, "mast_left"): _cap(3, "approach", [120.0, 100.0], "occluded"),
            (4, "mast_left"): _cap(4, "handoff", [130.0, 100.0], "visible"),
            (5, "hazcam_front_left"): _cap(4, "handoff", [50.0, 60.0], "visible"),
        }
    )
    results = [
        _res(1, "mast_left", "tracked", [100.3, 100.4]),  # 0.5 px
        _res(2, "mast_left", "tracked", [120.0, 100.0]),  # 10 px, claims tracked: unflagged
        _res(3, "mast_left", "lost", [math.nan, math.nan]),  # occluded and said so
        _res(4, "mast_left", "fallback", [136.0, 108.0]),  # 10 px, flagged
        _res(5, "hazcam_front_left", "tracked", [50.0, 61.0], ms=4.0),  # 1 px
    ]
    rows = image_errors(tr, results)
    assert rows[0]["error_px"] == pytest.approx(0.5)
    assert math.isnan(rows[2]["error_px"]) and not rows[2]["visible"]
    s = summarize(rows)
    assert s["failures"] == 2 and s["flagged"] == 1 and s["unflagged"] == 1
    assert s["occluded"] == 1 and s["lost_when_occluded"] == 1
    assert s["final_mast_error_px"] == 10.0
    assert s["body"]["median"] == 1.0
    assert s["mast"]["n"] == 3
    assert s["status"] == {"tracked": 3, "fallback": 1, "lost": 1, "missing_image": 0}
    assert s["time_ms"] == 2.0  # the update alone, without prediction and 3D check
    assert s["check_ms"] == 1.0


def test_a_handoff_image_is_not_an_update() -> None:
    """The handoff stage's image (its timings have handoff_stereo) has no update time: the
    handoff starts the tracker there, with its own benchmark."""
    tr = FakeTraverse(
        {
            (1, "mast_left"): _cap(1, "approach", [100.0, 100.0], "visible"),
            (2, "hazcam_front_left"): _cap(2, "handoff", [50.0, 60.0], "visible"),
        }
    )
    handoff = _res(2, "hazcam_front_left", "tracked", [50.0, 60.0], ms=400.0)
    handoff.timings_ms["handoff_stereo"] = 300.0
    rows = image_errors(tr, [_res(1, "mast_left", "tracked", [100.0, 100.0]), handoff])
    assert rows[0]["time_ms"] == 2.0 and math.isnan(rows[1]["time_ms"])
    assert summarize(rows)["time_ms"] == 2.0


def test_a_lost_visible_target_is_a_flagged_failure() -> None:
    tr = FakeTraverse({(1, "mast_left"): _cap(1, "approach", [10.0, 10.0], "visible")})
    s = summarize(image_errors(tr, [_res(1, "mast_left", "lost", [math.nan, math.nan])]))
    assert s["failures"] == 1 and s["flagged"] == 1 and s["unflagged"] == 0
    assert s["all"]["n"] == 0 and math.isnan(s["all"]["median"])


def _frame(frame: int, camera: str, stage: str, status: str, err: float, **kw: Any) -> dict:
    row = {
        "frame": frame,
        "camera": camera,
        "stop": frame,
        "stage": stage,
        "status": status,
        "reason": kw.pop("reason", ""),
        "err_px": err,
        "u_true": 1.0,
        "visibility": kw.pop("visibility", "visible"),
        "point_world_x_m": math.nan,
        "point_world_y_m": math.nan,
        "point_world_z_m": math.nan,
        "time_total_ms": 5.0,
        "time_predict_ms": 1.0,
        "time_check_3d_ms": 2.0,
    }
    row.update(kw)
    return row


def test_traverse_metrics_of_frames_rows() -> None:
    from rovertrack.evaluation.metrics import traverse_metrics

    nan = math.nan
    frames = [
        _frame(0, "mast_left", "panorama", "tracked", 0.0, reason="designated",
               point_world_x_m=1.0, point_world_y_m=0.0, point_world_z_m=0.0),
        _frame(1, "mast_left", "approach", "tracked", 0.5,
               point_world_x_m=2.0, point_world_y_m=0.0, point_world_z_m=0.0),
        _frame(2, "mast_left", "approach", "missing_image", nan,
               reason="missing_image:images/mast_left/000002.png: gone"),
        _frame(3, "mast_left", "handoff", "fallback", 3.0,
               point_world_x_m=9.0, point_world_y_m=9.0, point_world_z_m=9.0),  # not verified
        _frame(4, "hazcam_front_left", "handoff", "lost", nan),
        _frame(5, "hazcam_front_left", "base_placement", "tracked", 1.5,
               point_world_x_m=2.0, point_world_y_m=0.3, point_world_z_m=0.4),
        _frame(6, "hazcam_front_left", "base_placement", "tracked", nan, visibility="occluded"),
    ]  # fmt: skip
    m = traverse_metrics(frames, target_world=[2.0, 0.0, 0.0])
    assert m["frames"] == 7 and m["tracked"] == 4 and m["lost"] == 1
    assert m["missing_image"] == 1 and m["fallback"] == 1
    assert m["median_err_px"] == 1.5  # 0.5, 3.0, 1.5: the designation image left out
    assert m["max_err_px"] == 3.0
    assert m["final_err_px"] == 3.0  # the last mast image (handoff stop)
    assert m["handoff_err_px"] == 1.5  # the first body result that gives a pixel
    assert m["target_err_m"] == pytest.approx(0.5)  # last tracked point: (2, 0.3, 0.4)
    assert m["problems"] == ["frame 2 mast_left: missing_image:images/mast_left/000002.png: gone"]
    assert m["timing"]["update_ms_median"] == 2.0
    assert traverse_metrics(frames)["target_err_m"] is None  # no truth: unknown (JSON null)


def test_traverse_metrics_flags_a_failed_designation() -> None:
    from rovertrack.evaluation.metrics import traverse_metrics

    frames = [
        _frame(0, "mast_left", "panorama", "lost", math.nan, reason="designation_failed:x"),
        _frame(1, "mast_left", "approach", "lost", math.nan, reason="designation_failed:x"),
    ]
    m = traverse_metrics(frames)
    assert m["problems"] == ["designation failed: designation_failed:x"]
    assert m["median_err_px"] is None and m["designation"]["status"] == "lost"


def _plane_scene(tilt_deg: float) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """A 200x200 pinhole camera at the origin looking along +z at the plane through (0, 0, 5)
    whose normal is tilted ``tilt_deg`` from the view axis about x; its exact range map."""
    from rovertrack.calib.cahv import CAHV

    f, n = 300.0, 200
    model = CAHV.from_intrinsics(
        [[f, 0.0, (n - 1) / 2], [0.0, f, (n - 1) / 2], [0.0, 0.0, 1.0]],
        np.eye(4),
        width=n,
        height=n,
    )
    t = np.deg2rad(tilt_deg)
    normal = np.array([0.0, np.sin(t), -np.cos(t)])
    p0 = np.array([0.0, 0.0, 5.0])
    uu, vv = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    o, d = model.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1))
    rng = ((p0 - o) @ normal) / (d @ normal)
    return model, rng.reshape(n, n), normal, p0


@pytest.mark.parametrize("tilt_deg", [0.0, 60.0])
def test_surface_offset_on_a_plane(tilt_deg: float) -> None:
    """On a plane the offset is exact (bilinear ranges of a plane are nearly exact) and the
    incidence is the cosine of the tilt."""
    from rovertrack.evaluation.metrics import surface_offset

    model, rng, normal, X = _plane_scene(tilt_deg)
    q = model.project(X[None])[0]
    answer = q + np.array([0.0, 2.0])  # 2 px off along v, the tilted direction
    got = surface_offset(model, rng, answer, X)
    o, d = model.unproject(answer[None])
    hit = o[0] + d[0] * ((X - o[0]) @ normal) / (d[0] @ normal)
    assert got.offset_m == pytest.approx(float(np.linalg.norm(hit - X)), rel=1e-3)
    assert got.incidence_cos == pytest.approx(np.cos(np.deg2rad(tilt_deg)), abs=2e-3)
    # The same pixel error is a larger surface offset on the oblique plane: 2 px at 5 m and
    # f = 300 px is 3.3 cm head-on, twice that at 60 deg.
    assert got.offset_m == pytest.approx(2 * 5.0 / 300.0 / np.cos(np.deg2rad(tilt_deg)), rel=0.05)
    assert surface_offset(model, rng, q, X).offset_m < 1e-9


def test_surface_offset_is_nan_off_the_surface() -> None:
    from rovertrack.evaluation.metrics import surface_offset

    model, rng, _, X = _plane_scene(0.0)
    rng[:, 120:] = np.nan  # no hit there
    rng[:, 110:120] *= 1.5  # a depth edge at column 110
    for px in ([150.0, 99.5], [109.5, 99.5], [-3.0, 99.5], [np.nan, 99.5]):
        assert math.isnan(surface_offset(model, rng, px, X).offset_m)


def test_the_relief_correction_is_not_in_the_update_time() -> None:
    """The runner's relief correction near the rock is its own stage after the update."""
    tr = FakeTraverse({(1, "mast_left"): _cap(1, "approach", [100.0, 100.0], "visible")})
    r = _res(1, "mast_left", "tracked", [100.0, 100.0])
    r.timings_ms["relief_correction"] = 35.0
    r.timings_ms["total"] += 35.0
    assert image_errors(tr, [r])[0]["time_ms"] == 2.0
