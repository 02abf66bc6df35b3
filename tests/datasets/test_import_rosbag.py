"""import rosbag: a simulated traverse written to ROS 1 / ROS 2 bags and imported runs the same.

The reference is the "small" simulated traverse with OpenCV cameras (plumb_bob mast pair,
equidistant hazcams: what CameraInfo holds); tests/support/rosbag_writer.py writes every topic
the importer reads (images, CameraInfo, /tf_static, /tf, /joint_states, the pose with its
covariance, the true pose) as a logger would.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse
from rovertrack.datasets.importers.rosbag import import_rosbag
from rovertrack.pipeline.batch import run_batch
from tests.support.rosbag_writer import (
    Ros,
    Storage,
    bag_map,
    simulate_opencv,
    traverse_events,
    write_bag,
)

# Columns of frames.csv that the tracker computes (no truth, no timings).
TRACK_COLUMNS = (
    "u_pred", "v_pred", "u", "v", "pred_cov_uu", "pred_cov_uv", "pred_cov_vv", "search_half_u",
    "search_half_v", "ncc_u", "ncc_v", "ncc_score", "template_half_px", "point_world_x_m",
    "point_world_y_m", "point_world_z_m", "check_3d_m", "score", "lk_zncc", "warp_00", "warp_01",
    "warp_02", "warp_10", "warp_11", "warp_12",
)  # fmt: skip
EXACT_COLUMNS = ("frame", "time_ns", "stop", "stage", "camera", "status", "reason", "method")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_opencv(tmp_path_factory.mktemp("rosbag") / "small")


@pytest.fixture(scope="module")
def reference_run(reference: Path) -> Path:
    out = reference.parent / "run_ref"
    run_batch([reference], out, quiet=True)
    return out / reference.name


def _bag(
    reference: Path, tmp: Path, ros: Ros, *, storage: Storage = "sqlite3",
    compressed: tuple[str, ...] = (),
) -> tuple[Path, Path]:  # fmt: skip
    bag = tmp / ("run.bag" if ros == "ros1" else "run_bag")
    write_bag(traverse_events(reference, ros, compressed=compressed), bag, ros, storage=storage)
    map_path = tmp / "map.yaml"
    map_path.write_text(yaml.safe_dump(bag_map(reference, compressed=compressed)))
    return bag, map_path


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _close(a: str, b: str) -> bool:
    x, y = float(a or "nan"), float(b or "nan")
    return (math.isnan(x) and math.isnan(y)) or abs(x - y) <= 1e-9 * max(1.0, abs(x))


@pytest.mark.parametrize("ros", ["ros1", "ros2"])
def test_round_trip_gives_the_same_run(
    reference: Path, reference_run: Path, tmp_path: Path, ros: Ros
) -> None:
    """The imported traverse's captures equal the reference's (poses and covariances to
    float rounding, images bit for bit) and `rovertrack run` gives the same answers.

    Not compared: truth (a bag has no range maps or true target pixels) and timings. The
    Lucas-Kanade diagnostics (score, lk_zncc, warp) are: a hazcam rotation differs by 2.2e-16
    (its quaternion round trip), which once chose between two equally good template sizes
    (tests/tracking/test_stability.py).
    """
    bag, map_path = _bag(reference, tmp_path, ros)
    result = import_rosbag(tmp_path / "imported", [bag], bag_map=map_path)
    assert (result.n_frames, result.n_captures, result.skipped) == (8, 16, ())
    ref, imp = open_traverse(reference), open_traverse(result.path)
    assert imp.rig.pan_joint == "mast_pan_joint" and imp.rig.stereo_pairs == ref.rig.stereo_pairs
    for a, b in zip(ref.captures, imp.captures, strict=True):
        assert (a.time_ns, a.frame, a.stop, a.stage, a.camera) == (
            b.time_ns, b.frame, b.stop, b.stage, b.camera,
        )  # fmt: skip
        assert np.max(np.abs(a.T_world_from_rover_est - b.T_world_from_rover_est)) < 1e-15
        assert a.T_world_from_rover_true is not None and b.T_world_from_rover_true is not None
        assert np.max(np.abs(a.T_world_from_rover_true - b.T_world_from_rover_true)) < 1e-15
        assert a.pose_cov_est is not None and b.pose_cov_est is not None
        assert np.max(np.abs(a.pose_cov_est - b.pose_cov_est)) < 1e-18  # m^2, rad^2
        assert np.array_equal(ref.image(a, normalize=False), imp.image(b, normalize=False))
        if a.camera.startswith("mast"):
            assert (b.pan_measured_rad, b.tilt_measured_rad) == (
                a.pan_measured_rad, a.tilt_measured_rad,
            )  # fmt: skip
        # the camera in the rover frame through the imported rig's kinematics
        p = np.array([[3.0, -0.2, 0.4], [6.0, 0.5, -0.3], [1.2, 0.1, 0.4]])
        uv_a, uv_b = ref.camera_model(a).project(p), imp.camera_model(b).project(p)
        assert np.max(np.abs(uv_a - uv_b)) < 1e-9  # px
    assert imp.designation is not None and ref.designation is not None
    assert np.array_equal(imp.designation.pixel, ref.designation.pixel)
    out = tmp_path / "run"
    run_batch([result.path], out, quiet=True)
    got, want = _rows(out / "imported" / "frames.csv"), _rows(reference_run / "frames.csv")
    assert len(got) == len(want) == 8
    for g, w in zip(got, want, strict=True):
        for k in EXACT_COLUMNS:
            assert g[k] == w[k], (w["frame"], k)
        for k in TRACK_COLUMNS:
            assert _close(g[k], w[k]), (w["frame"], k, g[k], w[k])
    m_got = json.loads((out / "imported" / "metrics.json").read_text())
    m_want = json.loads((reference_run / "metrics.json").read_text())
    for k in ("frames", "tracked", "fallback", "lost", "missing_image"):
        assert m_got[k] == m_want[k], k
    assert m_got["target_err_m"] == pytest.approx(m_want["target_err_m"], abs=1e-12)


def test_mcap_with_compressed_images(reference: Path, tmp_path: Path) -> None:
    bag, map_path = _bag(reference, tmp_path, "ros2", storage="mcap", compressed=("mast_left",))
    assert any(p.suffix == ".mcap" for p in bag.iterdir())
    result = import_rosbag(tmp_path / "imported", [bag], bag_map=map_path)
    ref, imp = open_traverse(reference), open_traverse(result.path)
    for a, b in zip(ref.captures, imp.captures, strict=True):
        assert np.array_equal(ref.image(a, normalize=False), imp.image(b, normalize=False))


def test_cli(reference: Path, tmp_path: Path) -> None:
    bag, map_path = _bag(reference, tmp_path, "ros2")
    out = tmp_path / "trav"
    runner = CliRunner()
    args = ["import", "rosbag", str(out), str(bag), "--map", str(map_path),
            "--designate", "1", "mast_left", "100.5", "90.25"]  # fmt: skip
    res = runner.invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"wrote {out}: 8 frames, 16 images from 1 bag")
    des = open_traverse(out).designation
    assert des is not None and (des.frame, des.camera, des.pixel.tolist()) == (
        1, "mast_left", [100.5, 90.25],
    )  # fmt: skip
    res = runner.invoke(cli, args)
    assert res.exit_code == 2
    assert f"error: {out}: folder exists and is not empty; pass --overwrite" in res.output
    res = runner.invoke(cli, [*args[:-5], "--overwrite"])
    assert res.exit_code == 0, res.output
    assert open_traverse(out).designation.frame == 0  # type: ignore[union-attr]  # the map's
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
