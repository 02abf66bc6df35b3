"""Tests of rovertrack.calib.formats.cmod (.cahv / .cahvor / .cahvore text files)."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.cmod import format_cmod, looks_like_cmod, parse_cmod
from rovertrack.errors import CalibrationError
from tests.support.mrcal_reference import cahvor_text, mrcal_available, mrcal_project

needs_mrcal = pytest.mark.skipif(not mrcal_available(), reason="system python3-mrcal missing")

# O is normalised by the CAHVOR / CAHVORE constructors, so it reads back within an ulp.

JPL_CAHVOR = """# CAHVOR model from a calibration run

Model = CAHVOR = perspective, distortion

Dimensions = 1024 1024

C =      0.953083      0.737269     -1.839890
A =      0.618020     -0.158336      0.770042
H =    622.069000   1100.350000    388.444000
V =   -588.816000    157.005000   1176.660000
O =      0.615108     -0.158211      0.772395
R =      0.000014      0.001831     -0.005755

S =
{s18}
Hs    =   1226.123456
Hc    =    511.500000
Vs    =   1225.654321
Vc    =    511.500000
Theta =     -1.570796 (-90.000000 deg)

S internal =
{s5}
"""


def zeros_block(n: int) -> str:
    return "\n".join(" " + " ".join(["0.0000000e+00"] * n) for _ in range(n))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def random_cahv(rng: np.random.Generator, frame: str | None = "ROVER_NAV_FRAME") -> CAHV:
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.normal(size=3)
    f = rng.uniform(300, 2000)
    K = np.array([[f * rng.uniform(0.98, 1.02), rng.uniform(-1, 1), rng.uniform(300, 700)],
                  [0.0, f, rng.uniform(200, 500)], [0.0, 0.0, 1.0]])  # fmt: skip
    return CAHV.from_intrinsics(K, T, width=1024, height=768, frame=frame)


def tilted(rng: np.random.Generator, a: np.ndarray, deg: float) -> np.ndarray:
    o = a + np.tan(np.radians(deg)) * np.cross(a, rng.normal(size=3))
    return o / np.linalg.norm(o)


def random_jpl(rng: np.random.Generator, kind: str, model_type: int = 3) -> Any:
    cam = random_cahv(rng)
    o = tilted(rng, cam.a, 2.0)
    r = np.array([rng.uniform(-1e-4, 1e-4), rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02)])
    args = (cam.c, cam.a, cam.h, cam.v)
    size: dict[str, Any] = {"width": cam.width, "height": cam.height, "frame": cam.frame}
    if kind == "CAHV":
        return cam
    if kind == "CAHVOR":
        cahvor = pytest.importorskip("rovertrack.calib.cahvor", reason="CAHVOR not there yet")
        return cahvor.CAHVOR(*args, o, r, **size)
    cahvore = pytest.importorskip("rovertrack.calib.cahvore", reason="CAHVORE not there yet")
    e = rng.uniform(-1e-3, 1e-3, size=3)
    lin = {1: 1.0, 2: 0.0, 3: float(rng.uniform(0.1, 0.9))}[model_type]
    return cahvore.CAHVORE(
        *args, o, r, e, model_type=model_type, linearity=lin, **size
    )  # fmt: skip


def assert_same_model(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    assert (a.width, a.height, a.frame) == (b.width, b.height, b.frame)
    for name in "cahvre":
        if hasattr(a, name):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    if hasattr(a, "o"):
        assert a.o.tolist() == b.o.tolist()
    for name in ("model_type", "linearity"):
        assert getattr(a, name, None) == getattr(b, name, None)


# ------------------------------------------------------------------------ reading
def test_parse_cahv_gives_the_file_vectors() -> None:
    text = (
        "# a comment\nModel = CAHV = perspective, linear\nDimensions = 640 480\n"
        "C = 0.1 -0.2 1.5\nA = 0 0 1\nH = 500 0 319.5\nV = 0 500 239.5  # trailing comment\n"
    )
    cam = parse_cmod(text, source="m.cahv")
    assert isinstance(cam, CAHV)
    assert cam.image_size == (640, 480)
    assert cam.frame is None
    assert cam.c.tolist() == [0.1, -0.2, 1.5]
    assert cam.h.tolist() == [500.0, 0.0, 319.5]
    assert cam.v.tolist() == [0.0, 500.0, 239.5]


def test_parse_jpl_cahvor_with_covariance_and_derived_lines() -> None:
    pytest.importorskip("rovertrack.calib.cahvor", reason="CAHVOR not there yet")
    text = JPL_CAHVOR.format(s18=zeros_block(18), s5=zeros_block(5))
    cam = parse_cmod(text, source="nav.cahvor")
    assert cam.kind == "CAHVOR"
    assert cam.image_size == (1024, 1024)
    assert cam.c.tolist() == [0.953083, 0.737269, -1.83989]  # type: ignore[attr-defined]
    assert cam.h.tolist() == [622.069, 1100.35, 388.444]  # type: ignore[attr-defined]
    assert cam.r.tolist() == [0.000014, 0.001831, -0.005755]  # type: ignore[attr-defined]
    o = np.array([0.615108, -0.158211, 0.772395])
    assert cam.o.tolist() == o.tolist()  # type: ignore[attr-defined]


def test_file_without_model_line_is_known_by_its_vectors() -> None:
    base = "Dimensions = 100 80\nC = 0 0 0\nA = 0 0 1\nH = 90 0 49.5\nV = 0 90 39.5\n"
    assert parse_cmod(base, source="x.cahv").kind == "CAHV"
    pytest.importorskip("rovertrack.calib.cahvor", reason="CAHVOR not there yet")
    cam = parse_cmod(base + "O = 0 0 1\nR = 0 0.01 0\n", source="x.cahvor")
    assert cam.kind == "CAHVOR"


@pytest.mark.parametrize(
    ("line", "model_type", "linearity"),
    [
        ("CAHVORE1 = perspective, distortion, pupil", 1, 1.0),
        ("CAHVORE2 = fish-eye", 2, 0.0),
        ("CAHVORE3,0.25 = general", 3, 0.25),
        ("CAHVORE3,1e-05 = general", 3, 1e-05),
        ("CAHVORE2,0 = fish-eye", 2, 0.0),
    ],
)
def test_parse_cahvore_model_types(line: str, model_type: int, linearity: float) -> None:
    pytest.importorskip("rovertrack.calib.cahvore", reason="CAHVORE not there yet")
    text = (
        f"Model = {line}\nDimensions = 100 80\nC = 0 0 0\nA = 0 0 1\nH = 90 0 49.5\n"
        "V = 0 90 39.5\nO = 0 0 1\nR = 0 0.01 0\nE = 0.001 0 0\n"
    )
    cam = parse_cmod(text, source="h.cahvore")
    assert cam.kind == "CAHVORE"
    assert cam.model_type == model_type  # type: ignore[attr-defined]
    assert cam.linearity == linearity  # type: ignore[attr-defined]
    assert cam.e.tolist() == [0.001, 0.0, 0.0]  # type: ignore[attr-defined]


def test_mrcal_opencv_magic_key_gives_a_distorted_pinhole() -> None:
    pytest.importorskip("rovertrack.calib.pinhole", reason="PinholeModel not there yet")
    text = (
        "Model = CAHV = perspective, linear\nDimensions = 640 480\nC = 1 2 3\n"
        "A = 0 0 1\nH = 500 0 320\nV = 0 510 240\n"
        "LENSMODEL_OPENCV5 = -0.1 0.01 0.001 -0.002 0.0005\n"
        "VALID_INTRINSICS_REGION = 0 0 639 0 639 479\n"
    )
    cam = parse_cmod(text, source="cv.cahvor")
    assert cam.kind == "PINHOLE"
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (500.0, 510.0, 320.0, 240.0)  # type: ignore[attr-defined]
    assert cam.distortion_coefficients.tolist() == [-0.1, 0.01, 0.001, -0.002, 0.0005]  # type: ignore[attr-defined]
    np.testing.assert_array_equal(cam.T_frame_from_cam[:3, 3], [1.0, 2.0, 3.0])  # type: ignore[attr-defined]


def test_reads_what_the_independent_mrcal_harness_writes() -> None:
    rng = np.random.default_rng(3)
    cam = random_cahv(rng)
    text = cahvor_text(cam.c, cam.a, cam.h, cam.v, width=cam.width, height=cam.height)
    again = parse_cmod(text, source="harness.cahvor")
    assert_same_model(CAHV(cam.c, cam.a, cam.h, cam.v, width=1024, height=768), again)


# ------------------------------------------------------------------- round trips
@pytest.mark.parametrize(
    ("kind", "model_type"),
    [("CAHV", 0), ("CAHVOR", 0), ("CAHVORE", 1), ("CAHVORE", 2), ("CAHVORE", 3)],
)
def test_write_read_round_trip_is_exact(kind: str, model_type: int) -> None:
    rng = np.random.default_rng(10 + model_type)
    for i in range(10):
        model = random_jpl(rng, kind, model_type)
        if i % 2:
            model = model.transformed(np.eye(4), frame=None)
        again = parse_cmod(format_cmod(model), source="rt.cahvor")
        assert_same_model(model, again)


def test_written_layout_follows_cmod() -> None:
    rng = np.random.default_rng(4)
    model = random_jpl(rng, "CAHVOR")
    text = format_cmod(model, comment="nav = left")
    lines = text.splitlines()
    assert lines[0] == "# nav - left"  # '=' would confuse cmod's scanners
    keys = [m.group(1) for m in re.finditer(r"(?m)^(\w+(?: internal)?)\s*=", text)]
    order = ["Model", "Dimensions", "C", "A", "H", "V", "O", "R", "S"]
    assert keys[:9] == order
    assert keys[9:] == ["Hs", "Hc", "Vs", "Vc", "Theta", "S internal", "Frame"]
    for key in ("Hs", "Hc", "Vs", "Vc"):
        assert re.search(rf"(?m)^{key}    = ", text)  # cmod scans for "Hs    ="
    s_rows = lines[lines.index("S =") + 1 : lines.index("S =") + 19]
    assert all(len(r.split()) == 18 for r in s_rows)
    hs = float(re.search(r"(?m)^Hs    = (\S+)", text).group(1))  # type: ignore[union-attr]
    assert hs == pytest.approx(model.hs, abs=1e-9)


def test_theta_is_minus_ninety_degrees_for_an_unskewed_camera() -> None:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    cam = CAHV.from_intrinsics(K, np.eye(4), width=640, height=480)
    m = re.search(r"(?m)^Theta = (\S+) \((\S+) deg\)", format_cmod(cam))
    assert m is not None
    assert float(m.group(1)) == pytest.approx(-math.pi / 2, abs=1e-12)
    assert float(m.group(2)) == pytest.approx(-90.0, abs=1e-9)


def test_distortion_free_pinhole_is_written_as_cahv() -> None:
    pinhole = pytest.importorskip("rovertrack.calib.pinhole", reason="PinholeModel not there yet")
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 1.2]
    cam = pinhole.PinholeModel(600.0, 610.0, 320.0, 240.0, width=640, height=480,
                               T_frame_from_cam=T, frame="mast")  # fmt: skip
    again = parse_cmod(format_cmod(cam), source="p.cahv")
    assert again.kind == "CAHV"
    pts = np.random.default_rng(5).uniform([-1, -1, 3], [1, 1, 9], size=(50, 3))
    np.testing.assert_allclose(again.project(pts), cam.project(pts), atol=1e-9)  # px
    assert again.frame == "mast"


def test_distorted_pinhole_is_refused() -> None:
    pinhole = pytest.importorskip("rovertrack.calib.pinhole", reason="PinholeModel not there yet")
    cam = pinhole.PinholeModel(600.0, 600.0, 320.0, 240.0, distortion=(-0.2, 0.05, 0, 0),
                               width=640, height=480)  # fmt: skip
    with pytest.raises(CalibrationError, match="distortion"):
        format_cmod(cam)


# ---------------------------------------------------------------- mrcal interop
@needs_mrcal
def test_mrcal_reads_our_cahv_file() -> None:
    rng = np.random.default_rng(6)
    cam = random_cahv(rng)
    K, T = cam.intrinsics()
    pts_cam = rng.uniform([-2, -2, 2], [2, 2, 20], size=(40, 3))
    pts = pts_cam @ T[:3, :3].T + T[:3, 3]
    # mrcal has no skew: compare with our model without it
    K0 = K.copy()
    K0[0, 1] = 0.0
    cam0 = CAHV.from_intrinsics(K0, T, width=cam.width, height=cam.height)
    q = mrcal_project(format_cmod(cam0), pts)
    np.testing.assert_allclose(q, cam0.project(pts), atol=1e-6)  # px


@needs_mrcal
@pytest.mark.parametrize("kind", ["CAHVOR", "CAHVORE"])
def test_mrcal_reads_our_file_as_it_reads_its_own(kind: str) -> None:
    rng = np.random.default_rng(7)
    model = random_jpl(rng, kind, 3)
    vec = {k: getattr(model, k.lower()) for k in kind}
    lin = getattr(model, "linearity", None)
    theirs = cahvor_text(*vec.values(), linearity=lin, width=model.width, height=model.height)
    _, T = model.linearized().intrinsics()
    pts = rng.uniform([-1, -1, 3], [1, 1, 10], size=(30, 3)) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(
        mrcal_project(format_cmod(model), pts), mrcal_project(theirs, pts), atol=1e-9
    )  # px


# --------------------------------------------------------------------- bad input
GOOD = "Model = CAHV = perspective, linear\nDimensions = 64 48\nC = 0 0 0\nA = 0 0 1\n"
GOOD += "H = 50 0 31.5\nV = 0 50 23.5\n"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (GOOD.replace("H = 50 0 31.5\n", ""), r"m\.cahv: missing key 'H'"),
        (GOOD.replace("0 31.5", "zero 31.5"), r"m\.cahv: line 5 \(H\): expected numbers"),
        (GOOD.replace("0 31.5", "31.5"), r"m\.cahv: line 5 \(H\): expected 3 numbers, got 2"),
        (GOOD.replace("H = 50 0 31.5", "H = 0 0 7"), r"m\.cahv: line 5: H: degenerate"),
        (GOOD.replace("V = 0 50 23.5", "V = 0 1e999 23.5"), r"line 6 \(V\): expected finite"),
        (GOOD.replace("CAHV = per", "PSPH = per"), r"line 1 \(Model\): unknown model type"),
        (GOOD.replace("CAHV =", "CAHVORE ="), r"line 1 \(Model\): CAHVORE needs a type"),
        (GOOD.replace("CAHV =", "CAHVORE4 ="), r"unknown CAHVORE type 4"),
        (GOOD.replace("CAHV =", "CAHVORE3 ="), r"CAHVORE3 needs its linearity"),
        (GOOD.replace("CAHV =", "CAHVORE1,0.5 ="), r"CAHVORE1 has linearity 1\.0"),
        (GOOD.replace("Dimensions = 64 48\n", ""), r"m\.cahv: missing key 'Dimensions'"),
        (GOOD.replace("64 48", "64 -48"), r"line 2 \(Dimensions\): expected two positive int"),
        (GOOD.replace("64 48", "64.5 48"), r"line 2 \(Dimensions\): expected two positive int"),
        (GOOD + "C = 1 1 1\n", r"line 7 \(C\): given twice \(first on line 3\)"),
        (GOOD + "this is not a key\n", r"line 7: expected 'key = value'"),
        (GOOD + "O = 0 0 1\n", r"line 7 \(O\): a CAHV model has no O vector"),
        (GOOD.replace("Model = CAHV = perspective, linear\n", "E = 0 0 0\n"), r"no 'Model' line"),
        (GOOD + "S =\n 1 2 3\n", r"line 7 \(S\): expected 12x12 or 18x18 or 21x21 numbers, got 3"),
        (GOOD + "S =\n" + zeros_block(12)[:-40], r"line 7 \(S\): expected 12x12"),  # truncated
        (GOOD + "LENSMODEL_OPENCV7 = 1 2 3 4 5 6 7\n", r"unknown lens model OPENCV7"),
        (GOOD[: GOOD.index("\nV =") + 1], r"m\.cahv: missing key 'V'"),  # truncated file
        (GOOD[:40], r"m\.cahv: line 2: expected 'key = value', got 'Dimen'"),  # cut in a line
        ("", r"m\.cahv: no 'key = value' lines"),
        ("\n  # only a comment\n", r"m\.cahv: no 'key = value' lines"),
    ],
)
def test_bad_input_names_the_file_and_the_line(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_cmod(text, source="m.cahv")


def test_example_message_of_the_spec() -> None:
    text = "Model = CAHVOR = perspective, distortion\nDimensions = 64 48\nC = 0 0 0\nA = 0 0 1\n"
    text += "H = 50 31.5\n"
    with pytest.raises(CalibrationError) as info:
        parse_cmod(text, source="m.cahvor")
    assert str(info.value) == "m.cahvor: line 5 (H): expected 3 numbers, got 2"


def test_frame_name_with_a_hash_is_refused() -> None:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    cam = CAHV.from_intrinsics(K, np.eye(4), width=640, height=480, frame="a#b")
    with pytest.raises(CalibrationError, match="frame name"):
        format_cmod(cam)


def test_looks_like_cmod() -> None:
    assert looks_like_cmod(GOOD)
    assert looks_like_cmod("C = 0 0 0\nA = 0 0 1\nH = 1 0 0\nV = 0 1 0\n")
    assert looks_like_cmod("# x\nModel = CAHVORE3,0.5 = general\n")
    assert not looks_like_cmod('{"camera_model_component_list": "(0,0,0)"}')
    assert not looks_like_cmod("PDS_VERSION_ID = PDS3\nMODEL_COMPONENT_1 = (0,0,0)\nEND\n")
    assert not looks_like_cmod("image_width: 640\ncamera_matrix:\n  rows: 3\n")
