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


class _PlaneTraverse:
    """What :func:`image_surface_offset_mm` reads of a traverse: a range map, a model, the
    true target."""

    def __init__(self, model: Any, rng: np.ndarray | None, target: np.ndarray) -> None:
        self.model, self.rng, self.target_world = model, rng, target

    def depth(self, capture: Any) -> np.ndarray | None:
        return self.rng

    def camera_model(self, capture: Any, frame: str, which: str) -> Any:
        assert (frame, which) == ("rover", "true")
        return self.model


def _plane_capture(truth: np.ndarray, vis: str = "visible") -> Any:
    return SimpleNamespace(
        target_pixel_true=truth, target_visibility=vis, T_world_from_rover_true=np.eye(4)
    )


@pytest.mark.parametrize("tilt_deg", [0.0, 60.0])
def test_image_surface_offset_mm_is_the_distance_on_the_plane(tilt_deg: float) -> None:
    """An answer a known distance from the target along the plane is that many mm off: 10 mm
    head-on, 10 mm on the plane tilted 60 deg (where it is half the pixels)."""
    from rovertrack.evaluation.metrics import image_surface_offset_mm

    model, rng, normal, X = _plane_scene(tilt_deg)
    along = np.cross(normal, [1.0, 0.0, 0.0])  # in the plane, in the tilted direction
    for mm in (10.0, 3.0):
        P = X + 1e-3 * mm * along / np.linalg.norm(along)
        answer = model.project(P[None])[0]
        q = model.project(X[None])[0]
        tr = _PlaneTraverse(model, rng, X)
        got = image_surface_offset_mm(tr, _plane_capture(q), answer)
        assert got == pytest.approx(mm, abs=0.01)  # mm
    assert image_surface_offset_mm(tr, _plane_capture(q), q) < 1e-6


def test_image_surface_offset_mm_cancels_a_model_error() -> None:
    """The answer and the true pixel are both cast through the same model: a model rotated
    0.3 deg about its centre (a calibration error) gives the same offset."""
    from rovertrack.evaluation.metrics import image_surface_offset_mm
    from rovertrack.geometry.se3 import T_from_rotvec_t

    model, rng, _, X = _plane_scene(30.0)
    q = model.project(X[None])[0]
    answer = q + np.array([1.5, -2.0])
    exact = image_surface_offset_mm(_PlaneTraverse(model, rng, X), _plane_capture(q), answer)
    wrong = model.transformed(T_from_rotvec_t([np.deg2rad(0.3), 0.0, 0.0], np.zeros(3)))
    got = image_surface_offset_mm(_PlaneTraverse(wrong, rng, X), _plane_capture(q), answer)
    assert exact > 30.0 and got == pytest.approx(exact, rel=1e-3)


def test_image_surface_offset_mm_across_edges_and_when_unknown() -> None:
    """An answer past the rock's edge on the ground behind is measured to what its pixel saw;
    a true pixel on an edge uses the true target; no range map or a hidden target: NaN."""
    from rovertrack.evaluation.metrics import image_surface_offset_mm

    model, rng, _, X = _plane_scene(0.0)
    q = model.project(X[None])[0]  # (99.5, 99.5)
    rng[:, 110:] = 8.0  # behind the rock's edge at column 110: ground 3 m farther
    tr = _PlaneTraverse(model, rng, X)
    far = image_surface_offset_mm(tr, _plane_capture(q), [109.7, 99.0])  # nearest: (110, 99)
    o, d = model.unproject(np.array([[110.0, 99.0]]))
    assert far == pytest.approx(1e3 * np.linalg.norm(o[0] + 8.0 * d[0] - X), rel=1e-6)
    rng[:, :100] *= 1.1  # now the true pixel (99.5) straddles an edge: the true target stands in
    near = image_surface_offset_mm(_PlaneTraverse(model, rng, X), _plane_capture(q), [101.0, 99.5])
    assert near == pytest.approx(1.5 * 5.0 / 300.0 * 1e3, rel=1e-3)
    tr = _PlaneTraverse(model, None, X)
    assert math.isnan(image_surface_offset_mm(tr, _plane_capture(q), q))
    tr = _PlaneTraverse(model, rng, X)
    assert math.isnan(image_surface_offset_mm(tr, _plane_capture(q, "occluded"), q))
    assert math.isnan(image_surface_offset_mm(tr, _plane_capture(q), [np.nan, 1.0]))
    assert math.isnan(image_surface_offset_mm(tr, _plane_capture(q), [900.0, 1.0]))


def _pose(yaw_rad: float, xyz: list[float]) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = xyz
    return T


def _rover_run(drift: np.ndarray) -> tuple[list[dict], dict, np.ndarray]:
    """Frames of a run whose last base-placement stop measures the target 3 mm off in its own
    rover frame; the estimated poses are the true ones times ``drift``."""
    target = np.array([12.0, 4.0, 0.3])
    T_true = {5: _pose(0.4, [10.0, 3.0, 0.0]), 6: _pose(0.45, [10.6, 3.4, 0.0])}
    poses = {(k, "hazcam_front_left"): (drift @ T, T) for k, T in T_true.items()}
    measured = np.linalg.solve(T_true[6], np.append(target, 1.0))[:3] + np.array([0.003, 0, 0])
    world = (drift @ T_true[6] @ np.append(measured, 1.0))[:3]
    xyz = {f"point_world_{a}_m": float(v) for a, v in zip("xyz", world, strict=True)}
    frames = [
        _frame(0, "mast_left", "panorama", "tracked", 0.0, reason="designated"),
        _frame(5, "hazcam_front_left", "base_placement", "tracked", 0.4),
        _frame(6, "hazcam_front_left", "base_placement", "tracked", 0.3, **xyz),
    ]
    return frames, poses, target


def test_target_err_rover_mm_is_blind_to_the_pose_drift() -> None:
    """A 0.5 m, 3 deg drift of the estimated pose moves target_err_m to about half a metre;
    the rover-frame figure stays the 3 mm the body stereo measured it off by."""
    from rovertrack.evaluation.metrics import traverse_metrics

    frames, poses, target = _rover_run(np.eye(4))
    m = traverse_metrics(frames, target_world=target, poses=poses)
    assert m["target_err_m"] == pytest.approx(0.003, abs=1e-9)
    assert m["target_err_rover_mm"] == pytest.approx(3.0, abs=1e-6)
    assert m["target_err_rover_frame"] == 6
    frames, poses, target = _rover_run(_pose(np.deg2rad(3.0), [0.5, -0.2, 0.0]))
    m = traverse_metrics(frames, target_world=target, poses=poses)
    assert m["target_err_m"] > 0.4  # m: the drift
    assert m["target_err_rover_mm"] == pytest.approx(3.0, abs=1e-6)
    assert traverse_metrics(frames, target_world=target)["target_err_rover_mm"] is None


def test_target_err_rover_mm_holds_the_odometry_since_the_last_verified_point() -> None:
    """The last stop lost: the rover's belief is the point verified at the stop before, moved
    by its odometry; a drift of the last move (2 cm) adds to it."""
    from rovertrack.evaluation.metrics import traverse_metrics

    frames, poses, target = _rover_run(np.eye(4))
    xyz = {k: frames[2][k] for k in ("point_world_x_m", "point_world_y_m", "point_world_z_m")}
    frames[1].update(xyz)
    frames[2].update(status="lost", point_world_x_m=math.nan)
    T_est, T_true = poses[(6, "hazcam_front_left")]
    slip = _pose(0.0, [-0.02, 0.0, 0.0])  # the rover thinks it is 2 cm behind where it is
    poses[(6, "hazcam_front_left")] = (T_est @ slip, T_true)
    m = traverse_metrics(frames, target_world=target, poses=poses)
    assert m["target_err_m"] == pytest.approx(0.003, abs=1e-9)  # the world point did not move
    assert m["target_err_rover_mm"] == pytest.approx(23.0, abs=1e-6)  # 3 mm + 2 cm along x


def test_traverse_metrics_surface_offsets() -> None:
    from rovertrack.evaluation.metrics import traverse_metrics

    frames = [
        _frame(0, "mast_left", "panorama", "tracked", 0.0, reason="designated",
               surface_offset_mm=0.0),
        _frame(1, "mast_left", "approach", "tracked", 0.5, surface_offset_mm=4.0),
        _frame(2, "mast_left", "handoff", "tracked", 0.2, surface_offset_mm=1.0),
        _frame(3, "hazcam_front_left", "handoff", "lost", math.nan, surface_offset_mm=math.nan),
        _frame(4, "hazcam_front_left", "base_placement", "tracked", 0.3, surface_offset_mm=2.0),
    ]  # fmt: skip
    m = traverse_metrics(frames)
    assert m["final_surface_offset_mm"] == 1.0  # the last mast image
    assert m["median_surface_offset_mm"] == 2.0  # 4, 1, 2: the designation left out
    assert m["p95_surface_offset_mm"] == pytest.approx(np.percentile([4.0, 1.0, 2.0], 95))
    del frames[2]["surface_offset_mm"]  # a frames.csv written before the column: unknown
    assert traverse_metrics(frames)["final_surface_offset_mm"] is None
