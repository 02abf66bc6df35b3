"""import_pds3 and ``rovertrack import pds3``: traverses from PDS3 / VICAR products.

The synthetic products are made from a known rover (``default_rig``): at each stop a Navcam
stereo pair and a Hazcam pair, with the cameras' models in the rover frame for the mast angles,
the rover pose in the site frame and 12-bit images, written as labels the way MSL writes them.
The import must give back exactly those poses, angles, times, images and models.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from numpy.typing import NDArray

from rovertrack import datasets
from rovertrack.calib.base import CameraModel
from rovertrack.calib.io import read_camera_model
from rovertrack.cli.main import cli
from rovertrack.datasets.importers import (
    CameraView,
    camera_name,
    camera_pose,
    group_frames,
    import_pds3,
    nominal_rig,
    read_product,
    utc_ns,
)
from rovertrack.errors import DatasetError, RovertrackError
from rovertrack.geometry import R_from_rpy, invert, make_T, q_wxyz_from_R
from rovertrack.sim.rover import default_rig
from tests.datasets.test_pds3_image import INSIGHT, MSL, need_real, write_img

SIZE = (40, 30)  # (width, height) of the synthetic images
INSTRUMENTS = {
    "mast_left": "NAV_LEFT_A", "mast_right": "NAV_RIGHT_A",
    "hazcam_front_left": "FHAZ_LEFT_A", "hazcam_front_right": "FHAZ_RIGHT_A",
}  # fmt: skip
NAMES = {"mast_left": "navcam_left", "mast_right": "navcam_right"}
NAMES |= {"hazcam_front_left": "hazcam_front_left", "hazcam_front_right": "hazcam_front_right"}
T0 = dt.datetime(2022, 3, 24, 9, 42, 32, 180000, tzinfo=dt.UTC)


def seq(values: Any) -> str:
    return "(" + ",".join(repr(float(v)) for v in values) + ")"


def product_label(
    model: CameraModel,
    *,
    instrument: str,
    time_s: float,
    site: int,
    drive: int,
    T_site_from_rover: NDArray[np.float64],
    pan: float,
    tilt: float,
    head: NDArray[np.float64] | None,
    site_ref: int | None = None,
    model_frame: str = "ROVER_NAV_FRAME",
    azimuth_dir: str = "CLOCKWISE",
    site_link: tuple[int, NDArray[np.float64]] | None = None,
    extra: str = "",
    drop: tuple[str, ...] = (),
) -> str:
    """The label groups the importer reads (inserted before END by write_img)."""
    t = T0 + dt.timedelta(seconds=time_s)
    m: Any = model
    kind = model.kind.lower()  # cahvor or cahvore: the component letters
    index = f"({site},{drive},1,0,0,0,{drive * 10},0,0,0)"
    q = q_wxyz_from_R(T_site_from_rover[:3, :3])
    lines = [
        f'INSTRUMENT_ID = "{instrument}"',
        f"ROVER_MOTION_COUNTER = {index}",
        'ROVER_MOTION_COUNTER_NAME = ("SITE","DRIVE","POSE","ARM","CHIMRA",',
        '                             "DRILL","RSM","HGA","DRT","IC")',
        f'SEQUENCE_ID = "ncam{drive:05d}"',
        f'SPACECRAFT_CLOCK_START_COUNT = "{701383954 + time_s:.3f}"',
        f"START_TIME = {t.strftime('%Y-%m-%dT%H:%M:%S.%f')[:-3]}",
        "GROUP = GEOMETRIC_CAMERA_MODEL",
        f"  MODEL_TYPE = {model.kind}",
        *(f"  MODEL_COMPONENT_{i} = {seq(getattr(m, k))}" for i, k in enumerate(kind, 1)),
        *(
            [f"  MODEL_COMPONENT_8 = {m.model_type}", f"  MODEL_COMPONENT_9 = {m.linearity!r}"]
            if model.kind == "CAHVORE"
            else []
        ),
        f'  REFERENCE_COORD_SYSTEM_NAME = "{model_frame}"',
        f"  REFERENCE_COORD_SYSTEM_INDEX = {index}",
        "END_GROUP = GEOMETRIC_CAMERA_MODEL",
        "GROUP = ROVER_COORDINATE_SYSTEM",
        '  COORDINATE_SYSTEM_NAME = "ROVER_NAV_FRAME"',
        f"  COORDINATE_SYSTEM_INDEX = {index}",
        f"  ORIGIN_OFFSET_VECTOR = {seq(T_site_from_rover[:3, 3])}",
        f"  ORIGIN_ROTATION_QUATERNION = {seq(q)}",
        f"  POSITIVE_AZIMUTH_DIRECTION = {azimuth_dir}",
        "  POSITIVE_ELEVATION_DIRECTION = UP",
        '  REFERENCE_COORD_SYSTEM_NAME = "SITE_FRAME"',
        f"  REFERENCE_COORD_SYSTEM_INDEX = {site if site_ref is None else site_ref}",
        "END_GROUP = ROVER_COORDINATE_SYSTEM",
        "GROUP = RSM_ARTICULATION_STATE",
        '  ARTICULATION_DEVICE_ID = "RSM"',
        f"  ARTICULATION_DEVICE_ANGLE = ({pan!r} <rad>, {tilt!r} <rad>,",
        f"    {pan + 0.01!r} <rad>, {tilt - 0.01!r} <rad>)",
        '  ARTICULATION_DEVICE_ANGLE_NAME = ("AZIMUTH-MEASURED", "ELEVATION-MEASURED",',
        '    "AZIMUTH-REQUESTED", "ELEVATION-REQUESTED")',
        "END_GROUP = RSM_ARTICULATION_STATE",
    ]
    if head is not None:
        lines += [
            "GROUP = RSM_COORDINATE_SYSTEM",
            '  COORDINATE_SYSTEM_NAME = "RSM_HEAD_FRAME"',
            f"  ORIGIN_OFFSET_VECTOR = {seq(head)}",
            "  ORIGIN_ROTATION_QUATERNION = (1.0, 0.0, 0.0, 0.0)",
            '  REFERENCE_COORD_SYSTEM_NAME = "ROVER_NAV_FRAME"',
            "END_GROUP = RSM_COORDINATE_SYSTEM",
        ]
    if site_link is not None:
        link_ref, T_ref_from_site = site_link
        lines += [
            "GROUP = SITE_COORDINATE_SYSTEM",
            '  COORDINATE_SYSTEM_NAME = "SITE_FRAME"',
            f"  COORDINATE_SYSTEM_INDEX = {site}",
            f"  ORIGIN_OFFSET_VECTOR = {seq(T_ref_from_site[:3, 3])}",
            f"  ORIGIN_ROTATION_QUATERNION = {seq(q_wxyz_from_R(T_ref_from_site[:3, :3]))}",
            '  REFERENCE_COORD_SYSTEM_NAME = "SITE_FRAME"',
            f"  REFERENCE_COORD_SYSTEM_INDEX = {link_ref}",
            "END_GROUP = SITE_COORDINATE_SYSTEM",
        ]
    lines += [extra] if extra else []
    return "\r\n".join(x for x in lines if not any(x.lstrip().startswith(d) for d in drop))


class Scene:
    """A known rover at three stops; ``write()`` makes its products."""

    def __init__(self, tmp: Path, seed: int = 0) -> None:
        self.tmp = tmp
        self.rig = default_rig(mast_size=SIZE, haz_size=SIZE)
        rng = np.random.default_rng(seed)
        self.stops = []
        for k in range(3):
            R = R_from_rpy([rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(-np.pi, np.pi)])
            T = make_T(R, [10.0 + 2.0 * k, -5.0 + rng.normal(), rng.normal(0, 0.1)])
            pan, tilt = rng.uniform(-2.5, 2.5), rng.uniform(-0.8, 0.2)
            self.stops.append((T, pan, tilt))
        self.images = {
            (k, cam): rng.integers(0, 4096, (1, SIZE[1], SIZE[0])).astype(np.int16)
            for k in range(3)
            for cam in INSTRUMENTS
        }

    def joints(self, k: int) -> dict[str, float]:
        return {"pan": self.stops[k][1], "tilt": self.stops[k][2]}

    def model(self, k: int, cam: str) -> CameraModel:
        return self.rig.camera_in(cam, joints=self.joints(k))

    def head(self, k: int) -> NDArray[np.float64]:
        """A point of the true tilt axis (the mast head): 0.05 m off the pan axis."""
        return self.rig.graph.transform("rover", "tilt", joints=self.joints(k))[:3, 3]

    def write(self, **label_options: Any) -> list[Path]:
        paths = []
        for k, (T, pan, tilt) in enumerate(self.stops):
            for cam, instrument in INSTRUMENTS.items():
                mast = cam.startswith("mast")
                opts: dict[str, Any] = {"site": 93, "drive": 100 + 10 * k} | label_options
                extra = product_label(
                    self.model(k, cam), instrument=instrument,
                    time_s=10.0 * k + (0.0 if mast else 3.0), T_site_from_rover=T,
                    pan=pan, tilt=tilt, head=self.head(k), **opts,
                )  # fmt: skip
                path = self.tmp / f"{instrument}_{k}.IMG"
                write_img(
                    path, self.images[(k, cam)] | 0x3000, "MSB_INTEGER", 16,
                    mask="2#0000111111111111#", label_records=12, extra_label=extra,
                )  # fmt: skip
                paths.append(path)
        return paths


def project_diff(a: CameraModel, b: CameraModel, seed: int = 1) -> float:
    """Largest pixel difference of the two models on points 1..20 m along b's rays."""
    rng = np.random.default_rng(seed)
    o, d = b.unproject(rng.uniform(0, min(b.width, b.height) - 1, (200, 2)))
    P = o + d * rng.uniform(1.0, 20.0, (200, 1))
    return float(np.nanmax(np.abs(a.project(P) - b.project(P))))


# ------------------------------------------------------------------------ small parts
def test_camera_names_and_times() -> None:
    assert camera_name("NAV_RIGHT_B") == ("navcam_right", True)
    assert camera_name("NAVCAM_LEFT") == ("navcam_left", True)
    assert camera_name("RHAZ_LEFT_A") == ("hazcam_rear_left", False)
    assert camera_name("FRONT_HAZCAM_RIGHT") == ("hazcam_front_right", False)
    assert camera_name("Chem Cam/RMI") == ("chem_cam_rmi", None)
    expected = int(T0.timestamp()) * 10**9 + 180_000_000
    assert utc_ns("2022-03-24T09:42:32.180") == expected
    assert utc_ns("2022-083T09:42:32.18Z") == expected  # day of year
    assert utc_ns("2022-03-24T09:42:32") == expected - 180_000_000
    assert utc_ns("2022-02-30T00:00:00") is None and utc_ns("yesterday") is None


def test_stereo_pairs_stops_poses_angles_and_images(tmp_path: Path) -> None:
    scene = Scene(tmp_path)
    paths = scene.write()
    out = import_pds3(tmp_path / "trav", paths[::-1], name="demo")  # any order
    assert datasets.validate_traverse(out).problems == []
    with datasets.open_traverse(out) as trav:
        assert trav.name == "demo" and len(trav.captures) == 12
        assert trav.frames() == (0, 1, 2, 3, 4, 5)  # a Navcam pair, then a Hazcam pair, x3
        assert set(trav.image_bits.values()) == {12}
        assert trav.rig.stereo_pairs == {
            "navcam": ("navcam_left", "navcam_right"),
            "hazcam_front": ("hazcam_front_left", "hazcam_front_right"),
        }
        for cap in trav.captures:
            k = cap.frame // 2
            cam = next(c for c, n in NAMES.items() if n == cap.camera)
            T, pan, tilt = scene.stops[k]
            assert cap.stop == k and cap.stage == "approach"
            t_s = 10.0 * k + (0.0 if cam.startswith("mast") else 3.0)
            assert cap.time_ns == int(T0.timestamp()) * 10**9 + 180_000_000 + int(t_s * 1e9)
            np.testing.assert_allclose(cap.T_world_from_rover_est, T, atol=1e-12)
            assert (cap.pan_measured_rad, cap.tilt_measured_rad) == (pan, tilt)
            assert cap.pan_commanded_rad == pytest.approx(pan + 0.01, abs=1e-15)
            np.testing.assert_array_equal(
                trav.image(cap, normalize=False), scene.images[(k, cam)][0]
            )
            assert project_diff(trav.camera_model(cap), scene.model(k, cam)) < 1e-9  # px
            world = trav.camera_model(cap, "world")
            assert project_diff(world, scene.model(k, cam).transformed(T, frame="world")) < 1e-6


def test_nominal_rig_reproduces_first_views_and_rotates_like_the_mast(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=2)
    products = [read_product(p) for p in scene.write()]
    rig = nominal_rig([p.view() for p in products])
    assert set(rig.mast_cameras) == {"navcam_left", "navcam_right"}
    assert set(rig.body_cameras) == {"hazcam_front_left", "hazcam_front_right"}
    for p in products:
        cam = next(c for c, n in NAMES.items() if n == p.camera)
        k = int(p.path.stem[-1])
        got = rig.camera_in(
            p.camera, joints={"pan": p.pan_measured_rad, "tilt": p.tilt_measured_rad}
        )
        truth = scene.model(k, cam)
        if k == 0 or not cam.startswith("mast"):
            assert project_diff(got, truth) < 1e-6  # the view it was built from, or fixed
        T_got, T_true = camera_pose(got), camera_pose(truth)
        cos = (np.trace(T_got[:3, :3].T @ T_true[:3, :3]) - 1.0) / 2.0
        assert math.acos(min(1.0, cos)) < 1e-9  # rad: the joint axes and senses are right
        assert np.linalg.norm(T_got[:3, 3] - T_true[:3, 3]) < 0.11  # m: axes 5 cm apart


def test_counterclockwise_azimuth_flips_the_pan_axis(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=3)
    paths = []
    for k, (T, pan, tilt) in enumerate(scene.stops):
        path = tmp_path / f"ccw{k}.IMG"
        extra = product_label(
            scene.model(k, "mast_left"), instrument="NAV_LEFT_A", time_s=float(k),
            site=93, drive=k, T_site_from_rover=T, pan=-pan, tilt=tilt, head=None,
            azimuth_dir="COUNTERCLOCKWISE",
        )  # fmt: skip
        write_img(path, np.zeros((1, SIZE[1], SIZE[0])), "UNSIGNED_INTEGER", 8,
                  label_records=12, extra_label=extra)  # fmt: skip
        paths.append(path)
    products = [read_product(p) for p in paths]
    assert products[0].joint_signs == (-1.0, 1.0) and products[0].on_mast
    rig = nominal_rig([p.view() for p in products])
    for k, p in enumerate(products):
        got = rig.camera_in(
            "navcam_left", joints={"pan": p.pan_measured_rad, "tilt": p.tilt_measured_rad}
        )
        R_err = camera_pose(got)[:3, :3].T @ camera_pose(scene.model(k, "mast_left"))[:3, :3]
        assert np.allclose(R_err, np.eye(3), atol=1e-9)


def test_site_frames_are_converted_to_the_first_products_site(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=4)
    T_93_from_94 = make_T(R_from_rpy([0.0, 0.0, 0.3]), [40.0, -12.0, 1.5])
    paths = scene.write()
    # the last stop's products: the pose is given in SITE_FRAME 94, with 94's origin in 93
    T, pan, tilt = scene.stops[2]
    for cam, instrument in INSTRUMENTS.items():
        (tmp_path / f"{instrument}_2.IMG").unlink()
        for name, link in (("nolink", None), ("link", (93, T_93_from_94))):
            extra = product_label(
                scene.model(2, cam), instrument=instrument,
                time_s=20.0 + (0.0 if cam.startswith("mast") else 3.0), site=94, drive=0,
                T_site_from_rover=invert(T_93_from_94) @ T, pan=pan, tilt=tilt, head=None,
                site_link=link,
            )  # fmt: skip
            write_img(tmp_path / f"{name}_{instrument}.IMG", scene.images[(2, cam)],
                      "MSB_INTEGER", 16, label_records=14, extra_label=extra)  # fmt: skip
    early = [p for p in paths if p.exists()]
    linked = early + sorted(tmp_path.glob("link_*.IMG"))
    out = import_pds3(tmp_path / "trav", linked)
    with datasets.open_traverse(out) as trav:
        assert [c.stop for c in trav.captures] == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]
        for cap in trav.captures[8:]:
            np.testing.assert_allclose(cap.T_world_from_rover_est, T, atol=1e-9)
    with pytest.raises(DatasetError, match=r"nolink_.*SITE_FRAME 94.*SITE_FRAME 93"):
        import_pds3(tmp_path / "t2", early + sorted(tmp_path.glob("nolink_*.IMG")))


def test_model_frames_other_than_the_rover_frame(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=5)
    T, pan, tilt = scene.stops[0]
    truth = scene.model(0, "mast_left")
    T_mech_from_nav = make_T(np.eye(3), [0.1, 0.0, 1.0])
    mech_group = "\r\n".join([
        "GROUP = MECH_COORDINATE_SYSTEM",
        '  COORDINATE_SYSTEM_NAME = "ROVER_MECH_FRAME"',
        f"  ORIGIN_OFFSET_VECTOR = {seq(invert(T_mech_from_nav)[:3, 3])}",
        "  ORIGIN_ROTATION_QUATERNION = (1.0, 0.0, 0.0, 0.0)",
        '  REFERENCE_COORD_SYSTEM_NAME = "ROVER_NAV_FRAME"',
        "END_GROUP = MECH_COORDINATE_SYSTEM",
    ])  # fmt: skip
    cases = {
        "site": (truth.transformed(T, frame="SITE_FRAME"), "SITE_FRAME", ""),
        "mech": (truth.transformed(T_mech_from_nav, frame="M"), "ROVER_MECH_FRAME", mech_group),
        "arm": (truth, "ARM_FRAME", ""),
    }
    got = {}
    for name, (model, frame, extra_group) in cases.items():
        extra = product_label(
            model, instrument="NAV_LEFT_A", time_s=0.0, site=93, drive=1,
            T_site_from_rover=T, pan=pan, tilt=tilt, head=None, model_frame=frame,
            extra=extra_group,
        )  # fmt: skip
        path = write_img(tmp_path / f"{name}.IMG", np.zeros((1, SIZE[1], SIZE[0])),
                         "UNSIGNED_INTEGER", 8, label_records=12, extra_label=extra)  # fmt: skip
        if name == "arm":
            with pytest.raises(DatasetError, match=r"arm\.IMG.*'ARM_FRAME', not the rover frame"):
                read_product(path)
        else:
            got[name] = read_product(path).model_rover
    for model in got.values():
        assert model.frame == "rover" and project_diff(model, truth) < 1e-6


def test_bad_products_are_refused_with_the_file_and_key(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=6)
    T, pan, tilt = scene.stops[0]

    def product(name: str, **opts: Any) -> Path:
        extra = product_label(
            scene.model(0, "mast_left"), instrument="NAV_LEFT_A", time_s=0.0, site=93,
            drive=1, T_site_from_rover=T, pan=pan, tilt=tilt, head=None, **opts,
        )  # fmt: skip
        return write_img(tmp_path / f"{name}.IMG", np.zeros((1, SIZE[1], SIZE[0])),
                         "UNSIGNED_INTEGER", 8, label_records=12, extra_label=extra)  # fmt: skip

    for path, pattern in (
        (product("nopose", drop=("ORIGIN_",)), r"nopose\.IMG.*missing key ORIGIN_OFFSET_VECTOR"),
        (product("notime", drop=("START_TIME",)), r"notime\.IMG: START_TIME: missing.*'sclk'"),
        (product("noinst", drop=("INSTRUMENT_ID",)), r"noinst\.IMG: missing key INSTRUMENT_ID"),
    ):
        with pytest.raises(RovertrackError, match=pattern):
            read_product(path)
    level = product("level2")
    level.write_bytes(level.read_bytes().replace(b'"SITE_FRAME"', b'"LOCAL_LEVEL"'))
    with pytest.raises(DatasetError, match=r"level2\.IMG: ROVER_COORDINATE_SYSTEM.*not to a SITE"):
        read_product(level)
    other_drive = product("drive")
    text = other_drive.read_bytes().replace(
        b"REFERENCE_COORD_SYSTEM_INDEX = (93,1,", b"REFERENCE_COORD_SYSTEM_INDEX = (93,2,", 1
    )
    other_drive.write_bytes(text)
    with pytest.raises(DatasetError, match=r"drive\.IMG: REFERENCE_COORD_SYSTEM_INDEX"):
        read_product(other_drive)
    sclk = read_product(product("sclk", drop=("START_TIME",)), time_source="sclk")
    assert sclk.time_ns == 701383954 * 10**9
    ok = product("ok")
    with pytest.raises(DatasetError, match=r"given twice"):
        import_pds3(tmp_path / "dup", [ok, ok])
    with pytest.raises(DatasetError, match=r"no products"):
        import_pds3(tmp_path / "none", [])


def test_rover_file_and_designation(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=7)
    paths = scene.write()
    first = import_pds3(tmp_path / "a", paths, designation=(0, "navcam_left", 20.0, 15.0))
    with datasets.open_traverse(first) as trav:
        des = trav.designation
        assert des is not None and (des.frame, des.camera) == (0, "navcam_left")
        assert des.pixel.tolist() == [20.0, 15.0]
    again = import_pds3(tmp_path / "b", paths, rover=first / "traverse.yaml", stage="panorama")
    with datasets.open_traverse(again) as trav:
        assert {c.stage for c in trav.captures} == {"panorama"}
        assert trav.manifest["provenance"]["parameters"]["rig"] == "traverse.yaml"
    rows_a = (first / "captures.csv").read_text().splitlines()
    rows_b = (again / "captures.csv").read_text().splitlines()
    assert [r.replace("panorama", "approach") for r in rows_b] == rows_a
    rig_small = default_rig(mast_size=SIZE, haz_size=SIZE)  # cameras named mast_left, ...
    with pytest.raises(DatasetError, match=r"rig \(given\): no camera \['navcam_left'"):
        import_pds3(tmp_path / "c", paths, rover=rig_small)


def test_import_is_byte_identical_whatever_the_order(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=8)
    paths = scene.write()
    rng = np.random.default_rng(9)
    a = import_pds3(tmp_path / "a", paths, name="t")
    b = import_pds3(tmp_path / "b", [paths[i] for i in rng.permutation(len(paths))], name="t")
    for name in ("traverse.yaml", "captures.csv", "images/navcam_left/000002.png"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_group_frames_splits_by_tolerance_sequence_and_drive(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=10)
    products = [read_product(p) for p in scene.write()]
    assert [len(f) for f in group_frames(products)] == [2] * 6
    assert [len(f) for f in group_frames(products, pair_tolerance_s=0.0)] == [2] * 6
    # 5 s: each stop's Hazcam pair (3 s after its Navcams) joins the Navcam frame...
    assert [len(f) for f in group_frames(products, pair_tolerance_s=5.0)] == [4, 4, 4]
    # ... unless its sequence or its drive differ
    other = [
        dataclasses.replace(p, sequence_id="other") if p.camera.startswith("haz") else p
        for p in products
    ]
    assert [len(f) for f in group_frames(other, pair_tolerance_s=5.0)] == [2] * 6
    moved = [
        dataclasses.replace(p, drive=-1) if p.camera.startswith("haz") else p for p in products
    ]
    assert [len(f) for f in group_frames(moved, pair_tolerance_s=5.0)] == [2] * 6
    # a camera never appears twice in a frame, even within the tolerance
    same = [dataclasses.replace(p, drive=0, sequence_id="s") for p in products]
    assert [len(f) for f in group_frames(same, pair_tolerance_s=100.0)] == [4, 4, 4]


def test_cli(tmp_path: Path) -> None:
    scene = Scene(tmp_path, seed=11)
    paths = [str(p) for p in scene.write()]
    runner = CliRunner()
    result = runner.invoke(cli, ["import", "pds3", str(tmp_path / "t"), *paths, "--name", "x"])
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and (tmp_path / "t" / "traverse.yaml").is_file()
    result = runner.invoke(cli, ["import", "pds3", str(tmp_path / "t"), *paths])
    assert result.exit_code == 2
    assert "error:" in result.stderr and "overwrite" in result.stderr
    result = runner.invoke(cli, ["import", "pds3", str(tmp_path / "t"), *paths, "--overwrite",
                                 "--designate", "0", "navcam_right", "3", "4"])  # fmt: skip
    assert result.exit_code == 0, result.output
    bad = tmp_path / "bad.IMG"
    bad.write_bytes(b"PDS_VERSION_ID = PDS3\r\nEND\r\n")
    result = runner.invoke(cli, ["import", "pds3", str(tmp_path / "u"), str(bad)])
    assert result.exit_code == 2 and "bad.IMG" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------ real products
@need_real
@pytest.mark.real_data
def test_msl_navcam_product(tmp_path: Path) -> None:
    out = import_pds3(tmp_path / "msl", [MSL])
    assert datasets.validate_traverse(out).problems == []
    label_model = read_camera_model(MSL)
    with datasets.open_traverse(out) as trav:
        (cap,) = trav.captures
        assert cap.camera == "navcam_right" and trav.image_bits["navcam_right"] == 12
        img = trav.image(cap, normalize=False)
        assert img.shape == (1024, 1024) and img.dtype == np.uint16
        assert int(img.min()) >= 0 and int(img.max()) <= 4095
        assert 50.0 < float(img.mean()) < 1000.0 and float(img.std()) > 20.0
        assert project_diff(trav.camera_model(cap), label_model) < 1e-9  # px
        nominal = trav.rig.camera_in("navcam_right", joints=trav.joints(cap))
        assert project_diff(nominal, label_model) < 1e-6
        np.testing.assert_allclose(cap.T_world_from_rover_est[:3, 3], [151.271, -156.017, 22.3253])
        # the rover's z axis, in the site frame, is the label's gravity vector in the rover frame
        R = cap.T_world_from_rover_est[:3, :3]
        np.testing.assert_allclose(R[2], [-0.198479, -0.0556517, 0.978524], atol=2e-5)
        assert (cap.pan_measured_rad, cap.tilt_measured_rad) == (2.91281, 0.715421)
        assert cap.time_ns == utc_ns("2022-03-24T09:42:32.180")
        prov = trav.manifest["provenance"]["parameters"]
        assert prov["world"]["site"] == 93 and prov["rover_frame"] == "ROVER_NAV_FRAME"


@need_real
@pytest.mark.real_data
def test_insight_vicar_product(tmp_path: Path) -> None:
    product = read_product(INSIGHT)
    assert (product.camera, product.rover_frame, product.on_mast) == ("idc", "LANDER_FRAME", False)
    out = import_pds3(tmp_path / "insight", [INSIGHT])
    assert datasets.validate_traverse(out).problems == []
    with datasets.open_traverse(out) as trav:
        (cap,) = trav.captures
        img = trav.image(cap, normalize=False)
        assert img.shape == (1024, 1024) and img.dtype == np.uint8 and 40 < img.mean() < 200
        assert project_diff(trav.camera_model(cap), read_camera_model(INSIGHT)) < 1e-9
    with pytest.raises(DatasetError, match=r"rover frame ROVER_NAV_FRAME, but .* LANDER_FRAME"):
        import_pds3(tmp_path / "mixed", [INSIGHT, MSL])


def test_camera_view_defaults() -> None:
    view = CameraView("x", default_rig().cameras["mast_left"], on_mast=True)
    assert not view.has_angles and view.joint_signs == (1.0, 1.0)
    rig = nominal_rig([view])  # a mast camera without angles is fixed to the body
    assert rig.body_cameras == ("x",)
    with pytest.raises(DatasetError, match="no camera views"):
        nominal_rig([])
