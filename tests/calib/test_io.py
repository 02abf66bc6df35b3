"""Tests of rovertrack.calib.io (read by content, write atomically)."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib import io as calib_io
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.cmod import format_cmod
from rovertrack.calib.formats.pds3 import format_pds3_label
from rovertrack.calib.io import detect_format, read_camera_model, write_camera_model
from rovertrack.errors import CalibrationError


def need(module: str) -> Any:
    return pytest.importorskip(f"rovertrack.calib.{module}", reason=f"{module} not there yet")


def cahv(frame: str | None = "ROVER_NAV_FRAME") -> CAHV:
    K = np.array([[800.0, 0.3, 511.5], [0.0, 805.0, 383.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]  # looking along +x
    T[:3, 3] = [0.9, 0.4, -1.9]
    return CAHV.from_intrinsics(K, T, width=1024, height=768, frame=frame)


def cahvor() -> Any:
    mod = need("cahvor")
    c = cahv()
    return mod.CAHVOR(c.c, c.a, c.h, c.v, c.a, [0.0, 0.02, -0.004], width=1024, height=768,
                      frame=c.frame)  # fmt: skip


def cahvore(model_type: int = 3) -> Any:
    mod = need("cahvore")
    c = cahv()
    lin = 0.4 if model_type == 3 else None
    return mod.CAHVORE(c.c, c.a, c.h, c.v, c.a, [0.0, 0.05, -0.02], [1e-4, 2e-4, -3e-4],
                       model_type=model_type, linearity=lin, width=1024, height=768,
                       frame=c.frame)  # fmt: skip


def same(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    assert (a.width, a.height, a.frame) == (b.width, b.height, b.frame)
    for name in "cahvre":
        if hasattr(a, name):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    if hasattr(a, "o"):
        assert a.o.tolist() == b.o.tolist()


# ------------------------------------------------------------------------ reading
def test_the_content_decides_not_the_extension(tmp_path: Path) -> None:
    cam = cahv()
    (tmp_path / "model.txt").write_text(format_cmod(cam))
    (tmp_path / "label.dat").write_text(format_pds3_label(cam))
    same(read_camera_model(tmp_path / "model.txt"), cam)
    same(read_camera_model(tmp_path / "label.dat"), cam)
    same(read_camera_model(str(tmp_path / "label.dat")), cam)  # str paths too


def test_detect_format_names_and_tie_breaks() -> None:
    assert detect_format(format_cmod(cahv()), "x.txt") == "cahv"
    assert detect_format(format_cmod(cahv()), "x.cahvor") == "cahvor"  # the extension breaks ties
    assert detect_format("Model = CAHVORE3,0.5 = general\nC = 0 0 0\n") == "cahvore"
    assert detect_format("PDS_VERSION_ID = PDS3\nEND\n") == "pds3"
    assert detect_format("LBLSIZE=10  NL=1") == "vicar"
    assert detect_format('{"camera_model_component_list": ""}') == "m2020_json"
    assert detect_format("hello") is None


def attached_label_product(group_text: str, *, pad: int = 0) -> bytes:
    label = (
        "ODL_VERSION_ID = ODL3\r\nRECORD_BYTES = 2048\r\n"
        + "/* padding */\r\n" * pad
        + group_text.replace("\n", "\r\n")
        + "END\r\n"
    )
    junk = bytes(range(256)) * 40 + b"\r\nEND\r\nGROUP = X\r\n" + b"\xff\xfe" * 100
    return label.encode("latin-1") + b" " * 300 + junk


@pytest.mark.parametrize("pad", [0, 6000])  # a label longer than the first read
def test_attached_pds3_label_of_a_binary_product(tmp_path: Path, pad: int) -> None:
    cam = cahv()
    text = format_pds3_label(cam)
    group = text[text.index("OBJECT") : text.index("END\r\n")].replace("\r\n", "\n")
    path = tmp_path / "NRB_TEST.IMG"
    path.write_bytes(attached_label_product(group, pad=pad))
    same(read_camera_model(path), cam)


def vicar_bytes(items: str, size: int) -> bytes:
    return ("LBLSIZE=" + str(size)).ljust(16).encode() + items.encode().ljust(size - 16, b"\0")


def cahv_property() -> str:
    c = cahv()

    def tup(v: Any) -> str:
        return "(" + ",".join(repr(float(x)) for x in v) + ")"

    return (
        "  PROPERTY='GEOMETRIC_CAMERA_MODEL'  MODEL_TYPE='CAHV'"
        f"  MODEL_COMPONENT_1={tup(c.c)}  MODEL_COMPONENT_2={tup(c.a)}"
        f"  MODEL_COMPONENT_3={tup(c.h)}  MODEL_COMPONENT_4={tup(c.v)}"
        "  REFERENCE_COORD_SYSTEM_NAME='ROVER_NAV_FRAME'"
    )


def test_vicar_label_then_image_data(tmp_path: Path) -> None:
    system = "FORMAT='BYTE'  EOL=0  RECSIZE=1024  NL=768  NS=1024  NB=1  NLB=0  N2=768  N3=1"
    data = vicar_bytes(system + cahv_property(), 2048) + b"\0\xff" * 5000
    (tmp_path / "x.VIC").write_bytes(data)
    same(read_camera_model(tmp_path / "x.VIC"), cahv())


def test_vicar_end_of_file_label_is_read_too(tmp_path: Path) -> None:
    system = "FORMAT='BYTE'  EOL=1  RECSIZE=16  NL=768  NS=1024  NB=1  NLB=2  N2=3  N3=1"
    main = vicar_bytes(system, 512)
    records = b"\x01" * 16 * (2 + 3)
    eol = vicar_bytes(cahv_property(), 1024)
    (tmp_path / "eol.VIC").write_bytes(main + records + eol + b"\0" * 10)
    same(read_camera_model(tmp_path / "eol.VIC"), cahv())


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        (b"", r"empty\.bin: empty file"),
        (b"  \n\n", r"empty\.bin: empty file"),
        (b"LBLSIZE=4096   NL=1", r"empty\.bin: truncated VICAR label: LBLSIZE = 4096"),
        (b"LBLSIZE=64  EOL=1  RECSIZE=8  NLB=0  N2=1  N3=1".ljust(64), r"no end-of-file label"),
        (bytes(range(256)) * 4, r"empty\.bin: not a camera-model file rovertrack knows \(known "
         r"formats: cahv \(.*\), cahvor .*ros_yaml"),
    ],
)  # fmt: skip
def test_unreadable_files(tmp_path: Path, data: bytes, pattern: str) -> None:
    path = tmp_path / "empty.bin"
    path.write_bytes(data)
    with pytest.raises(CalibrationError, match=pattern):
        read_camera_model(path)


def test_missing_file_and_folder(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"nope\.cahv: cannot read the file"):
        read_camera_model(tmp_path / "nope.cahv")
    with pytest.raises(CalibrationError, match=r"cannot read the file"):
        read_camera_model(tmp_path)


def test_unrecognised_content_is_explained_by_the_extension_parser(tmp_path: Path) -> None:
    path = tmp_path / "m.cahvor"
    path.write_text("Model = PSPH = something\n")
    with pytest.raises(CalibrationError) as info:
        read_camera_model(path)
    text = str(info.value)
    assert "not a camera-model file rovertrack knows" in text
    assert "read as CAHVOR text (JPL cmod / mrcal)" in text
    assert "line 1 (Model): unknown model type 'PSPH" in text


def test_parser_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.cahv"
    path.write_text(format_cmod(cahv()).replace("Dimensions = 1024 768", "Dimensions = 1024"))
    with pytest.raises(CalibrationError, match=rf"{path}: line \d+ \(Dimensions\): expected 2"):
        read_camera_model(path)


# ------------------------------------------------------------------------ writing
@pytest.mark.parametrize(
    ("make", "name"),
    [
        (cahv, "m.cahv"),
        (cahv, "m.cahvor"),
        (cahvor, "m.cahvor"),
        (cahvore, "m.cahvore"),
        (lambda: cahvore(1), "m.cahvore"),
        (cahv, "m.LBL"),
        (cahvor, "m.lbl"),
        (cahvore, "m.LBL"),
        (cahv, "m-metadata.json"),
        (cahvore, "m-metadata.json"),
    ],
)
def test_write_then_read_gives_the_same_model(tmp_path: Path, make: Any, name: str) -> None:
    model = make()
    path = write_camera_model(model, tmp_path / name)
    assert path == tmp_path / name
    same(read_camera_model(path), model)
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary file left


def test_yaml_formats_hold_pinholes_and_cahv(tmp_path: Path) -> None:
    pinhole = need("pinhole")
    need("formats.opencv_yaml")
    cam = pinhole.PinholeModel(500.0, 505.0, 320.0, 240.0, distortion=(-0.1, 0.01, 0, 0),
                               width=640, height=480, frame="mast")  # fmt: skip
    path = write_camera_model(cam, tmp_path / "cam.yaml", format="opencv_yaml")
    again = read_camera_model(path)
    assert again.kind == "PINHOLE"
    assert again.distortion_coefficients.tolist() == [-0.1, 0.01, 0.0, 0.0]  # type: ignore[attr-defined]
    linear = cahv()
    path = write_camera_model(linear, tmp_path / "lin.yml", format="opencv_yaml")
    as_pinhole = read_camera_model(path)
    pts = np.random.default_rng(0).uniform([3, -1, -3], [9, 1, 0], size=(40, 3))
    np.testing.assert_allclose(as_pinhole.project(pts), linear.project(pts), atol=1e-9)  # px


def test_ros_yaml_by_name(tmp_path: Path) -> None:
    pinhole = need("pinhole")
    need("formats.ros_yaml")
    cam = pinhole.PinholeModel(500.0, 505.0, 320.0, 240.0, width=640, height=480)
    path = write_camera_model(cam, tmp_path / "info.yaml", format="ros_yaml")
    assert detect_format(path.read_text(), path) == "ros_yaml"
    again = read_camera_model(path)
    assert (again.fx, again.cx) == (500.0, 320.0)  # type: ignore[attr-defined]


def test_distortion_free_pinhole_goes_to_the_jpl_formats_as_cahv(tmp_path: Path) -> None:
    pinhole = need("pinhole")
    cam = pinhole.PinholeModel(500.0, 505.0, 320.0, 240.0, width=640, height=480, frame="f")
    for name in ("p.cahv", "p.cahvor", "p.LBL", "p.json"):
        again = read_camera_model(write_camera_model(cam, tmp_path / name))
        assert again.kind == "CAHV" and again.frame == "f"
        pts = np.random.default_rng(1).uniform([-1, -1, 2], [1, 1, 8], size=(20, 3))
        np.testing.assert_allclose(again.project(pts), cam.project(pts), atol=1e-9)  # px


def refusals() -> list[tuple[Any, str, dict[str, Any], str]]:
    def distorted() -> Any:
        pinhole = need("pinhole")
        return pinhole.PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=(0.1, 0, 0, 0),
                                    width=640, height=480)  # fmt: skip

    return [
        (cahvor, "m.cahv", {}, r"m\.cahv: a \.cahv file holds only linear CAHV models; a "
         r"CAHVOR model has radial distortion \(O, R\): write a \.cahvor file"),
        (cahvore, "m.cahv", {}, r"a \.cahv file holds only linear CAHV.*write a \.cahvore"),
        (cahvore, "m.cahvor", {}, r"m\.cahvor: a \.cahvor file holds only CAHV and CAHVOR "
         r"models; a CAHVORE model has a pupil term \(E\) and a type: write a \.cahvore file"),
        (cahv, "m.cahvore", {}, r"a \.cahvore file holds only CAHVORE models; a CAHV model"),
        (distorted, "m.cahv", {}, r"m\.cahv: .*PinholeModel with distortion"),
        (distorted, "m.LBL", {}, r"m\.LBL: PDS3 label: .*distortion"),
        (cahvor, "m.yaml", {"format": "opencv_yaml"}, r"OpenCV FileStorage YAML holds only "
         r"PINHOLE, FISHEYE models; a CAHVOR model's distortion has no OpenCV equivalent"),
        (cahv, "m.yaml", {}, r"m\.yaml: the extension '\.yaml' is ambiguous \(format="
         r"'opencv_yaml' or 'ros_yaml'\)"),
        (cahv, "m.IMG", {}, r"m\.IMG: \.img products hold image data"),
        (cahv, "m.VIC", {}, r"\.vic products hold image data"),
        (cahv, "m.lbl", {"format": "vicar"}, r"VICAR label is not written by rovertrack"),
        (cahv, "m.txt", {}, r"m\.txt: the extension '\.txt' names no format"),
        (cahv, "m.cahv", {"format": "tiff"}, r"m\.cahv: unknown format 'tiff'"),
    ]  # fmt: skip


@pytest.mark.parametrize(("make", "name", "kwargs", "pattern"), refusals())
def test_write_refuses_what_the_format_cannot_hold(
    tmp_path: Path, make: Any, name: str, kwargs: dict[str, Any], pattern: str
) -> None:
    model = make()
    with pytest.raises(CalibrationError, match=pattern):
        write_camera_model(model, tmp_path / name, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_overwrite_keeps_the_mode_and_a_failed_write_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "m.cahv"
    write_camera_model(cahv(frame="old"), path)
    os.chmod(path, 0o640)
    write_camera_model(cahv(frame="new"), path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    assert read_camera_model(path).frame == "new"

    def broken_replace(src: str, dst: str) -> None:
        msg = "disk full"
        raise OSError(28, msg)

    monkeypatch.setattr(calib_io.os, "replace", broken_replace)
    with pytest.raises(CalibrationError, match=r"m\.cahv: cannot write the file \(disk full\)"):
        write_camera_model(cahv(frame="newer"), path)
    assert read_camera_model(path).frame == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["m.cahv"]


def test_write_into_a_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="cannot write the file"):
        write_camera_model(cahv(), tmp_path / "no" / "m.cahv")


def test_new_file_gets_the_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        path = write_camera_model(cahv(), tmp_path / "m.cahv")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
