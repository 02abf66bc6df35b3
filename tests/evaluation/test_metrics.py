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


def _sinusoids(n: int, seed: int = 0) -> Any:
    """A smooth texture (DN) as a sum of plane waves, exact at any shift: f(u, v)."""
    rng = np.random.default_rng(seed)
    k = 12
    om, th = rng.uniform(0.15, 0.9, k), rng.uniform(0.0, np.pi, k)
    ph, amp = rng.uniform(0.0, 2 * np.pi, k), rng.uniform(60.0, 160.0, k)

    def f(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        waves = [
            a * np.sin(w * (np.cos(t) * u + np.sin(t) * v) + p)
            for w, t, p, a in zip(om, th, ph, amp, strict=True)
        ]
        return 1500.0 + np.sum(waves, axis=0)

    return f


def test_localization_floor_is_what_lucas_kanade_reaches() -> None:
    """Lucas-Kanade (translation, gain and bias) of a 13x13 template between two noisy images
    of an exactly shifted texture scatters as the bound says: at high SNR it is efficient, and
    no estimator is much better (the bound is computed from one noisy image, so it carries a
    few per cent of scatter itself)."""
    from rovertrack.evaluation.metrics import localization_floor
    from rovertrack.tracking.lk import make_template, track_affine

    n, gain, read = 48, 4.0, 2.0
    f = _sinusoids(n)
    uu, vv = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    shift, c = np.array([0.3, -0.2]), np.array([23.0, 24.0])
    clean = f(uu, vv), f(uu - shift[0], vv - shift[1])
    rng = np.random.default_rng(1)

    def noisy(x: np.ndarray) -> np.ndarray:
        return rng.poisson(x * gain) / gain + rng.normal(0.0, read, x.shape)

    cov = localization_floor(noisy(clean[0]), c, 6, gain_e_per_dn=gain, read_noise_dn=read)
    found = []
    for _ in range(200):
        a, b = noisy(clean[0]), noisy(clean[1])
        tpl = make_template((a / 4095).astype(np.float32), c, 6, levels=1)
        warp0 = np.hstack([np.eye(2), (c + shift + 0.2)[:, None]])
        got = track_affine(
            tpl,
            [(b / 4095).astype(np.float32)],
            warp0,
            affine=False,
            max_iterations=30,
            eps_px=1e-4,
        )
        found.append(np.asarray(got.warp)[:, 2] - c)
    scatter = math.sqrt(float(np.sum(np.var(found, axis=0))))
    bound = math.sqrt(float(np.trace(cov)))
    assert 0.015 < bound < 0.04  # ~0.027 px: 12 bit, ~1500 DN, 100 DN waves
    assert 0.8 < scatter / bound < 1.25


def test_localization_floor_grows_with_noise_and_refuses_bad_input() -> None:
    """From recorded (noisy) images: more noise, or half the contrast, raise the floor."""
    from rovertrack.errors import ShapeError
    from rovertrack.evaluation.metrics import localization_floor

    f = _sinusoids(40)
    uu, vv = np.meshgrid(np.arange(40, dtype=float), np.arange(40, dtype=float))
    rng = np.random.default_rng(2)

    def recorded(x: np.ndarray, gain: float, read: float) -> np.ndarray:
        return rng.poisson(x * gain) / gain + rng.normal(0.0, read, x.shape)

    clean = f(uu, vv)
    quiet = localization_floor(
        recorded(clean, 4.0, 2.0), (20, 20), 6, gain_e_per_dn=4.0, read_noise_dn=2.0
    )
    loud = localization_floor(
        recorded(clean, 1.0, 20.0), (20, 20), 6, gain_e_per_dn=1.0, read_noise_dn=20.0
    )
    assert np.trace(loud) > 3 * np.trace(quiet)
    # With read noise only (the same everywhere), half the contrast is exactly four times the
    # variance; shot noise, larger where the texture is brighter, weights the pixels apart.
    flat = 1500.0 + 0.5 * (clean - 1500.0)
    only_read = {"gain_e_per_dn": 1e6, "read_noise_dn": 10.0}
    full = localization_floor(recorded(clean, 1e6, 10.0), (20, 20), 6, **only_read)
    half = localization_floor(recorded(flat, 1e6, 10.0), (20, 20), 6, **only_read)
    assert np.trace(half) == pytest.approx(4 * np.trace(full), rel=0.05)
    flat_window = localization_floor(np.full_like(clean, 1500.0), (20, 20), 6, **only_read)
    assert np.all(np.isinf(np.diag(flat_window)))  # no texture: nothing to find again
    with pytest.raises(ShapeError, match="window"):
        localization_floor(clean, (3, 20), 6, gain_e_per_dn=4.0, read_noise_dn=2.0)
    with pytest.raises(ValueError, match="gain_e_per_dn"):
        localization_floor(clean, (20, 20), 6, gain_e_per_dn=0.0, read_noise_dn=2.0)


def test_designation_floor_carries_the_bound_through_the_surface() -> None:
    """A plane seen head-on from 5 m and then from 2.5 m: every designation pixel is two later
    pixels, and so is the floor."""
    from rovertrack.evaluation.metrics import designation_floor, localization_floor

    model, rng_map, _, X = _plane_scene(0.0)
    T_world_from_later = np.eye(4)
    T_world_from_later[2, 3] = 2.5  # 2.5 m nearer the plane, same axis
    later = model.transformed(T_world_from_later)
    f = _sinusoids(200)
    uu, vv = np.meshgrid(np.arange(200, dtype=float), np.arange(200, dtype=float))
    img = f(uu, vv)
    p = model.project(X[None])[0]
    noise = {"gain_e_per_dn": 4.0, "read_noise_dn": 2.0}
    got = designation_floor(img, model, rng_map, p, later, half_px=6, **noise)
    alone = math.sqrt(float(np.trace(localization_floor(img, p, 6, **noise))))
    assert got.sigma_px == pytest.approx(alone)
    assert got.end_px_per_px == pytest.approx(2.0, rel=1e-3)
    assert got.end_sigma_px == pytest.approx(2.0 * alone, rel=1e-3)
    # Off the surface there is nothing to carry it through.
    rng_map[:] = np.nan
    assert math.isnan(
        designation_floor(img, model, rng_map, p, later, half_px=6, **noise).end_sigma_px
    )
