"""Tests of rovertrack.datasets.images: every format reads back exactly, writes are reproducible."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from rovertrack.datasets.images import (
    read_depth,
    read_image,
    write_depth,
    write_image,
)
from rovertrack.errors import DatasetError, ShapeError


@pytest.mark.parametrize("fmt", ["png", "tiff", "pgm"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_round_trip_is_exact(tmp_path: Path, fmt: str, dtype: type) -> None:
    rng = np.random.default_rng(0)
    top = 255 if dtype is np.uint8 else 4095  # 12-bit data in a 16-bit file
    img: np.ndarray = rng.integers(0, top + 1, (48, 64)).astype(dtype)
    ext = {"png": ".png", "tiff": ".tif", "pgm": ".pgm"}[fmt]
    path = write_image(tmp_path / f"a{ext}", img)
    back = read_image(path)
    assert back.dtype == dtype
    assert back.shape == (48, 64)
    np.testing.assert_array_equal(back, img)


@pytest.mark.parametrize("ext", [".png", ".tif", ".pgm"])
def test_same_image_same_bytes(tmp_path: Path, ext: str) -> None:
    img = np.random.default_rng(1).integers(0, 4096, (48, 64)).astype(np.uint16)
    a = write_image(tmp_path / f"a{ext}", img).read_bytes()
    b = write_image(tmp_path / f"b{ext}", img.copy()).read_bytes()
    assert a == b
    other = img.copy()
    other[0, 0] ^= 1
    assert write_image(tmp_path / f"c{ext}", other).read_bytes() != a


def test_colour_becomes_grey_with_bt601_weights(tmp_path: Path) -> None:
    bgr = np.zeros((4, 6, 3), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 200, 100, 50  # B, G, R
    path = tmp_path / "c.png"
    path.write_bytes(cv2.imencode(".png", bgr)[1].tobytes())
    grey = read_image(path)
    assert grey.shape == (4, 6)
    expected = 0.299 * 50 + 0.587 * 100 + 0.114 * 200
    assert np.all(np.abs(grey.astype(float) - expected) <= 0.5)
    bgra = np.dstack([bgr, np.full((4, 6), 7, np.uint8)])
    path.write_bytes(cv2.imencode(".png", bgra)[1].tobytes())
    assert np.array_equal(read_image(path), grey)  # alpha dropped


def test_colour_16_bit_stays_16_bit(tmp_path: Path) -> None:
    bgr = np.full((4, 6, 3), 40000, np.uint16)
    path = tmp_path / "c.tif"
    path.write_bytes(cv2.imencode(".tif", bgr)[1].tobytes())
    grey = read_image(path)
    assert grey.dtype == np.uint16
    assert np.all(np.abs(grey.astype(int) - 40000) <= 1)


def test_depth_round_trip_keeps_nan(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    depth = (rng.random((48, 64)) * 20).astype(np.float32)
    depth[3, :7] = np.nan
    path = write_depth(tmp_path / "d.tif", depth)
    back = read_depth(path)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, depth)  # NaN positions equal, values exact
    assert write_depth(tmp_path / "e.tif", depth).read_bytes() == path.read_bytes()


def test_depth_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"d\.png: range maps are float32 TIFF"):
        write_depth(tmp_path / "d.png", np.zeros((2, 2)))
    with pytest.raises(ShapeError, match="depth_m"):
        write_depth(tmp_path / "d.tif", np.zeros((2, 2), np.uint16))
    write_image(tmp_path / "i.tif", np.zeros((2, 2), np.uint16))
    with pytest.raises(DatasetError, match=r"i\.tif: expected a single-channel float32"):
        read_depth(tmp_path / "i.tif")
    with pytest.raises(DatasetError, match=r"x\.tif: no such file"):
        read_depth(tmp_path / "x.tif")


@pytest.mark.parametrize("ext", [".png", ".tif", ".pgm"])
def test_damaged_files_name_the_file(tmp_path: Path, ext: str) -> None:
    img = np.random.default_rng(3).integers(0, 4096, (48, 64)).astype(np.uint16)
    path = write_image(tmp_path / f"a{ext}", img)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=rf"a\{ext}: cannot be decoded"):
        read_image(path)
    path.write_bytes(b"")
    with pytest.raises(DatasetError, match=rf"a\{ext}: empty file"):
        read_image(path)
    path.write_bytes(b"not an image at all" * 10)
    with pytest.raises(DatasetError, match=rf"a\{ext}: cannot be decoded"):
        read_image(path)


def test_missing_unknown_and_bad_input(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"nothing\.png: no such file"):
        read_image(tmp_path / "nothing.png")
    with pytest.raises(DatasetError, match="not a regular file"):
        read_image(tmp_path)
    (tmp_path / "a.jpg").write_bytes(b"x")
    with pytest.raises(DatasetError, match=r"unknown image extension '\.jpg'"):
        read_image(tmp_path / "a.jpg")
    with pytest.raises(ShapeError, match="2-D uint8 or uint16"):
        write_image(tmp_path / "a.png", np.zeros((4, 4), np.float32))
    with pytest.raises(ShapeError, match="2-D uint8 or uint16"):
        write_image(tmp_path / "a.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(DatasetError, match="cannot write images as"):
        write_image(tmp_path / "a.bmp", np.zeros((4, 4), np.uint8))


def _dng(path: Path, cfa: np.ndarray) -> None:
    """A minimal linear-CFA DNG (RGGB, white level 4095) that LibRaw reads."""
    tifffile = pytest.importorskip("tifffile")
    extratags = [
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (50708, "s", 0, "rovertrack test", True),  # UniqueCameraModel
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, (0, 1, 1, 2), True),  # CFAPattern: R G / G B
        (50717, "H", 1, 4095, True),  # WhiteLevel
        (50714, "H", 1, 0, True),  # BlackLevel
        (50721, "2i", 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
        (50728, "2I", 3, (1, 1, 1, 1, 1, 1), True),  # AsShotNeutral
        (50778, "H", 1, 21, True),  # CalibrationIlluminant1 = D65
    ]
    tifffile.imwrite(path, cfa, photometric=32803, subfiletype=0, extratags=extratags)


def test_raw_is_linear_16_bit_grey(tmp_path: Path) -> None:
    pytest.importorskip("rawpy")
    flat = np.full((48, 64), 1000, np.uint16)
    _dng(tmp_path / "a.dng", flat)
    _dng(tmp_path / "b.dng", flat * 2)
    a, b = read_image(tmp_path / "a.dng"), read_image(tmp_path / "b.dng")
    assert a.shape == (48, 64)
    assert a.dtype == np.uint16
    core = (slice(4, -4), slice(4, -4))  # away from demosaicking borders
    ratio = b[core].astype(float) / a[core].astype(float)
    assert abs(float(np.median(ratio)) - 2.0) < 0.02  # linear: twice the light, twice the value
    assert float(np.std(a[core])) < 0.02 * float(np.mean(a[core]))  # a flat field stays flat


def test_raw_damaged_names_the_file(tmp_path: Path) -> None:
    pytest.importorskip("rawpy")
    (tmp_path / "bad.nef").write_bytes(b"\x00" * 100)
    with pytest.raises(DatasetError, match=r"bad\.nef: cannot be decoded as a camera RAW"):
        read_image(tmp_path / "bad.nef")


def test_pds3_img_goes_to_the_pds3_reader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if importlib.util.find_spec("rovertrack.datasets.pds3_image") is None:
        pytest.skip("rovertrack.datasets.pds3_image is not there")
    module = importlib.import_module("rovertrack.datasets.pds3_image")
    seen: list[Path] = []

    def fake(path: Path) -> np.ndarray:
        seen.append(Path(path))
        return np.arange(12, dtype=np.int16).reshape(3, 4)

    monkeypatch.setattr(module, "read_pds3_image", fake)
    (tmp_path / "X.IMG").write_bytes(b"PDS_VERSION_ID = PDS3\r\nEND\r\n")
    out = read_image(tmp_path / "X.IMG")
    assert seen == [tmp_path / "X.IMG"]
    np.testing.assert_array_equal(out, np.arange(12).reshape(3, 4))


def test_pictures_for_people_are_written_atomically_and_bad_names_refused(tmp_path: Path) -> None:
    from rovertrack.datasets.images import write_picture

    bgr = np.zeros((8, 10, 3), np.uint8)
    bgr[2:5, 3:7] = (0, 128, 255)
    assert write_picture(tmp_path / "a.png", bgr) == tmp_path / "a.png"
    back = cv2.imread(str(tmp_path / "a.png"))
    assert back is not None and np.array_equal(back, bgr)
    write_picture(tmp_path / "b.jpg", bgr[..., 0])
    grey = cv2.imread(str(tmp_path / "b.jpg"))
    assert grey is not None and grey.shape[:2] == (8, 10)
    with pytest.raises(DatasetError, match=r"c\.gif: expected a \.png or \.jpg"):
        write_picture(tmp_path / "c.gif", bgr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.jpg"]  # no temporaries
