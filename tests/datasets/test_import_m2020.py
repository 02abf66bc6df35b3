"""import_m2020 and ``rovertrack import m2020``: traverses from Mars 2020 raw products.

The synthetic products are a Navcam-like stereo pair (CAHVOR, 0.424 m baseline, 1.9 m above
the ground, looking 30 deg down) delivered as a half-scale subframe whose principal point lies
outside the image, as the flight Navcams deliver them; the images show a textured ground plane
rendered through the delivered models, so a designation has an exact answer. The files are
written the way the raw-image site writes them: ``X.png`` and ``X-metadata.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack import datasets
from rovertrack.calib.base import CameraModel
from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.formats.m2020_json import format_m2020_json, parse_m2020_json
from rovertrack.cli.main import cli
from rovertrack.datasets.importers.m2020 import import_m2020, read_poses
from rovertrack.datasets.importers.m2020_product import m2020_camera, read_m2020_product
from rovertrack.errors import CalibrationError, DatasetError, RovertrackError
from rovertrack.geometry import R_from_rpy, make_T, q_wxyz_from_R
from tests.calib.test_stereo_subframe import _texture, delivered

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real" / "m2020"
need_real = pytest.mark.skipif(not REAL.exists(), reason=f"real products not present at {REAL}")
NLF = "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01"
NRF = "NRF_0731_0731848568_991ECM_N0361610NCAM12731_04_195J01"
FULL = (640, 480)
SUBFRAME = (320, 0, 320, 480)  # 0-based x0, y0, w, h on the sensor; delivered at half scale
BASELINE_M = 0.424
STEM = "N{c}F_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01"


# ------------------------------------------------------------------------ synthetic products
def navcam(side: str) -> CameraModel:
    """A full-sensor Navcam-like model in ROVER_NAV_FRAME (x forward, y right, z down)."""
    pitch = math.radians(30.0)
    z = np.array([math.cos(pitch), 0.0, math.sin(pitch)])  # forward and down
    x = np.array([0.0, 1.0, 0.0])  # image right = rover right
    y = np.cross(z, x)
    c = np.array([0.9, 0.2 + (BASELINE_M if side == "R" else 0.0), -1.9])
    f, cx, cy = 420.0, (FULL[0] - 1) / 2.0, (FULL[1] - 1) / 2.0
    o = z + 0.004 * x
    return CAHVOR(c, z, f * x + cx * z, f * y + cy * z, o / np.linalg.norm(o),
                  [0.0, -0.06, 0.01], width=FULL[0], height=FULL[1],
                  frame="ROVER_NAV_FRAME")  # fmt: skip


def ground_truth(model: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Where the pixels' rays meet the ground z = 0 (rover frame), (N, 3)."""
    o, d = model.unproject(pixels)
    t = -o[:, 2] / d[:, 2]
    return np.asarray(o + t[:, None] * d)


def render(model: CameraModel) -> np.ndarray:
    P = ground_truth(model, model.pixel_grid())
    img = _texture(P[:, 0], P[:, 1]).reshape(model.height, model.width)
    return np.asarray(np.rint(20 + 215 * img), dtype=np.uint8)


def metadata(model: CameraModel, side: str, **over: Any) -> dict[str, Any]:
    """The raw-image site's keys (no frame name: NASA's JSON names none)."""
    doc = json.loads(format_m2020_json(model))
    doc.pop("reference_coord_system_name")
    x0, y0, w, h = SUBFRAME
    doc.update({
        "sol": 670, "imageid": STEM.format(c=side)[:-2],
        "instrument": "NAVCAM_LEFT" if side == "L" else "NAVCAM_RIGHT",
        "date_taken_utc": "2023-01-08T03:53:04.187", "sclk": 726421425.133,
        "subframe_rect": [x0 + 1.0, y0 + 1.0, float(w), float(h)], "scale_factor": 2,
        "mast_az": 1.19218, "mast_el": -33.9935, "site": 32, "drive": 604,
        "xyz": "(12.8213,60.1509,0.32331)", "camera_vector": [1.0, 0.0, 0.0],
    })  # fmt: skip
    doc.update(over)
    return doc


def write_pair(folder: Path, **over: Any) -> tuple[list[Path], dict[str, CameraModel]]:
    folder.mkdir(parents=True, exist_ok=True)
    paths, models = [], {}
    for side in ("L", "R"):
        model = delivered(navcam(side), SUBFRAME, 2)
        stem = STEM.format(c=side)
        cv2.imwrite(str(folder / f"{stem}.png"), render(model))
        doc = metadata(model, side, **over)
        (folder / f"{stem}-metadata.json").write_text(json.dumps(doc, indent=2))
        paths.append(folder / f"{stem}.png")
        models[side] = model
    return paths, models


def project_diff(a: CameraModel, b: CameraModel) -> float:
    rng = np.random.default_rng(1)
    o, d = b.unproject(rng.uniform(0, 1, (200, 2)) * [b.width - 1, b.height - 1])
    P = o + d * rng.uniform(1.0, 20.0, (200, 1))
    return float(np.nanmax(np.abs(a.project(P) - b.project(P))))


# ------------------------------------------------------------------------ tests
def test_camera_names() -> None:
    assert m2020_camera("NAVCAM_RIGHT") == ("navcam_right", True)
    assert m2020_camera("MCZ_LEFT") == ("mastcamz_left", True)
    assert m2020_camera("REAR_HAZCAM_RIGHT") == ("hazcam_rear_right", False)


def test_stereo_pair_imports_validates_and_designates(tmp_path: Path) -> None:
    from rovertrack.pointing.designation import designate

    paths, models = write_pair(tmp_path / "p")
    result = import_m2020(tmp_path / "t", paths[::-1], designation=(0, "navcam_left", 80.0, 150.0))
    assert datasets.validate_traverse(result.path).problems == []
    assert any("attitude" in a and "site 32 drive 604" in a for a in result.assumptions)
    with datasets.open_traverse(result.path) as trav:
        assert len(trav.captures) == 2 and trav.frames() == (0,)
        assert trav.rig.stereo_pairs == {"navcam": ("navcam_left", "navcam_right")}
        assert trav.manifest["provenance"]["parameters"]["assumed"] == list(result.assumptions)
        assert "assumed rover attitude" in trav.manifest["description"]
        cl, cr = trav.capture(0, "navcam_left"), trav.capture(0, "navcam_right")
        np.testing.assert_allclose(cl.T_world_from_rover_est[:3, 3], [12.8213, 60.1509, 0.32331])
        np.testing.assert_array_equal(cl.T_world_from_rover_est[:3, :3], np.eye(3))
        assert cl.pan_measured_rad == pytest.approx(math.radians(1.19218), abs=1e-15)
        assert cl.time_ns == 1673149984187000000 and trav.image_bits["navcam_left"] == 8
        for cap, side in ((cl, "L"), (cr, "R")):
            model = trav.camera_model(cap, "rover")
            assert model.image_size == (160, 240)
            assert project_diff(model, models[side].transformed(np.eye(4), frame="rover")) < 1e-9
            np.testing.assert_array_equal(trav.image(cap, normalize=False), render(models[side]))
        # designation with the partner: the ground point under the pixel, through the tile's
        # off-image principal point (A.H = -0.5 px)
        pixel = np.array([80.0, 150.0])
        res = designate(trav.image(cl), trav.image(cr), trav.camera_model(cl, "rover"),
                        trav.camera_model(cr, "rover"), pixel)  # fmt: skip
        assert res.status == "ok", res.reason
        truth = ground_truth(models["L"], pixel[None])[0]
        assert float(np.linalg.norm(res.point_rover - truth)) < 0.02  # m, at 3.6 m range
    cli_run = CliRunner().invoke(cli, ["designate", str(result.path), "--frame", "0",
                                       "--pixel", "80", "150"])  # fmt: skip
    assert cli_run.exit_code == 0, cli_run.output
    assert json.loads(cli_run.stdout)["status"] == "ok"


def test_poses_file_gives_the_attitude(tmp_path: Path) -> None:
    paths, _ = write_pair(tmp_path / "p")
    R = R_from_rpy([0.02, -0.03, 0.7])
    q = [float(x) for x in q_wxyz_from_R(R)]
    poses = tmp_path / "poses.csv"
    poses.write_text(
        "# rover poses in SITE_FRAME 32\nsite,drive,x_m,y_m,z_m,qw,qx,qy,qz\n"
        f"32,604,1.5,-2.0,0.25,{q[0]!r},{q[1]!r},{q[2]!r},{q[3]!r}\n"
    )
    result = import_m2020(tmp_path / "t", paths, poses=poses)
    assert not any("attitude" in a for a in result.assumptions)
    with datasets.open_traverse(result.path) as trav:
        T = trav.captures[0].T_world_from_rover_est
        np.testing.assert_allclose(T, make_T(R, [1.5, -2.0, 0.25]), atol=1e-12)
        assert trav.manifest["provenance"]["parameters"]["world"]["of"] == "poses.csv"
    poses.write_text(f"site,drive,x_m,y_m,z_m,qw,qx,qy,qz\n32,604,,,,{q[0]},{q[1]},{q[2]},{q[3]}\n")
    result = import_m2020(tmp_path / "t", paths, poses=poses, overwrite=True)
    assert any("xyz" in a for a in result.assumptions)
    with datasets.open_traverse(result.path) as trav:
        T = trav.captures[0].T_world_from_rover_est
        np.testing.assert_allclose(T[:3, 3], [12.8213, 60.1509, 0.32331])
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("site,drive,x_m\n", r"poses\.csv: line 1: missing columns \['y_m'"),
        ("site,drive,x_m,y_m,z_m,qw,qx,qy,qz\n32,604,1,2,3,1,0,0,x\n", r"line 2: expected numbers"),
        (
            "site,drive,x_m,y_m,z_m,qw,qx,qy,qz\n32,604,1,2,3,2,0,0,0\n",
            r"line 2: .*unit quaternion",
        ),
        ("site,drive,x_m,y_m,z_m,qw,qx,qy,qz\nA,604,1,2,3,1,0,0,0\n", r"line 2: site, drive"),
        ("# only\n", r"empty poses file"),
    ],
)
def test_bad_poses_files(tmp_path: Path, text: str, pattern: str) -> None:
    path = tmp_path / "poses.csv"
    path.write_text(text)
    with pytest.raises(DatasetError, match=pattern):
        read_poses(path)


def test_bad_products_are_refused_and_nothing_is_written(tmp_path: Path) -> None:
    paths, _ = write_pair(tmp_path / "p")
    left_json = tmp_path / "p" / f"{STEM.format(c='L')}-metadata.json"
    good = left_json.read_text()
    cases = [
        ({"instrument": None}, r"-metadata\.json: missing key 'instrument'"),
        ({"date_taken_utc": "yesterday"}, r"-metadata\.json: date_taken_utc: .*'sclk'"),
        ({"dimension": "(100,240)"}, r"\.png: the image is 160x240 px, but .* says 100x240"),
        ({"site": "x"}, r"-metadata\.json: site: expected a non-negative integer"),
        ({"xyz": "(1,2)"}, r"-metadata\.json: xyz: expected 3 numbers"),
    ]
    for change, pattern in cases:
        left_json.write_text(json.dumps(json.loads(good) | change))
        with pytest.raises(RovertrackError, match=pattern):
            import_m2020(tmp_path / "t", paths)
        assert not (tmp_path / "t").exists()
    doc = json.loads(good)
    doc.pop("camera_model_component_list")
    left_json.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match=r"-metadata\.json: missing key 'camera_model_comp"):
        import_m2020(tmp_path / "t", paths)
    left_json.write_text(good)
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in (paths[0], left_json):
        (copy / f.name).write_bytes(f.read_bytes())
    with pytest.raises(DatasetError, match=r"same camera \(navcam_left\) and time .*given twice"):
        import_m2020(tmp_path / "t", [paths[0], copy / paths[0].name])
    lone = tmp_path / "lone.png"
    cv2.imwrite(str(lone), np.zeros((4, 4), np.uint8))
    with pytest.raises(DatasetError, match=r"lone\.png: no metadata next to it"):
        import_m2020(tmp_path / "t", [lone])
    with pytest.raises(DatasetError, match=r"designation: no capture of camera navcam_left at fr"):
        import_m2020(tmp_path / "t", paths, designation=(3, "navcam_left", 1.0, 1.0))
    poses = tmp_path / "poses.csv"
    poses.write_text("site,drive,x_m,y_m,z_m,qw,qx,qy,qz\n32,605,0,0,0,1,0,0,0\n")
    with pytest.raises(DatasetError, match=r"site 32 drive 604: not in the poses file"):
        import_m2020(tmp_path / "t", paths, poses=poses)
    other, _ = write_pair(tmp_path / "q", site=33, date_taken_utc="2023-01-09T03:53:04.187")
    with pytest.raises(DatasetError, match=r"products from sites \[32, 33\].*--poses"):
        import_m2020(tmp_path / "t", [*paths, *other])
    assert not (tmp_path / "t").exists()


def test_img_products_are_read_like_pngs(tmp_path: Path) -> None:
    from tests.datasets.test_pds3_image import write_img

    paths, _ = write_pair(tmp_path / "p")
    rng = np.random.default_rng(3)
    data = rng.integers(0, 4096, (1, 240, 160)).astype(np.uint16)
    img = write_img(paths[0].with_suffix(".IMG"), data, "MSB_UNSIGNED_INTEGER", 16,
                    label_records=4)  # fmt: skip
    paths[0].unlink()  # the left product is X.IMG + X-metadata.json
    result = import_m2020(tmp_path / "t", [img.with_name(img.stem + "-metadata.json"), paths[1]])
    with datasets.open_traverse(result.path) as trav:
        cl = trav.capture(0, "navcam_left")
        np.testing.assert_array_equal(trav.image(cl, normalize=False), data[0])
        assert trav.image_bits == {"navcam_left": 16, "navcam_right": 8}


def test_a_product_named_by_several_files_counts_once(tmp_path: Path) -> None:
    paths, _ = write_pair(tmp_path / "p")
    meta = [p.with_name(p.stem + "-metadata.json") for p in paths]
    result = import_m2020(tmp_path / "t", [*paths, *meta])
    with datasets.open_traverse(result.path) as trav:
        assert len(trav.captures) == 2


def test_cli(tmp_path: Path) -> None:
    paths = [str(p) for p in write_pair(tmp_path / "p")[0]]
    runner = CliRunner()
    res = runner.invoke(cli, ["import", "m2020", str(tmp_path / "t"), *paths])
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and "assumed: rover attitude" in res.output
    res = runner.invoke(cli, ["import", "m2020", str(tmp_path / "t"), *paths])
    assert res.exit_code == 2 and "overwrite" in res.stderr
    res = runner.invoke(cli, ["import", "m2020", str(tmp_path / "t"), *paths, "--overwrite",
                              "--designate", "0", "navcam_right", "30", "40"])  # fmt: skip
    assert res.exit_code == 0, res.output
    bad = tmp_path / "bad-metadata.json"
    bad.write_text("{")
    cv2.imwrite(str(tmp_path / "bad.png"), np.zeros((4, 4), np.uint8))
    res = runner.invoke(cli, ["import", "m2020", str(tmp_path / "u"), str(bad)])
    assert res.exit_code == 2 and "bad-metadata.json" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "m2020" in runner.invoke(cli, ["import", "--help"]).output


# ------------------------------------------------------------------------ PDS4 label
def pds4_label(model: CameraModel, *, T_site_from_rover: np.ndarray, site: int, drive: int,
               az: float, el: float) -> str:  # fmt: skip
    """A Mars 2020 Navcam PDS4 label's parts the importer reads (structure of the flight
    labels: geom:Camera_Model_Parameters, geom:Motion_Counter, the RSM's
    geom:Articulation_Device_Parameters, geom:Coordinate_Space_Definition, img:Subframe)."""
    m: Any = model

    def vec(tag: str, v: Any, names: tuple[str, ...]) -> str:
        inner = "".join(f"<geom:{n}>{float(x)!r}</geom:{n}>" for n, x in zip(names, v, strict=True))
        return f"<geom:{tag}>{inner}</geom:{tag}>"

    pos, unit, pix = ("x_position", "y_position", "z_position"), ("x_unit", "y_unit", "z_unit"), (
        "x_pixel", "y_pixel", "z_pixel")  # fmt: skip
    q = [float(x) for x in q_wxyz_from_R(T_site_from_rover[:3, :3])]
    t = T_site_from_rover[:3, 3]
    x0, y0, w, h = SUBFRAME
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<Product_Observational xmlns="http://pds.nasa.gov/pds4/pds/v1"
    xmlns:geom="http://pds.nasa.gov/pds4/geom/v1" xmlns:img="http://pds.nasa.gov/pds4/img/v1"
    xmlns:img_surface="http://pds.nasa.gov/pds4/img_surface/v1"
    xmlns:msn="http://pds.nasa.gov/pds4/msn/v1"
    xmlns:msn_surface="http://pds.nasa.gov/pds4/msn_surface/v1">
  <Identification_Area>
    <logical_identifier>urn:nasa:pds:mars2020_navcam_ops_raw:data:nlf_test</logical_identifier>
    <version_id>1.0</version_id>
    <title>Mars 2020 Navcam test product</title>
    <information_model_version>1.15.0.0</information_model_version>
    <product_class>Product_Observational</product_class>
  </Identification_Area>
  <Observation_Area>
    <Time_Coordinates>
      <start_date_time>2023-01-08T03:53:05.250Z</start_date_time>
      <stop_date_time>2023-01-08T03:53:05.300Z</stop_date_time>
    </Time_Coordinates>
    <Discipline_Area>
      <geom:Geometry>
        <geom:Geometry_Lander>
          <geom:Articulation_Device_Parameters>
            <geom:device_id>RSM</geom:device_id>
            <geom:device_name>REMOTE SENSING MAST</geom:device_name>
            <geom:Device_Angle>
              <geom:Device_Angle_Index><geom:index_id>AZIMUTH-MEASURED</geom:index_id>
                <geom:index_value_angle unit="rad">{az!r}</geom:index_value_angle>
              </geom:Device_Angle_Index>
              <geom:Device_Angle_Index><geom:index_id>ELEVATION-MEASURED</geom:index_id>
                <geom:index_value_angle unit="rad">{el!r}</geom:index_value_angle>
              </geom:Device_Angle_Index>
            </geom:Device_Angle>
          </geom:Articulation_Device_Parameters>
          <geom:Camera_Model_Parameters>
            <geom:model_type>CAHVOR</geom:model_type>
            <geom:CAHVOR_Model>
              {vec("Vector_Center", m.c, pos)}
              {vec("Vector_Optical", m.o, unit)}
              {vec("Radial_Terms", m.r, ("c0", "c1", "c2"))}
              {vec("Vector_Axis", m.a, unit)}
              {vec("Vector_Horizontal", m.h, pix)}
              {vec("Vector_Vertical", m.v, pix)}
            </geom:CAHVOR_Model>
            <geom:Coordinate_Space_Reference>
              <geom:Coordinate_Space_Indexed>
                <geom:coordinate_space_frame_type>ROVER_NAV_FRAME</geom:coordinate_space_frame_type>
                <geom:Coordinate_Space_Index><geom:index_id>SITE</geom:index_id>
                  <geom:index_value_number>{site}</geom:index_value_number></geom:Coordinate_Space_Index>
                <geom:Coordinate_Space_Index><geom:index_id>DRIVE</geom:index_id>
                  <geom:index_value_number>{drive}</geom:index_value_number></geom:Coordinate_Space_Index>
              </geom:Coordinate_Space_Indexed>
            </geom:Coordinate_Space_Reference>
          </geom:Camera_Model_Parameters>
          <geom:Coordinate_Space_Definition>
            <local_identifier>ROVER_NAV_FRAME_{site}_{drive}</local_identifier>
            <geom:positive_azimuth_direction>Clockwise</geom:positive_azimuth_direction>
            <geom:positive_elevation_direction>Up</geom:positive_elevation_direction>
            <geom:Coordinate_Space_Present>
              <geom:Coordinate_Space_Indexed>
                <geom:coordinate_space_frame_type>ROVER_NAV_FRAME</geom:coordinate_space_frame_type>
                <geom:Coordinate_Space_Index><geom:index_id>SITE</geom:index_id>
                  <geom:index_value_number>{site}</geom:index_value_number></geom:Coordinate_Space_Index>
                <geom:Coordinate_Space_Index><geom:index_id>DRIVE</geom:index_id>
                  <geom:index_value_number>{drive}</geom:index_value_number></geom:Coordinate_Space_Index>
                <geom:solution_id>TELEMETRY</geom:solution_id>
              </geom:Coordinate_Space_Indexed>
            </geom:Coordinate_Space_Present>
            {vec("Vector_Origin_Offset", t, pos)}
            <geom:Quaternion_Plus_Direction>
              <geom:qcos>{q[0]!r}</geom:qcos><geom:qsin1>{q[1]!r}</geom:qsin1>
              <geom:qsin2>{q[2]!r}</geom:qsin2><geom:qsin3>{q[3]!r}</geom:qsin3>
              <geom:rotation_direction>Forward</geom:rotation_direction>
            </geom:Quaternion_Plus_Direction>
            <geom:Coordinate_Space_Reference>
              <Local_Internal_Reference>
                <local_identifier_reference>SITE_FRAME_{site}</local_identifier_reference>
                <local_reference_type>to_reference_coordinate_space</local_reference_type>
              </Local_Internal_Reference>
            </geom:Coordinate_Space_Reference>
          </geom:Coordinate_Space_Definition>
          <geom:Motion_Counter>
            <geom:name>ROVER_MOTION_COUNTER</geom:name>
            <geom:Motion_Counter_Index><geom:index_id>SITE</geom:index_id>
              <geom:index_value_number>{site}</geom:index_value_number></geom:Motion_Counter_Index>
            <geom:Motion_Counter_Index><geom:index_id>DRIVE</geom:index_id>
              <geom:index_value_number>{drive}</geom:index_value_number></geom:Motion_Counter_Index>
          </geom:Motion_Counter>
        </geom:Geometry_Lander>
      </geom:Geometry>
      <img:Imaging>
        <Local_Internal_Reference>
          <local_identifier_reference>image</local_identifier_reference>
          <local_reference_type>imaging_parameters_to_image_object</local_reference_type>
        </Local_Internal_Reference>
        <img:Downsampling>
          <img:processing_algorithm>MEAN</img:processing_algorithm>
          <img:Pixel_Averaging_Dimensions>
            <img:height_pixels unit="pixel">2</img:height_pixels>
            <img:width_pixels unit="pixel">2</img:width_pixels>
          </img:Pixel_Averaging_Dimensions>
        </img:Downsampling>
        <img:Sampling><img:sample_bits>8</img:sample_bits></img:Sampling>
        <img:Subframe>
          <img:first_line>{y0 + 1}</img:first_line>
          <img:first_sample>{x0 + 1}</img:first_sample>
          <img:lines>{h}</img:lines>
          <img:samples>{w}</img:samples>
        </img:Subframe>
      </img:Imaging>
      <img_surface:Surface_Imaging>
        <img_surface:Instrument_Information>
          <img_surface:ops_instrument_key>NAVCAM_LEFT</img_surface:ops_instrument_key>
        </img_surface:Instrument_Information>
      </img_surface:Surface_Imaging>
      <msn:Mission_Information>
        <msn:spacecraft_clock_start>726421425.133</msn:spacecraft_clock_start>
      </msn:Mission_Information>
      <msn_surface:Surface_Mission_Information>
        <msn_surface:Command_Execution>
          <msn_surface:sequence_id>ncam08111</msn_surface:sequence_id>
        </msn_surface:Command_Execution>
      </msn_surface:Surface_Mission_Information>
    </Discipline_Area>
  </Observation_Area>
  <File_Area_Observational>
    <File><file_name>image.IMG</file_name></File>
    <Array_2D_Image>
      <local_identifier>image</local_identifier>
      <offset unit="byte">0</offset>
      <axes>2</axes>
      <axis_index_order>Last Index Fastest</axis_index_order>
      <Element_Array><data_type>UnsignedByte</data_type></Element_Array>
      <Axis_Array><axis_name>Line</axis_name><elements>{model.height}</elements>
        <sequence_number>1</sequence_number></Axis_Array>
      <Axis_Array><axis_name>Sample</axis_name><elements>{model.width}</elements>
        <sequence_number>2</sequence_number></Axis_Array>
    </Array_2D_Image>
  </File_Area_Observational>
</Product_Observational>
"""


def test_pds4_label_gives_model_pose_counter_and_subframe(tmp_path: Path) -> None:
    paths, models = write_pair(tmp_path / "p")
    left = paths[0]
    left.with_name(left.stem + "-metadata.json").unlink()  # the label alone
    T = make_T(R_from_rpy([0.03, -0.02, 2.1]), [94.6281, -118.938, -7.51133])
    label = left.with_suffix(".xml")
    label.write_text(pds4_label(models["L"], T_site_from_rover=T, site=32, drive=604,
                                az=0.25, el=-0.5))  # fmt: skip
    p = read_m2020_product(label)
    assert (p.camera, p.site, p.drive, p.sequence_id) == ("navcam_left", 32, 604, "ncam08111")
    assert p.image_path == left and p.metadata_path is None and p.scale_factor == 2
    assert p.subframe_rect == (321.0, 1.0, 320.0, 480.0) and p.bits == 8
    assert (p.pan_measured_rad, p.tilt_measured_rad) == (0.25, -0.5)
    assert p.time_ns == 1673149985250000000
    assert p.T_site_from_rover is not None
    np.testing.assert_allclose(p.T_site_from_rover, T, atol=1e-12)
    assert project_diff(p.model_rover, models["L"].transformed(np.eye(4), frame="rover")) < 1e-9
    assert p.model_rover.frame == "rover"
    assert read_m2020_product(label, time_source="sclk").time_ns == 726421425133000000
    # imported on its own: the pose is the label's, nothing assumed but the product's site
    result = import_m2020(tmp_path / "t", [label])
    assert not any("attitude" in a for a in result.assumptions)
    with datasets.open_traverse(result.path) as trav:
        np.testing.assert_allclose(trav.captures[0].T_world_from_rover_est, T, atol=1e-12)
    bad = label.read_text().replace(
        "<geom:coordinate_space_frame_type>ROVER_NAV_FRAME<",
        "<geom:coordinate_space_frame_type>RSM_HEAD_FRAME<",
        1,
    )
    label.write_text(bad)
    with pytest.raises(DatasetError, match=r"\.xml: geom:Camera_Model_Parameters: the model is in"):
        read_m2020_product(label)
    label.write_text("<Product_Observational><broken")
    with pytest.raises(DatasetError, match=r"\.xml: not a readable PDS4 label"):
        read_m2020_product(label)


# ------------------------------------------------------------------------ real products
@need_real
@pytest.mark.real_data
@pytest.mark.parametrize("stem", [NLF, NRF])
def test_real_products_import_and_validate(tmp_path: Path, stem: str) -> None:
    png = REAL / f"{stem}.png"
    result = import_m2020(tmp_path / "t", [png])
    assert datasets.validate_traverse(result.path).problems == []
    doc = json.loads((REAL / f"{stem}-metadata.json").read_text())
    with datasets.open_traverse(result.path) as trav:
        (cap,) = trav.captures
        assert cap.camera == ("navcam_left" if stem == NLF else "navcam_right")
        img = trav.image(cap, normalize=False)
        assert img.shape == (968, 1288) and img.dtype == np.uint8 and 20 < img.mean() < 230
        truth = parse_m2020_json((REAL / f"{stem}-metadata.json").read_text(), source="x")
        assert project_diff(trav.camera_model(cap, "rover"), truth) < 1e-9
        assert cap.pan_measured_rad == pytest.approx(math.radians(doc["mast_az"]), abs=1e-15)
        assert cap.tilt_measured_rad == pytest.approx(math.radians(doc["mast_el"]), abs=1e-15)
        xyz = [float(x) for x in doc["xyz"].strip("()").split(",")]
        np.testing.assert_allclose(cap.T_world_from_rover_est[:3, 3], xyz)
        world = trav.manifest["provenance"]["parameters"]["world"]
        assert world == {"frame": "SITE_FRAME", "site": doc["site"]}
        # the nominal rig reproduces the product's model at its mast angles
        nominal = trav.rig.camera_in(cap.camera, joints=trav.joints(cap))
        assert project_diff(nominal, truth.transformed(np.eye(4), frame="rover")) < 1e-6


@need_real
@pytest.mark.real_data
def test_real_products_of_two_sites_need_a_poses_file(tmp_path: Path) -> None:
    pngs = [REAL / f"{NLF}.png", REAL / f"{NRF}.png"]
    with pytest.raises(DatasetError, match=r"sites \[32, 36\]"):
        import_m2020(tmp_path / "t", pngs)
    poses = tmp_path / "poses.csv"
    poses.write_text(
        "site,drive,x_m,y_m,z_m,qw,qx,qy,qz\n32,604,0,0,0,1,0,0,0\n"
        "36,1610,-120.5,-230.25,-3.5,0.7071067811865476,0,0,0.7071067811865476\n"
    )
    result = import_m2020(tmp_path / "t", pngs, poses=poses)
    assert datasets.validate_traverse(result.path).problems == []
    with datasets.open_traverse(result.path) as trav:
        assert trav.frames() == (0, 1) and [c.stop for c in trav.captures] == [0, 1]
        np.testing.assert_allclose(trav.captures[1].T_world_from_rover_est[:3, 3],
                                   [-120.5, -230.25, -3.5])  # fmt: skip
