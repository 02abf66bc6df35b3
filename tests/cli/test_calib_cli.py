"""Tests of ``rovertrack calib`` (show, convert, project, unproject)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.io import read_camera_model, write_camera_model
from rovertrack.calib.move import camera_pose
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.cli.main import cli
from rovertrack.fileio import read_csv_columns
from rovertrack.sim.rover import hazcam_model, navcam_model

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


@pytest.fixture
def navcam_file(tmp_path: Path) -> Path:
    path = tmp_path / "navcam.cahvor"
    write_camera_model(navcam_model(), path)
    return path


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_show_text_and_json(navcam_file: Path) -> None:
    code, out, _ = run("calib", "show", str(navcam_file))
    assert code == 0, out
    assert "CAHVOR" in out and "1024 x 1024" in out
    assert "field of view: 44.99" in out  # deg; 45 deg before distortion
    code, out, _ = run("calib", "show", "--json", str(navcam_file))
    info = json.loads(out)
    assert info["type"] == "CAHVOR"
    assert info["width"] == 1024 and info["height"] == 1024
    assert info["hfov_deg"] == pytest.approx(45.0, abs=0.5)
    assert info["parameters"]["R"] == pytest.approx([1.4e-5, 1.8e-3, -5.8e-3])


@pytest.mark.skipif(not REAL.exists(), reason="../shared/data/real is absent")
def test_show_real_product_names_its_frame() -> None:
    code, out, _ = run(
        "calib", "show", str(REAL / "msl" / "NRB_701383954RAS_F0933408NCAM00200M1.IMG")
    )
    assert code == 0, out
    assert "ROVER_NAV_FRAME" in out and "CAHVOR" in out


def test_project_and_unproject_csv(tmp_path: Path, navcam_file: Path) -> None:
    pts = tmp_path / "points.csv"
    pts.write_text("x,y,z\n0.5,0.2,5\n0,0,-3\n-1,0.3,12\n")
    out_csv = tmp_path / "uv.csv"
    code, out, _ = run(
        "calib", "project", str(navcam_file), "--points", str(pts), "--out", str(out_csv)
    )
    assert code == 0, out
    lines = out_csv.read_text().splitlines()
    assert lines[0] == "u,v"
    assert lines[2] == ","  # behind the camera: empty cells
    uv = read_csv_columns(out_csv, ["u", "v"])
    expected = navcam_model().project(np.array([[0.5, 0.2, 5], [0, 0, -3], [-1, 0.3, 12]]))
    np.testing.assert_array_equal(np.isnan(uv), np.isnan(expected))
    np.testing.assert_allclose(uv[[0, 2]], expected[[0, 2]], atol=1e-9)

    rays_csv = tmp_path / "rays.csv"
    px_csv = tmp_path / "px.csv"
    px_csv.write_text("u,v\n" + "\n".join(f"{u},{v}" for u, v in uv[[0, 2]]) + "\n")
    code, out, _ = run(
        "calib", "unproject", str(navcam_file), "--pixels", str(px_csv), "--out", str(rays_csv)
    )
    assert code == 0, out
    rays = read_csv_columns(rays_csv, ["ox", "oy", "oz", "dx", "dy", "dz"])
    pts_back = rays[:, :3] + np.array([[5.0], [12.0]]) / rays[:, 5:6] * rays[:, 3:]
    np.testing.assert_allclose(pts_back, [[0.5, 0.2, 5], [-1, 0.3, 12]], atol=1e-6)


def test_convert_cahvore_to_json_and_back(tmp_path: Path) -> None:
    src = tmp_path / "haz.cahvore"
    write_camera_model(hazcam_model(), src)
    dst = tmp_path / "haz-metadata.json"
    code, out, _ = run("calib", "convert", str(src), str(dst))
    assert code == 0, out
    a, b = read_camera_model(src), read_camera_model(dst)
    assert b.kind == "CAHVORE"
    px = np.array([[100.0, 200.0], [511.5, 511.5], [900.0, 50.0]])
    np.testing.assert_allclose(a.unproject(px)[1], b.unproject(px)[1], atol=1e-12)


def test_convert_refuses_a_format_that_cannot_hold_the_model(
    tmp_path: Path, navcam_file: Path
) -> None:
    code, _, err = run("calib", "convert", str(navcam_file), str(tmp_path / "out.cahv"))
    assert code == 2
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not (tmp_path / "out.cahv").exists()


def test_malformed_model_is_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.cahvor"
    bad.write_text("Model = CAHVOR = perspective, distortion\nDimensions = 1024 1024\nC = 0 0\n")
    code, _, err = run("calib", "show", str(bad))
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "bad.cahvor" in err


def test_bad_points_csv_names_the_line(tmp_path: Path, navcam_file: Path) -> None:
    pts = tmp_path / "points.csv"
    pts.write_text("x,y,z\n1,2,3\n1,two,3\n")
    code, _, err = run(
        "calib", "project", str(navcam_file), "--points", str(pts), "--out", str(tmp_path / "o.csv")
    )
    assert code == 2
    assert "points.csv: line 3: column y" in err
    assert not (tmp_path / "o.csv").exists()
    pts.write_text("a,b\n1,2\n")
    code, _, err = run(
        "calib", "project", str(navcam_file), "--points", str(pts), "--out", str(tmp_path / "o.csv")
    )
    assert code == 2
    assert "missing column(s) x,y,z" in err


def test_convert_ambiguous_extension_names_the_format_flag(
    tmp_path: Path, navcam_file: Path
) -> None:
    code, _, err = run("calib", "convert", str(navcam_file), str(tmp_path / "out.yaml"))
    assert code == 2
    assert "pass --format (opencv_yaml or ros_yaml)" in err and "format=" not in err
    code, _, err = run("calib", "convert", str(navcam_file), str(tmp_path / "out.txt"))
    assert code == 2 and "names no format; pass --format (cahv or " in err


def test_convert_without_fit_points_to_fit(tmp_path: Path, navcam_file: Path) -> None:
    out = tmp_path / "o.yaml"
    code, _, err = run("calib", "convert", str(navcam_file), str(out), "--format", "ros_yaml")
    assert code == 2
    assert "no OpenCV equivalent; --fit ros writes the best-fitting pinhole model" in err
    assert not out.exists()


@pytest.mark.parametrize(("fit", "reader_kind"), [("opencv", "opencv_yaml"), ("ros", "ros_yaml")])
def test_convert_fit_writes_a_pinhole_and_prints_its_residual(
    tmp_path: Path, navcam_file: Path, fit: str, reader_kind: str
) -> None:
    from rovertrack.calib.io import detect_format

    out = tmp_path / "fit.yaml"
    code, text, err = run("calib", "convert", str(navcam_file), str(out), "--fit", fit)
    assert code == 0, err
    m = re.search(r"residual ([0-9.]+) px rms, ([0-9.]+) px max over 4096 pixels", text)
    assert m is not None, text
    assert float(m.group(1)) < 0.01 and float(m.group(2)) < 0.02
    assert detect_format(out.read_text(), out) == reader_kind
    fitted, source = read_camera_model(out), navcam_model()
    assert fitted.kind == "PINHOLE" and fitted.image_size == source.image_size
    # The source is in its own frame (C = 0, A = z): the fit's pose is the identity, so the ROS
    # file, which holds no pose, gives the same camera. A ray of the source lands where it did.
    assert isinstance(fitted, PinholeModel)
    np.testing.assert_allclose(fitted.T_frame_from_cam, np.eye(4), atol=1e-5)
    px = np.array([[10.0, 20.0], [511.5, 511.5], [1000.0, 990.0]])
    _, d = source.unproject(px)
    np.testing.assert_allclose(fitted.project(d), px, atol=0.05)
    if fit == "ros":
        assert "camera_info holds no pose" in text and "q_wxyz" in text


def test_convert_fit_contradicting_format_is_a_usage_error(
    tmp_path: Path, navcam_file: Path
) -> None:
    code, _, err = run(
        "calib", "convert", str(navcam_file), str(tmp_path / "o.yaml"),
        "--fit", "opencv", "--format", "ros_yaml",
    )  # fmt: skip
    assert code == 2 and "contradicts --fit opencv" in err


def test_move_through_the_rig_and_back(tmp_path: Path) -> None:
    from rovertrack.datasets import TraverseWriter
    from rovertrack.sim.rover import default_rig

    rig = default_rig(mast_size=(64, 48), haz_size=(64, 48))
    trav = TraverseWriter(tmp_path / "rig", rig, name="rig", image_bits=8).close()
    own = trav / "cameras" / "mast_left.cahvor"
    in_rover = tmp_path / "ml_rover.cahvor"
    code, text, err = run(
        "calib", "move", str(own), "--rover", str(trav), "--from-frame", "mast_left",
        "--to-frame", "rover", "--joints", "pan=0.5,tilt=-0.3", "-o", str(in_rover),
    )  # fmt: skip
    assert code == 0, err
    assert "T_rover_from_mast_left:" in text and "wrote CAHVOR model in frame rover" in text
    moved = read_camera_model(in_rover)
    expected = rig.camera_in("mast_left", "rover", {"pan": 0.5, "tilt": -0.3})
    assert isinstance(moved, CAHVOR) and isinstance(expected, CAHVOR)
    np.testing.assert_allclose(moved.c, expected.c, atol=1e-12)
    np.testing.assert_allclose(moved.a, expected.a, atol=1e-12)
    # Into the camera's own frame: the model of the rig, and its pose printed.
    back = tmp_path / "own.cahvor"
    code, text, err = run(
        "calib", "move", str(in_rover), "--own-frame", "--to-frame", "mast_left", "-o", str(back)
    )
    assert code == 0, err
    assert "T_rover_from_mast_left (the camera's pose):" in text
    px = np.array([[0.0, 0.0], [31.5, 23.5]])
    np.testing.assert_allclose(
        read_camera_model(back).unproject(px)[1], rig.cameras["mast_left"].unproject(px)[1],
        atol=1e-12,
    )  # fmt: skip
    # A plain transform.
    shifted = tmp_path / "shifted.cahvor"
    code, _, err = run(
        "calib", "move", str(back), "--transform", "1 2 3 0 0 0", "--to-frame", "x", "-o",
        str(shifted),
    )  # fmt: skip
    assert code == 0, err
    np.testing.assert_allclose(
        camera_pose(read_camera_model(shifted))[:3, 3], [1, 2, 3], atol=1e-12
    )


def test_move_refusals(tmp_path: Path, navcam_file: Path) -> None:
    out = str(tmp_path / "o.cahvor")
    code, _, err = run("calib", "move", str(navcam_file), "-o", out)
    assert code == 2 and "give one of --rover, --transform, --own-frame (got none)" in err
    code, _, err = run(
        "calib", "move", str(navcam_file), "--own-frame", "--transform", "0 0 0 0 0 0", "-o", out
    )
    assert code == 2 and "(got --transform, --own-frame)" in err
    code, _, err = run("calib", "move", str(navcam_file), "--transform", "1 2", "-o", out)
    assert code == 2 and "--transform: expected 16 numbers" in err
    code, _, err = run(
        "calib", "move", str(navcam_file), "--joints", "pan=1", "--own-frame", "-o", out
    )
    assert code == 2 and "--from-frame and --joints need --rover" in err
    assert not Path(out).exists()
