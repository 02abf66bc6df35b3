"""Tests of ``rovertrack calib`` (show, convert, project, unproject)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.calib.io import read_camera_model, write_camera_model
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
