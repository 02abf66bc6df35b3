"""Tests of rovertrack.datasets.writer: what is written reads back, bytes are reproducible."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.pinhole import PinholeModel
from rovertrack.datasets import TraverseWriter, open_traverse, read_image, validate_traverse
from rovertrack.datasets.images import read_depth, write_image
from rovertrack.errors import CalibrationError, DatasetError, ShapeError
from rovertrack.geometry import T_from_rotvec_t
from tests.datasets import HEIGHT, WIDTH, small_rig, write_small_traverse


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _capture(**over: Any) -> dict[str, Any]:
    args: dict[str, Any] = {
        "time_ns": 10,
        "frame": 0,
        "stop": 0,
        "stage": "approach",
        "camera": "mast_left",
        "image": np.zeros((HEIGHT, WIDTH), np.uint16),
        "T_world_from_rover_est": np.eye(4),
        "pan_measured_rad": 0.0,
        "tilt_measured_rad": 0.0,
    }
    return args | over


def test_same_input_same_bytes(tmp_path: Path) -> None:
    a = _files(write_small_traverse(tmp_path / "a", seed=4))
    b = _files(write_small_traverse(tmp_path / "b", seed=4))
    assert a.keys() == b.keys()
    assert "traverse.yaml" in a
    assert "captures.csv" in a
    assert "images/mast_left/000002.png" in a
    assert "depth/hazcam_front_left/000001.tif" in a
    assert "cameras/mast_left.cahvor" in a
    assert "cameras/hazcam_front_left.cahvore" in a
    for name in a:
        assert a[name] == b[name], name
    c = _files(write_small_traverse(tmp_path / "c", seed=5))
    assert c["images/mast_left/000000.png"] != a["images/mast_left/000000.png"]


def test_everything_reads_back(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rig = small_rig()
    img = rng.integers(0, 4096, (HEIGHT, WIDTH)).astype(np.uint16)
    depth = rng.random((HEIGHT, WIDTH)).astype(np.float32) * 5
    depth[1, 1] = np.nan
    T_est = T_from_rotvec_t([0.1, -0.2, 0.3], [1.0, 2.0, 0.3])
    T_true = T_from_rotvec_t([0.1, -0.2, 0.31], [1.01, 2.0, 0.3])
    A = rng.normal(size=(6, 6))
    cov = A @ A.T * 1e-4
    model = rig.camera_in("mast_left", None, {"pan": 0.2, "tilt": 0.1})
    with TraverseWriter(
        tmp_path / "t", rig, name="rb", image_bits={c: 12 for c in rig.cameras}
    ) as w:
        written = w.add_capture(
            **_capture(image=img, T_world_from_rover_est=T_est, pose_cov_est=cov),
            pan_commanded_rad=0.25,
            T_world_from_rover_true=T_true,
            target_pixel_true=[12.25, 7.5],
            target_visibility="visible",
            depth_m=depth,
            model=model,
            image_format="tiff",
        )
        w.set_designation(0, "mast_left", [3.0, 4.0])
        w.set_target([1.0, 2.0, 3.0])
    t = open_traverse(tmp_path / "t")
    cap = t.captures[0]
    assert cap.image == written.image == "images/mast_left/000000.tif"
    assert cap.model == "cameras/mast_left/000000.cahvor"
    for name in ("time_ns", "frame", "stop", "stage", "camera", "target_visibility", "depth"):
        assert getattr(cap, name) == getattr(written, name), name
    assert cap.pan_commanded_rad == 0.25
    assert math.isnan(cap.tilt_commanded_rad)
    np.testing.assert_array_equal(cap.T_world_from_rover_est, written.T_world_from_rover_est)
    np.testing.assert_allclose(cap.T_world_from_rover_est, T_est, atol=1e-15)
    assert cap.T_world_from_rover_true is not None
    np.testing.assert_allclose(cap.T_world_from_rover_true, T_true, atol=1e-15)
    np.testing.assert_array_equal(cap.pose_cov_est, cov)
    np.testing.assert_array_equal(cap.target_pixel_true, [12.25, 7.5])
    np.testing.assert_array_equal(t.image(cap, normalize=False), img)
    np.testing.assert_array_equal(t.depth(cap), depth)
    np.testing.assert_array_equal(t.designation.pixel, [3.0, 4.0])  # type: ignore[union-attr]
    np.testing.assert_array_equal(t.target_world, [1.0, 2.0, 3.0])
    assert t.manifest["provenance"]["generator"] == "rovertrack.datasets.TraverseWriter"
    pts = np.random.default_rng(1).normal(size=(20, 3)) + np.array([3.0, 0.0, 0.0])
    px_model = model.project(pts)
    px_read = t.camera_model(cap).project(pts)
    ok = np.isfinite(px_model).all(axis=1)
    assert ok.sum() > 5
    assert np.max(np.abs(px_read[ok] - px_model[ok])) < 1e-9  # px
    assert validate_traverse(tmp_path / "t").ok


@pytest.mark.parametrize("fmt", ["png", "tiff", "pgm"])
def test_image_formats_and_8_bit(tmp_path: Path, fmt: str) -> None:
    img = np.random.default_rng(2).integers(0, 256, (HEIGHT, WIDTH)).astype(np.uint8)
    with TraverseWriter(tmp_path / "t", small_rig(), name="f", image_bits=8) as w:
        w.add_capture(**_capture(image=img, image_format=fmt))
    t = open_traverse(tmp_path / "t")
    np.testing.assert_array_equal(t.image(0, normalize=False), img)
    norm = t.image(0)
    assert norm.dtype == np.float32
    np.testing.assert_allclose(norm, img / 255.0, atol=1e-7)


def test_an_existing_image_file_is_copied(tmp_path: Path) -> None:
    img = np.random.default_rng(3).integers(0, 4096, (HEIGHT, WIDTH)).astype(np.uint16)
    src = write_image(tmp_path / "SRC.PGM", img)
    with TraverseWriter(tmp_path / "t", small_rig(), name="copy") as w:
        cap = w.add_capture(**_capture(image=src))
    assert cap.image == "images/mast_left/000000.pgm"
    assert (tmp_path / "t" / cap.image).read_bytes() == src.read_bytes()
    np.testing.assert_array_equal(read_image(tmp_path / "t" / cap.image), img)


def test_pinhole_models_are_written_as_opencv_yaml(tmp_path: Path) -> None:
    rig = small_rig()
    pin = PinholeModel(50.0, 50.0, 31.5, 23.5, width=WIDTH, height=HEIGHT, frame="cam")
    rig = rig.with_cameras({"hazcam_front_left": pin})
    with TraverseWriter(tmp_path / "t", rig, name="pin") as w:
        w.add_capture(**_capture(camera="hazcam_front_left"))
    assert (tmp_path / "t" / "cameras" / "hazcam_front_left.yaml").is_file()
    t = open_traverse(tmp_path / "t")
    assert t.rig.cameras["hazcam_front_left"].kind == "PINHOLE"
    pts = np.array([[0.1, -0.2, 2.0], [0.3, 0.1, 1.0]])
    np.testing.assert_allclose(
        t.rig.cameras["hazcam_front_left"].project(pts), pin.project(pts), atol=1e-9
    )


@pytest.mark.parametrize(
    ("over", "error", "match"),
    [
        ({"stage": "driving"}, DatasetError, "stage: expected one of panorama"),
        ({"camera": "nocam"}, CalibrationError, "no camera 'nocam'"),
        ({"time_ns": 1.5}, DatasetError, "time_ns: expected an integer"),
        ({"frame": -1}, DatasetError, "add_capture: frame: expected an integer >= 0"),
        (
            {"image": np.zeros((HEIGHT, WIDTH + 1), np.uint16)},
            ShapeError,
            "65x48 px, the mast_left",
        ),
        ({"image": np.zeros((HEIGHT, WIDTH), np.float32)}, ShapeError, "2-D uint8 or uint16"),
        ({"image": np.full((HEIGHT, WIDTH), 4096, np.uint16)}, DatasetError, "do not fit 12 bits"),
        ({"image": np.zeros((HEIGHT, WIDTH), np.uint8)}, DatasetError, "do not fit 12 bits"),
        ({"T_world_from_rover_est": np.diag([1.0, 1.0, 2.0, 1.0])}, ShapeError, "not orthonormal"),
        ({"pose_cov_est": -np.eye(6)}, DatasetError, "est_cov: expected a positive semi-def"),
        ({"pose_cov_est": np.triu(np.ones((6, 6)))}, DatasetError, "est_cov: expected a symm"),
        ({"pose_cov_est": np.eye(3)}, ShapeError, r"pose_cov_est: expected shape \(6, 6\)"),
        ({"target_visibility": "gone"}, DatasetError, "target_visibility: expected one of"),
        ({"target_visibility": "visible"}, DatasetError, "'visible' needs the true target pixel"),
        ({"target_pixel_true": [1.0, np.nan]}, ShapeError, "target_pixel_true"),
        ({"depth_m": np.zeros((2, 2))}, ShapeError, "depth_m: shape"),
        ({"pan_measured_rad": np.inf}, DatasetError, "pan_measured_rad: expected a finite"),
        ({"image_format": "jpeg"}, DatasetError, "image_format"),
    ],
)
def test_bad_captures_are_refused(
    tmp_path: Path, over: dict[str, Any], error: type, match: str
) -> None:
    w = TraverseWriter(tmp_path / "t", small_rig(), name="bad")
    with pytest.raises(error, match=match):
        w.add_capture(**_capture(**over))
    assert not (tmp_path / "t" / "images").exists()  # nothing written for a refused capture
    assert not (tmp_path / "t" / "depth").exists()


def test_order_and_uniqueness_are_enforced(tmp_path: Path) -> None:
    w = TraverseWriter(tmp_path / "t", small_rig(), name="order")
    w.add_capture(**_capture(time_ns=10))
    with pytest.raises(DatasetError, match="frame 0, camera mast_left: captured already"):
        w.add_capture(**_capture(time_ns=20))
    with pytest.raises(DatasetError, match="does not follow 10"):
        w.add_capture(**_capture(time_ns=10, frame=1))
    with pytest.raises(DatasetError, match="the images of frame 0 share one time"):
        w.add_capture(**_capture(time_ns=11, camera="mast_right"))
    w.add_capture(**_capture(time_ns=10, camera="mast_right"))
    w.set_designation(5, "mast_left", [1.0, 2.0])
    with pytest.raises(
        DatasetError, match="designation: no capture of camera mast_left at frame 5"
    ):
        w.close()
    w.set_designation(0, "mast_left", [1.0, 2.0])
    assert w.close() == tmp_path / "t"
    assert w.close() == tmp_path / "t"  # idempotent
    with pytest.raises(DatasetError, match="closed"):
        w.add_capture(**_capture(time_ns=30, frame=1))


def test_manifest_is_written_last_and_not_after_an_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), TraverseWriter(tmp_path / "t", small_rig(), name="x") as w:
        w.add_capture(**_capture())
        assert not (tmp_path / "t" / "traverse.yaml").exists()
        raise RuntimeError
    assert not (tmp_path / "t" / "traverse.yaml").exists()  # unfinished, and it looks it
    assert (tmp_path / "t" / "images" / "mast_left" / "000000.png").exists()


def test_overwrite_rules(tmp_path: Path) -> None:
    write_small_traverse(tmp_path / "t", frames=2)
    with pytest.raises(
        DatasetError, match=r"not empty; --overwrite \(overwrite=True\) replaces it"
    ):
        TraverseWriter(tmp_path / "t", small_rig(), name="again")
    with TraverseWriter(tmp_path / "t", small_rig(), name="again", overwrite=True) as w:
        w.add_capture(**_capture())
    t = open_traverse(tmp_path / "t")
    assert t.name == "again"
    assert len(t.captures) == 1
    assert not (tmp_path / "t" / "depth").exists()  # the old files are gone
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match=r"not a traverse folder.*refusing"):
        TraverseWriter(other, small_rig(), name="x", overwrite=True)
    assert (other / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match="not a folder"):
        TraverseWriter(tmp_path / "file", small_rig(), name="x")


def test_bad_writer_arguments(tmp_path: Path) -> None:
    rig = small_rig()
    with pytest.raises(DatasetError, match="image_bits: no bit depth for cameras"):
        TraverseWriter(tmp_path / "a", rig, name="x", image_bits={"mast_left": 12})
    with pytest.raises(DatasetError, match=r"image_bits\['mast_left'\]: expected an integer 1..16"):
        TraverseWriter(tmp_path / "b", rig, name="x", image_bits=dict.fromkeys(rig.cameras, 17))
    with pytest.raises(DatasetError, match="name: expected a non-empty string"):
        TraverseWriter(tmp_path / "c", rig, name="")
    with pytest.raises(DatasetError, match=r"provenance\.parameters\.f: cannot store a"):
        TraverseWriter(tmp_path / "d", rig, name="x", provenance={"parameters": {"f": object()}})
    w = TraverseWriter(tmp_path / "e", rig, name="x")
    with pytest.raises(ShapeError, match="pixel: expected finite"):
        w.set_designation(0, "mast_left", [1.0, np.inf])
    with pytest.raises(ShapeError, match="position_world_m"):
        w.set_target([1.0, 2.0])


def test_depth_with_nan_survives(tmp_path: Path) -> None:
    d = np.full((HEIGHT, WIDTH), np.nan)
    d[10, 10] = 3.25
    with TraverseWriter(tmp_path / "t", small_rig(), name="d") as w:
        cap = w.add_capture(**_capture(depth_m=d))
    back = read_depth(tmp_path / "t" / str(cap.depth))
    assert back[10, 10] == np.float32(3.25)
    assert np.isnan(back).sum() == d.size - 1
