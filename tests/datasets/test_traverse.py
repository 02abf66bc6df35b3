"""Tests of rovertrack.datasets.traverse: open_traverse, lazy images, camera models per capture."""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from rovertrack.datasets import (
    STAGES,
    VISIBILITIES,
    Traverse,
    open_traverse,
    validate_traverse,
)
from rovertrack.errors import DatasetError
from rovertrack.geometry import T_from_q_wxyz_t
from tests.datasets import CAMERAS, HEIGHT, WIDTH, write_small_traverse
from tests.support.mutations import mutated

FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def source() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield write_small_traverse(Path(tmp) / "t")


@pytest.fixture
def traverse(source: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(source, tmp_path / "t", symlinks=True))


def _replace(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def test_open_reads_structure_not_images(traverse: Path) -> None:
    shutil.rmtree(traverse / "images")  # images are read lazily
    t = open_traverse(traverse)
    assert isinstance(t, Traverse)
    assert t.name == "small"
    assert t.frames() == (0, 1, 2)
    assert len(t.captures) == 9
    assert [c.index for c in t.captures] == list(range(9))
    assert t.image_bits == dict.fromkeys(t.rig.cameras, 12)
    assert t.world_frame == "world"
    assert {c.camera for c in t.captures} == set(CAMERAS)
    assert all(c.stage in STAGES and c.target_visibility in VISIBILITIES for c in t.captures)
    assert t.designation is not None
    assert (t.designation.frame, t.designation.camera) == (0, "mast_left")
    with pytest.raises(
        DatasetError, match=r"line 2 \(frame 0, mast_left\): image: images/.*no such file"
    ):
        t.image(0)


def test_also_opens_from_the_manifest_path(traverse: Path) -> None:
    assert open_traverse(traverse / "traverse.yaml").path == traverse


def test_capture_lookup(traverse: Path) -> None:
    with open_traverse(traverse) as t:
        c = t.capture(1, "mast_right")
        assert (c.frame, c.camera) == (1, "mast_right")
        assert t.captures[c.index] is c
        with pytest.raises(DatasetError, match=r"no capture of camera 'mast_right' at frame 7"):
            t.capture(7, "mast_right")
        with pytest.raises(DatasetError, match="no capture 99"):
            t.image(99)


def test_images_are_normalized_by_bits(traverse: Path) -> None:
    t = open_traverse(traverse)
    raw = t.image(3, normalize=False)
    assert raw.dtype == np.uint16
    assert raw.shape == (HEIGHT, WIDTH)
    norm = t.image(t.captures[3])
    assert norm.dtype == np.float32
    np.testing.assert_allclose(norm, raw / 4095.0, rtol=1e-6)
    assert float(norm.max()) <= 1.0
    depth = t.depth(3)
    assert depth is not None
    assert depth.dtype == np.float32
    assert np.isnan(depth[0, :5]).all()
    assert np.nanmin(depth) >= 2.0


def test_joints_and_camera_models(traverse: Path) -> None:
    t = open_traverse(traverse)
    c = t.capture(1, "mast_left")
    assert t.joints(c) == {"pan": c.pan_measured_rad, "tilt": c.tilt_measured_rad}
    assert t.joints(c, "commanded") == {"pan": 0.1, "tilt": -0.31}
    expected = t.rig.camera_in("mast_left", None, t.joints(c))
    pts = np.random.default_rng(0).normal(size=(30, 3)) + np.array([6.0, 0.0, 0.0])
    got = t.camera_model(c)
    assert got.frame == "rover"
    np.testing.assert_allclose(got.project(pts), expected.project(pts), atol=1e-9)
    T = c.T_world_from_rover_est
    pts_world = pts @ T[:3, :3].T + T[:3, 3]
    world = t.camera_model(c, "world")
    assert world.frame == "world"
    np.testing.assert_allclose(world.project(pts_world), expected.project(pts), atol=1e-6)
    assert c.T_world_from_rover_true is not None
    Tt = c.T_world_from_rover_true
    true_world = t.camera_model(c, "world", "true")
    np.testing.assert_allclose(
        true_world.project(pts @ Tt[:3, :3].T + Tt[:3, 3]), expected.project(pts), atol=1e-6
    )
    haz = t.capture(1, "hazcam_front_left")  # a body camera needs no joint angles
    assert math.isnan(haz.pan_measured_rad)
    assert t.camera_model(haz).image_size == (WIDTH, HEIGHT)
    with pytest.raises(ValueError, match=r"rover\|world"):
        t.camera_model(c, "site")  # type: ignore[arg-type]


def test_nan_measured_angle_falls_back_to_commanded(traverse: Path) -> None:
    csv = traverse / "captures.csv"
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1].split(",")
    cells[header.index("pan_measured_rad")] = ""
    lines[1] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    t = open_traverse(traverse)
    c = t.captures[0]
    assert math.isnan(c.pan_measured_rad)
    expected = t.rig.camera_in("mast_left", None, {"pan": 0.1, "tilt": c.tilt_measured_rad})
    pts = np.array([[5.0, 0.2, 0.5], [4.0, -0.3, 0.8]])
    np.testing.assert_allclose(t.camera_model(c).project(pts), expected.project(pts), atol=1e-9)
    cells[header.index("pan_commanded_rad")] = ""
    lines[1] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    t = open_traverse(traverse)
    with pytest.raises(DatasetError, match=r"line 2 \(frame 0, mast_left\): no pan angle"):
        t.camera_model(t.captures[0])


def test_hand_written_traverse(tmp_path: Path, source: Path) -> None:
    """A traverse written by hand: short YAML, columns in another order, 4-digit quaternions."""
    root = tmp_path / "hand"
    (root / "cameras").mkdir(parents=True)
    shutil.copy(source / "cameras" / "hazcam_front_left.cahvore", root / "cameras" / "haz.cahvore")
    shutil.copytree(source / "images" / "hazcam_front_left", root / "img")
    (root / "traverse.yaml").write_text(
        "format: rovertrack-traverse\nversion: 1\nname: by hand\n"
        "rover:\n"
        "  frames:\n"
        "    rover: {parent: null}\n"
        "    mast: {parent: rover, type: revolute, joint: pan, axis: [0, 0, 1]}\n"
        "    head: {parent: mast, type: revolute, joint: tilt, axis: [0, 1, 0]}\n"
        "    haz: {parent: rover, type: fixed, xyz_m: [0.5, 0, -0.5],\n"
        "          rpy_rad: [-1.5708, 0, -1.5708]}\n"
        "  cameras: {haz: {model: cameras/haz.cahvore, bits: 12}}\n"
        "captures: table.csv\n"
    )
    from rovertrack.datasets.schema import COLUMNS

    cols = list(reversed(COLUMNS))
    row = dict.fromkeys(cols, "") | {
        "time_ns": "1", "frame": "0", "stop": "0", "stage": "approach", "camera": "haz",
        "image": "img/000000.png", "est_x_m": "0", "est_y_m": "0", "est_z_m": "0",
        "est_qw": "0.7071", "est_qx": "0", "est_qy": "0", "est_qz": "0.7071",
    }  # fmt: skip
    (root / "table.csv").write_text(",".join(cols) + "\n" + ",".join(row[c] for c in cols) + "\n")
    t = open_traverse(root)
    assert t.name == "by hand"
    assert t.image_bits == {"haz": 12}
    np.testing.assert_allclose(
        t.captures[0].T_world_from_rover_est, T_from_q_wxyz_t([1, 0, 0, 1], [0, 0, 0]), atol=1e-12
    )
    assert t.image(0).shape == (HEIGHT, WIDTH)
    assert validate_traverse(root).ok, validate_traverse(root).format()


@pytest.mark.parametrize(
    ("file", "old", "new", "match"),
    [
        (
            "traverse.yaml",
            "version: 1",
            "version: 3",
            r"traverse.yaml: version: 3 is not one of \[1, 2\]",
        ),
        ("traverse.yaml", "bits: 12", "bits: 40", r"rover.cameras.mast_left.bits: 40 is greater"),
        (
            "traverse.yaml",
            "cameras/mast_left.cahvor",
            "../mast_left.cahvor",
            r"'\.\.' is not allowed",
        ),
        (
            "traverse.yaml",
            "cameras/mast_left.cahvor",
            "cameras/none.cahvor",
            r"mast_left.model: .*none",
        ),
        (
            "traverse.yaml",
            "captures: captures.csv",
            "captures: nothing.csv",
            "nothing.csv: cannot read",
        ),
        (
            "traverse.yaml",
            "camera: mast_left",
            "camera: nocam",
            "designation.camera: no camera 'nocam'",
        ),
        (
            "traverse.yaml",
            "frame: 0",
            "frame: 9",
            "designation: no capture of camera mast_left at frame 9",
        ),
        (
            "traverse.yaml",
            "name: small",
            "name: [1",
            r"traverse.yaml: line \d+, column \d+: invalid YAML",
        ),
        ("captures.csv", ",approach,", ",roving,", r"captures.csv: line 5: stage: expected one of"),
        (
            "captures.csv",
            "time_ns,frame",
            "time_ns,frames",
            "line 1: header: missing frame; unknown frames",
        ),
        (
            "captures.csv",
            "images/mast_right/000001.png",
            "/tmp/x.png",
            r"line 6: image: '/tmp/x.png'",
        ),
    ],
)
def test_first_problem_is_raised_with_its_place(
    traverse: Path, file: str, old: str, new: str, match: str
) -> None:
    _replace(traverse / file, old, new)
    with pytest.raises(DatasetError, match=match):
        open_traverse(traverse)


def test_repeated_capture_and_missing_folder(traverse: Path) -> None:
    csv = traverse / "captures.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([*lines, lines[1]]) + "\n")
    with pytest.raises(DatasetError, match="line 11: frame 0, camera mast_left repeats line 2"):
        open_traverse(traverse)
    with pytest.raises(DatasetError, match="not a traverse folder"):
        open_traverse(traverse / "nothing")
    (traverse / "traverse.yaml").unlink()
    with pytest.raises(DatasetError, match=r"traverse\.yaml: missing"):
        open_traverse(traverse)


# ------------------------------------------------------------------------------ fuzzing
def _seed(name: str) -> list[str]:
    with tempfile.TemporaryDirectory() as tmp:
        path = write_small_traverse(Path(tmp) / "t", frames=2)
        return [(path / name).read_text()]


MANIFESTS = _seed("traverse.yaml")
TABLES = _seed("captures.csv")


def _check_mutant(root: Path, name: str, text: str) -> None:
    (root / name).write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        t = open_traverse(root)
    except DatasetError:
        pass
    else:  # a valid result: every capture has a model and a pose
        for c in t.captures:
            assert c.camera in t.rig.cameras
            assert c.T_world_from_rover_est.shape == (4, 4)
    report = validate_traverse(root)  # never raises
    assert report.ok or report.problems


@FUZZ
@given(text=mutated(MANIFESTS))
def test_mutated_manifest_gives_dataset_error_or_a_traverse(traverse: Path, text: str) -> None:
    _check_mutant(traverse, "traverse.yaml", text)  # one copy; only this file changes


@FUZZ
@given(text=mutated(TABLES))
def test_mutated_table_gives_dataset_error_or_a_traverse(traverse: Path, text: str) -> None:
    _check_mutant(traverse, "captures.csv", text)
