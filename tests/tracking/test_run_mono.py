"""Tracking without a stereo partner (one-camera designation) and on a rover without a mast
(rovertrack/tracking/run.py), on the small simulated traverse cut down."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import Traverse, open_traverse, validate_traverse
from rovertrack.datasets.schema import RangeSpec
from rovertrack.errors import DatasetError
from rovertrack.tracking.run import checks_skipped, track_traverse
from tests.support.traverse_cut import cut_traverse


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    out = tmp_path_factory.mktemp("mono") / "small"
    simulate(load_config("small"), out)
    return out


@pytest.fixture(scope="module")
def mono(small: Path) -> Path:
    """The traverse without the right mast camera: designation from the range map."""
    return cut_traverse(small, small.parent / "mono", drop=("mast_right",))


@pytest.fixture(scope="module")
def no_mast(small: Path) -> Path:
    """The traverse of a rover without a mast: designated in the front hazard camera at the
    handoff frame, tracked in it through base placement."""
    tr = open_traverse(small)
    cap = tr.capture(5, "hazcam_front_left")
    assert cap.target_pixel_true is not None
    des = {"frame": 5, "camera": cap.camera, "pixel": [float(x) for x in cap.target_pixel_true]}
    return cut_traverse(
        small, small.parent / "no_mast", drop=("mast_left", "mast_right"), no_mast=True,
        designation=des,
    )  # fmt: skip


def true_surface_point(tr: Traverse, frame: int, camera: str) -> np.ndarray:
    cap = tr.capture(frame, camera)
    depth = tr.depth(cap)
    assert depth is not None and tr.designation is not None
    u, v = tr.designation.pixel
    o, d = tr.camera_model(cap, "world", which="true").unproject(np.array([u, v]))
    return np.asarray(o + float(depth[round(v), round(u)]) * d)


def test_one_camera_run_designates_from_the_range_map_and_lists_skipped_checks(
    mono: Path,
) -> None:
    tr = open_traverse(mono)
    skipped = checks_skipped(tr)
    assert any(s.startswith("3d_check: no stereo partner for mast_left") for s in skipped)
    assert any("range map" in s for s in skipped)
    assert any(s.startswith("handoff_image:") for s in skipped)
    results = track_traverse(tr)
    first = results[0]
    assert (first.status, first.reason) == ("tracked", "designated")
    # The designated point is the true surface point within its uncertainty (the mast head's
    # pointing error of 0.012 rad per joint, simulated, dominates at 4.4 m).
    from rovertrack.pointing.one_camera import designate_one_camera, range_source_for

    cap0 = tr.capture(0, "mast_left")
    spec = range_source_for(tr, cap0)
    assert spec is not None and spec.source == "depth"
    d = designate_one_camera(tr, cap0, tr.designation.pixel, spec)  # type: ignore[union-attr]
    assert d.method == "depth"
    np.testing.assert_allclose(first.point_world, d.point_world)
    err = float(np.linalg.norm(first.point_world - true_surface_point(tr, 0, "mast_left")))
    assert err < 0.15  # 4.4 m * 0.012 rad * 2 joints, metres
    # The mast images are tracked without a 3D check; the run completes for every image.
    mast = [r for r in results[1:] if r.camera == "mast_left"]
    assert len(results) == 8  # 5 mast images, 3 hazard camera images
    tracked = [r for r in mast if r.status == "tracked"]
    assert len(tracked) >= 3
    for r in tracked:
        truth = tr.capture(r.frame, r.camera).target_pixel_true
        assert truth is not None
        assert float(np.hypot(*(r.pixel - truth))) < 1.0  # px
        assert np.isnan(r.check_3d_m)
    assert not any("check_3d" in r.reason for r in mast)


def test_a_stated_range_designation_lands_within_its_sigma(mono: Path, tmp_path: Path) -> None:
    tr = open_traverse(cut_traverse(mono, tmp_path / "nodepth", drop_depth=True))
    with pytest.raises(DatasetError, match="no stereo partner and no range source"):
        track_traverse(tr)
    truth = true_surface_point(open_traverse(mono), 0, "mast_left")
    origin = tr.camera_model(tr.capture(0, "mast_left"), "world").unproject(
        np.asarray(tr.designation.pixel)  # type: ignore[union-attr]
    )[0]
    r_true = float(np.linalg.norm(truth - origin))
    spec = RangeSpec("stated", 0.3, range_m=r_true + 0.2)
    results = track_traverse(tr, range_source=spec, camera_streams=["mast_left"])
    assert results[0].status == "tracked"
    assert any("stated range" in s for s in checks_skipped(tr, spec))


def test_validate_says_how_the_designation_can_run(small: Path, mono: Path, tmp_path: Path) -> None:
    assert validate_traverse(small).notes == []
    rep = validate_traverse(mono)
    assert rep.ok and rep.notes == [
        "designation (frame 0, mast_left): no stereo partner; located with its capture's "
        "range map (depth)"
    ]
    bare = validate_traverse(cut_traverse(mono, tmp_path / "bare", drop_depth=True))
    assert bare.ok and "cannot be located in 3D" in bare.notes[0]
    assert "--range-m" in bare.format().splitlines()[-1]


def test_a_rover_without_a_mast_tracks_in_the_body_cameras(no_mast: Path) -> None:
    tr = open_traverse(no_mast)
    assert not tr.rig.mast and tr.rig.mast_cameras == ()
    assert [s.split(":")[0] for s in checks_skipped(tr)] == ["mast_pointing"]
    results = track_traverse(tr)
    assert [(r.frame, r.camera) for r in results] == [
        (5, "hazcam_front_left"), (6, "hazcam_front_left"), (7, "hazcam_front_left"),
    ]  # fmt: skip
    assert results[0].reason == "designated"
    for r in results[1:]:
        assert r.status == "tracked", r.reason
        truth = tr.capture(r.frame, r.camera).target_pixel_true
        assert truth is not None
        assert float(np.hypot(*(r.pixel - truth))) < 1.0  # px
        assert r.check_3d_m < 0.05  # verified with the body pair, metres


def test_cli_run_and_track_without_a_partner(mono: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["run", str(mono), "-o", str(tmp_path / "run"), "-q"])
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "run" / "mono" / "metrics.json").read_text())
    assert any(s.startswith("3d_check: no stereo partner") for s in metrics["checks_skipped"])
    bare = cut_traverse(mono, tmp_path / "bare", drop_depth=True)
    res = CliRunner().invoke(cli, ["track", str(bare), "-o", str(tmp_path / "t1")])
    assert res.exit_code == 2 and "no stereo partner and no range source" in res.output
    res = CliRunner().invoke(
        cli, ["track", str(bare), "-o", str(tmp_path / "t2"), "--range-m", "4"]
    )
    assert res.exit_code == 2 and "--range-sigma-m" in res.output
    res = CliRunner().invoke(
        cli,
        ["track", str(bare), "-o", str(tmp_path / "t3"), "--range-m", "4.4", "--range-sigma-m",
         "0.3"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "skipped: 3d_check: no stereo partner for mast_left" in res.output
    prov = json.loads((tmp_path / "t3" / "provenance.json").read_text())
    assert prov["range_source"] == {"source": "stated", "sigma_m": 0.3, "range_m": 4.4}


def test_cli_designate_from_one_camera(mono: Path, tmp_path: Path) -> None:
    def designate(*extra: str) -> tuple[int, dict[str, Any] | None, str]:
        args = ["designate", str(mono), "--frame", "0", "--pixel", "153.98", "139.80", *extra]
        res = CliRunner().invoke(cli, args)
        try:
            return res.exit_code, json.loads(res.output), res.output
        except json.JSONDecodeError:
            return res.exit_code, None, res.output

    code, out, text = designate("--joint-sigma-rad", "0.012")
    assert code == 0 and out is not None, text
    assert (out["method"], out["pair"], out["camera"]) == ("depth", None, "mast_left")
    err = np.asarray(out["point_world_m"]) - np.asarray(out["truth"]["point_world_m"])
    C = np.asarray(out["cov_world_m2"])
    assert float(np.sqrt(err @ np.linalg.solve(C, err))) < 3.0  # within its uncertainty
    code, out, text = designate("--range-m", "4.4", "--range-sigma-m", "0.25")
    assert code == 0 and out is not None and out["method"] == "stated", text
    assert out["range_m"] == pytest.approx(4.4) and out["range_sigma_m"] == pytest.approx(0.25)
    code, _, text = designate("--range-m", "4.4", "--depth")
    assert code == 2 and "give one range source, got --range-m and --depth" in text
    code, _, text = designate("--mesh", str(tmp_path / "none.ply"), "--range-sigma-m", "0.1")
    assert code == 2 and "none.ply" in text
    flat = tmp_path / "flat.ply"
    flat.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "900 900 5\n901 900 5\n900 901 5\n3 0 1 2\n"
    )
    code, out, text = designate("--mesh", str(flat), "--range-sigma-m", "0.1")
    assert code == 1 and out is not None, text
    assert (out["status"], out["reason"], out["method"]) == ("failed", "ray_misses_surface", "mesh")
    bare = cut_traverse(mono, tmp_path / "bare", drop_depth=True)
    res = CliRunner().invoke(cli, ["designate", str(bare), "--frame", "0", "--pixel", "15", "13"])
    assert res.exit_code == 2 and "no stereo partner image and no range source" in res.output


def test_manifest_designation_range(mono: Path, tmp_path: Path) -> None:
    tr = open_traverse(mono)
    assert tr.designation is not None
    des = {"frame": 0, "camera": "mast_left", "pixel": tr.designation.pixel.tolist()}
    stated = cut_traverse(
        mono, tmp_path / "stated", drop_depth=True,
        designation={**des, "range": {"source": "stated", "range_m": 4.4, "sigma_m": 0.2}},
    )  # fmt: skip
    t2 = open_traverse(stated)
    assert t2.designation is not None and t2.designation.range == RangeSpec("stated", 0.2, 4.4)
    assert "stated range of 4.4 m" in validate_traverse(stated).notes[0]
    first = track_traverse(t2, camera_streams=["mast_left"])[0]
    assert first.reason == "designated"
    bad = cut_traverse(
        mono, tmp_path / "bad", designation={**des, "range": {"source": "stated", "sigma_m": 0.2}}
    )
    rep = validate_traverse(bad)
    assert [p.where for p in rep.problems] == ["traverse.yaml: designation.range"]
    assert "range_m" in rep.problems[0].message
    outside = cut_traverse(
        mono, tmp_path / "outside",
        designation={**des, "range": {"source": "mesh", "path": "../x.ply", "sigma_m": 0.1}},
    )  # fmt: skip
    rep = validate_traverse(outside)
    assert rep.problems[0].where == "traverse.yaml: designation.range.path"


def test_run_of_a_rover_without_a_mast_reports_no_handoff(no_mast: Path, tmp_path: Path) -> None:
    from rovertrack.pipeline.traverse_run import run_traverse

    out = run_traverse(no_mast, tmp_path / "run")
    assert out.status == "ok"
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["tracked"] == 3 and metrics["handoff_err_px"] is None
    assert metrics["checks_skipped"][0].startswith("mast_pointing: the rover has no")
    assert metrics["median_err_px"] < 1.0


def _pixel_error(tr: Traverse, r: Any) -> float:
    truth = tr.capture(r.frame, r.camera).target_pixel_true
    assert truth is not None
    return float(np.hypot(*(r.pixel - truth)))


def test_body_cameras_start_from_the_mast_range_map_without_mast_stereo(mono: Path) -> None:
    from rovertrack.tracking import handoff_start

    tr = open_traverse(mono)
    skipped = [s for s in checks_skipped(tr) if s.startswith("handoff_image:")]
    assert len(skipped) == 1 and "geometric handoff" in skipped[0]
    results = track_traverse(tr)
    body = [r for r in results if r.camera == "hazcam_front_left"]
    assert len(body) == 3
    first = body[0]
    assert first.reason.split("+") == [handoff_start.RANGE_MAP_REASON, "target_from_range_map"]
    # The projection of the re-located target is 14 px off; the rendered range map is not.
    truth = tr.capture(first.frame, first.camera).target_pixel_true
    assert truth is not None
    assert float(np.hypot(*(first.predicted_pixel - truth))) > 5.0  # px
    for r in body:
        assert r.status == "tracked", (r.frame, r.reason)
        assert _pixel_error(tr, r) < 1.5  # px (measured 0.2-0.4)
        assert r.check_3d_m < 0.05  # verified with the body pair, metres


def test_the_geometric_handoff_when_the_range_map_does_not_match(
    mono: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rovertrack.tracking import handoff_start

    real = handoff_start._render_and_match

    def unmatched(*args: Any) -> Any:
        res = real(*args)
        reason = f"{handoff_start.RANGE_MAP_REASON}+ncc_below_threshold"
        return dataclasses.replace(res, status="fallback", reason=reason)

    monkeypatch.setattr(handoff_start, "_render_and_match", unmatched)
    tr = open_traverse(mono)
    results = track_traverse(tr)
    first = next(r for r in results if r.camera == "hazcam_front_left")
    assert first.status == "tracked"
    assert first.reason.split("+") == [
        handoff_start.GEOMETRIC_REASON,
        "target_from_range_map",
        "range_map_handoff_failed:ncc_below_threshold",
    ]
    # The template is cut at the projection of the target re-located at the last tracked mast
    # image (frame 3, 1.9 m away): much nearer the truth than the designated point's (35 px).
    np.testing.assert_allclose(first.pixel, first.predicted_pixel)
    assert 5.0 < _pixel_error(tr, first) < 25.0  # px (measured 14.1)
    assert first.check_3d_m < 0.3  # the body pair's point there, within the target's sigma


def test_without_a_range_map_the_body_tracker_starts_at_the_projection(
    mono: Path, tmp_path: Path
) -> None:
    from rovertrack.tracking import handoff_start

    tr = open_traverse(cut_traverse(mono, tmp_path / "nodepth", drop_depth=True))
    truth = true_surface_point(open_traverse(mono), 0, "mast_left")
    origin = tr.camera_model(tr.capture(0, "mast_left"), "world").unproject(
        np.asarray(tr.designation.pixel)  # type: ignore[union-attr]
    )[0]
    spec = RangeSpec("stated", 0.3, range_m=float(np.linalg.norm(truth - origin)))
    results = track_traverse(tr, range_source=spec)
    first = next(r for r in results if r.camera == "hazcam_front_left")
    # Nothing to re-locate the target with: the designated point's projection, checked by the
    # body pair (its point lies within the stated range's 0.3 m of the target).
    assert first.status == "tracked"
    assert first.reason.split("+") == [
        handoff_start.GEOMETRIC_REASON,
        "target_not_relocated:no_range_map",
    ]
    np.testing.assert_allclose(first.pixel, first.predicted_pixel)
    assert first.check_3d_m < 0.5  # metres
    assert np.isfinite(first.point_world).all()


def test_an_unreadable_range_map_at_the_handoff_is_named_and_the_run_goes_on(
    mono: Path, tmp_path: Path
) -> None:
    from rovertrack.tracking import handoff_start

    broken = cut_traverse(mono, tmp_path / "broken")
    tr = open_traverse(broken)
    last = max(
        (r for r in track_traverse(tr) if r.camera == "mast_left" and r.status == "tracked"),
        key=lambda r: r.frame,
    )
    depth = tr.capture(last.frame, "mast_left").depth
    assert depth is not None
    (broken / depth).write_bytes(b"not a range map")
    results = track_traverse(open_traverse(broken))
    first = next(r for r in results if r.camera == "hazcam_front_left")
    notes = first.reason.split("+")
    # The target stays at the designation, whose own range map (from 4.8 m) is tried, then
    # the geometric handoff (measured: the render had too few points, template_without_data).
    assert notes[0] in (handoff_start.RANGE_MAP_REASON, handoff_start.GEOMETRIC_REASON)
    assert notes[1].startswith("target_not_relocated:unreadable:") and depth in notes[1]
    assert len(results) == 8
