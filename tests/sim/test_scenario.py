"""Tests of rovertrack.sim.scenario: a small simulated traverse, end to end."""

from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
import pytest

from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import SimulationError, simulate

ZERO_ERRORS = [
    "scenario.drift_fraction=0",
    "scenario.heading_drift_rad_per_m=0",
    "scenario.attitude_sigma_rad=0",
    "scenario.triangulation_sigma_px=0",
    "scenario.pointing_sigma_rad=0",
    "scenario.encoder_sigma_rad=0",
]


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "small"
    simulate(load_config("small", seed=3), out)
    return out


@pytest.fixture(scope="module")
def exact(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "exact"
    simulate(load_config("small", seed=3, overrides=ZERO_ERRORS), out)
    return out


def _mast_offsets(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """True target pixel minus the commanded pixel of every left mast image, and image widths."""
    cfg = load_config("small")
    with open_traverse(path) as tr:
        w, h = tr.rig.cameras["mast_left"].image_size
        centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        offs = []
        for c in tr.captures:
            if c.camera != "mast_left":
                continue
            want = centre + (np.asarray(cfg.scenario.panorama_offset_px) if c.stop == 0 else 0.0)
            assert c.target_pixel_true is not None, f"frame {c.frame}: no true target pixel"
            offs.append(np.asarray(c.target_pixel_true) - want)
    return np.array(offs), np.array([w])


def test_small_traverse_validates(small: Path) -> None:
    report = validate_traverse(small)
    assert report.ok, report.format()


def test_scenario_stages_and_truth(small: Path) -> None:
    with open_traverse(small) as tr:
        stages = [c.stage for c in tr.captures]
        assert stages[0] == "panorama" and stages[-1] == "base_placement"
        assert {"approach", "handoff"} <= set(stages)
        assert tr.designation is not None and tr.designation.frame == 0
        assert tr.target_world is not None
        handoff = [c for c in tr.captures if c.stage == "handoff"]
        assert {c.camera for c in handoff} >= {"mast_left", "hazcam_front_left"}
        haz = [c for c in tr.captures if c.camera.startswith("hazcam") and c.stage != "approach"]
        assert all(c.target_visibility == "visible" for c in haz), [
            (c.frame, c.camera, c.target_visibility) for c in haz
        ]
        for c in tr.captures:
            assert c.T_world_from_rover_true is not None and c.pose_cov_est is not None
            assert tr.depth(c) is not None


def test_zero_errors_put_the_target_on_the_commanded_pixel(exact: Path) -> None:
    offs, _ = _mast_offsets(exact)
    assert len(offs) >= 4
    assert np.abs(offs).max() < 0.01  # px: the simulator and exact pointing agree


def test_default_errors_put_the_target_off_centre(small: Path) -> None:
    offs, w = _mast_offsets(small)
    ang_deg = np.hypot(*offs[1:].T) * 45.0 / w[0]  # approach frames, degrees off the pointing
    # The demo's 1024 px images: tens of pixels (22.8 px per degree).
    assert 0.2 < np.median(ang_deg) < 5.0, ang_deg


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    over = ["scenario.target_range_m=3", "scenario.base_placement_moves=1"]
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        simulate(load_config("small", seed=11, overrides=over), out)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    _, mismatch, errors = filecmp.cmpfiles(a, b, [str(f) for f in files], shallow=False)
    assert not mismatch and not errors


def test_noise_draw_redraws_only_the_image_noise(tmp_path: Path) -> None:
    import cv2
    import yaml

    from rovertrack.sim.scenario import made_with

    over = ["scenario.target_range_m=3", "scenario.base_placement_moves=1"]
    cfg0 = load_config("small", seed=11, overrides=over)
    cfg1 = load_config("small", seed=11, overrides=[*over, "noise_draw=1"])
    a, b = tmp_path / "a", tmp_path / "b"
    simulate(cfg0, a)
    simulate(cfg1, b)
    assert made_with(a, cfg0) and not made_with(a, cfg1) and made_with(b, cfg1)
    # The scene, poses, pointing and truth are the seed's: captures.csv and the range maps are
    # byte for byte the same, the images differ by sensor noise only.
    assert (a / "captures.csv").read_bytes() == (b / "captures.csv").read_bytes()
    depths = sorted(p.relative_to(a) for p in (a / "depth").rglob("*") if p.is_file())
    assert depths and all((a / d).read_bytes() == (b / d).read_bytes() for d in depths)
    images = sorted(p.relative_to(a) for p in (a / "images").rglob("*.png"))
    assert images
    for rel in images:
        ia = cv2.imread(str(a / rel), cv2.IMREAD_UNCHANGED)
        ib = cv2.imread(str(b / rel), cv2.IMREAD_UNCHANGED)
        assert ia is not None and ib is not None, rel
        diff = ia.astype(float) - ib.astype(float)
        assert np.any(diff != 0), rel
        # Independent draws of shot and read noise: the difference is zero-mean noise whose
        # spread is sqrt(2) that of one image's (~20 DN of shot noise at ~1700 DN, 4 e-/DN):
        # ~26 DN here.
        assert abs(float(np.mean(diff))) < 0.5, rel
        assert 15.0 < float(np.std(diff)) < 40.0, rel
    # A manifest written before the key existed (no noise_draw) was made with draw 0.
    doc = yaml.safe_load((a / "traverse.yaml").read_text(encoding="utf-8"))
    del doc["provenance"]["parameters"]["noise_draw"]
    (a / "traverse.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    assert made_with(a, cfg0) and not made_with(a, cfg1)


def test_walled_in_rover_is_a_clear_error(tmp_path: Path) -> None:
    cfg = load_config(
        "small", overrides=["terrain.rock_abundance=0.35", "scenario.rover_half_width_m=3.0"]
    )
    with pytest.raises(SimulationError, match="no path"):
        simulate(cfg, tmp_path / "x")


def test_range_maps_and_true_models_agree_across_the_pair(small: Path) -> None:
    """Unproject left pixels with the true range, re-project into the right camera: the right
    range map holds the same distance there (the stored truth is one consistent scene)."""
    rng = np.random.default_rng(0)
    with open_traverse(small) as tr:
        for stage in ("approach", "handoff"):
            cl = next(c for c in tr.captures if c.camera == "mast_left" and c.stage == stage)
            cr = tr.capture(cl.frame, "mast_right")
            left = tr.camera_model(cl, "world", which="true")
            right = tr.camera_model(cr, "world", which="true")
            dl, dr = tr.depth(cl), tr.depth(cr)
            assert dl is not None and dr is not None
            h, w = dl.shape
            px = rng.uniform([20, 20], [w - 20, h - 20], size=(400, 2))
            r = dl[np.rint(px[:, 1]).astype(int), np.rint(px[:, 0]).astype(int)]
            o, d = left.unproject(np.rint(px))
            X = o + r[:, None] * d
            q = right.project(X)
            ok = np.all(np.isfinite(q), axis=1) & np.isfinite(r)
            ok &= (q[:, 0] > 1) & (q[:, 0] < w - 2) & (q[:, 1] > 1) & (q[:, 1] < h - 2)
            qi = np.rint(q[ok]).astype(int)
            ro, rd = right.unproject(qi.astype(float))
            # Distance along the right ray at the nearest pixel centre vs the rendered range.
            dist = np.einsum("ij,ij->i", X[ok] - ro, rd)
            err = np.abs(dr[qi[:, 1], qi[:, 0]] - dist)
            assert ok.sum() > 200
            assert np.median(err) < 0.01, (stage, np.median(err))  # m, at a 256 px pixel pitch


def test_robustness_options_occlusion_and_moving_sun(tmp_path: Path) -> None:
    over = [
        "scenario.occluded_stops=[2]",
        "scenario.sun_azimuth_step_rad=0.2",
        "scenario.base_placement_moves=0",
    ]
    out = tmp_path / "occ"
    simulate(load_config("small", seed=3, overrides=over), out)
    with open_traverse(out) as tr:
        vis = {c.stop: c.target_visibility for c in tr.captures if c.camera == "mast_left"}
        assert vis[2] == "occluded"
        assert all(v == "visible" for s, v in vis.items() if s != 2), vis
        # The occluded frame's image differs from what it would be without the boulder: the
        # target's pixel is not the target (its range is shorter than the target's distance).
        c = next(c for c in tr.captures if c.stop == 2 and c.camera == "mast_left")
        depth = tr.depth(c)
        assert depth is not None and c.target_pixel_true is not None
        u, v = np.rint(c.target_pixel_true).astype(int)
        cam = tr.camera_model(c, "world", which="true")
        o, _ = cam.unproject(c.target_pixel_true)
        assert tr.target_world is not None
        assert depth[v, u] < np.linalg.norm(tr.target_world - o) - 0.05


def test_designation_of_the_simulated_target(small: Path) -> None:
    """Designating the panorama pixel finds the true target within its stated uncertainty."""
    from rovertrack.pointing import designate

    with open_traverse(small) as tr:
        assert tr.designation is not None and tr.target_world is not None
        cl = tr.capture(tr.designation.frame, "mast_left")
        cr = tr.capture(tr.designation.frame, "mast_right")
        res = designate(
            tr.image(cl),
            tr.image(cr),
            tr.camera_model(cl, "rover", which="true"),
            tr.camera_model(cr, "rover", which="true"),
            tr.designation.pixel,
            T_world_from_rover=cl.T_world_from_rover_true,
        )
        assert res.status == "ok", res.reason
        err = res.point_world - tr.target_world
        # Mahalanobis distance within 3.5 sigma in 3D (chi2 3 dof: p ~ 0.99).
        d2 = float(err @ np.linalg.solve(res.cov_world, err))
        assert d2 < 3.5**2, (err, np.sqrt(np.diag(res.cov_world)))
