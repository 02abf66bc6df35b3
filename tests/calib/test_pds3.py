"""Tests of rovertrack.calib.formats.pds3 (PDS3 / ODL and VICAR labels)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.pds3 import (
    articulation_state,
    camera_model_from_label,
    coordinate_system,
    format_pds3_label,
    looks_like_pds3,
    looks_like_vicar,
    parse_pds3,
    parse_pds3_label,
    parse_vicar,
    parse_vicar_label,
)
from rovertrack.errors import CalibrationError

C, A = (0.953083, 0.737269, -1.83989), (0.61802, -0.158336, 0.770042)
H, V = (622.069, 1100.35, 388.444), (-588.816, 157.005, 1176.66)
OPT, R = (0.615108, -0.158211, 0.772395), (1.35787e-05, 0.00183074, -0.0057552)
E = (-0.0793475, 0.182685, -0.11582)


def tup(v: Any) -> str:
    return "(" + ",".join(repr(float(x)) for x in v) + ")"


def label(group: str, *, size: str | None = None, head: str = "") -> str:
    image = size if size is not None else (
        "OBJECT = IMAGE\n  LINES = 768\n  LINE_SAMPLES = 1024\nEND_OBJECT = IMAGE\n"
    )  # fmt: skip
    return f"PDS_VERSION_ID = PDS3\n{head}{image}{group}END\n"


def cahvor_group(name: str = "GEOMETRIC_CAMERA_MODEL", extra: str = "") -> str:
    return (
        f"GROUP = {name}\n  MODEL_TYPE = CAHVOR\n"
        f'  MODEL_COMPONENT_ID = ("C","A","H","V","O","R")\n'
        f"  MODEL_COMPONENT_1 = {tup(C)}\n  MODEL_COMPONENT_2 = {tup(A)}\n"
        f"  MODEL_COMPONENT_3 = {tup(H)}\n  MODEL_COMPONENT_4 = {tup(V)}\n"
        f"  MODEL_COMPONENT_5 = {tup(OPT)}\n  MODEL_COMPONENT_6 = {tup(R)}\n"
        f'{extra}  REFERENCE_COORD_SYSTEM_NAME = "ROVER_NAV_FRAME"\nEND_GROUP = {name}\n'
    )


def need(module: str) -> None:
    pytest.importorskip(f"rovertrack.calib.{module}", reason=f"{module} not there yet")


# ------------------------------------------------------------------ ODL syntax
ODL = """PDS_VERSION_ID                    = PDS3
/* FILE DATA ELEMENTS */
RECORD_BYTES                      = 2048
^IMAGE                            = 25
MSL:ACTIVE_FLIGHT_STRING_ID       = "B"
PRODUCER_INSTITUTION_NAME         = "MULTIMISSION INSTRUMENT PROCESSING
                                     LAB, JET PROPULSION LAB"
START_TIME                        = 2022-03-24T09:42:32.180   /* a date stays text */
FRAME_TYPE                        = MONO
NOTE                              = 'symbolic literal'
GROUP                             = RSM_ARTICULATION_STATE
  ARTICULATION_DEVICE_ANGLE       = (2.91281 <rad>,0.715421 <rad>,
                                     2.91926 <rad>,0.719508 <rad>)
  ARTICULATION_DEVICE_ANGLE_NAME  = ("AZIMUTH-MEASURED","ELEVATION-MEASURED"
                                     ,"AZIMUTH-REQUESTED","ELEVATION-REQUESTED")
  INSTRUMENT_IDLE_TIMEOUT         = 300 <s>
  NESTED                          = ((1, 2), (3, 4))
END_GROUP
OBJECT                            = IMAGE
  LINES                           = 1024
  LINE_SAMPLES                    = 1024
  SAMPLE_BIT_MASK                 = 2#0000111111111111#
END_OBJECT                        = IMAGE
END
"""


def test_odl_values_and_line_numbers() -> None:
    lbl = parse_pds3_label(ODL.replace("\n", "\r\n"), source="x.LBL")
    assert lbl["RECORD_BYTES"] == 2048
    assert lbl["^IMAGE"] == 25
    assert lbl["MSL:ACTIVE_FLIGHT_STRING_ID"] == "B"
    assert lbl["PRODUCER_INSTITUTION_NAME"] == (
        "MULTIMISSION INSTRUMENT PROCESSING LAB, JET PROPULSION LAB"
    )
    assert lbl["START_TIME"] == "2022-03-24T09:42:32.180"
    assert lbl["FRAME_TYPE"] == "MONO"
    assert lbl["NOTE"] == "symbolic literal"
    rsm = lbl.child("RSM_ARTICULATION_STATE")
    assert rsm is not None and rsm.kind == "GROUP" and rsm.where == "line 11"
    e = rsm.entry("ARTICULATION_DEVICE_ANGLE")
    assert e is not None
    assert e.value == (2.91281, 0.715421, 2.91926, 0.719508)
    assert e.unit == ("rad",) * 4
    assert e.line == 12
    assert rsm["ARTICULATION_DEVICE_ANGLE_NAME"][2] == "AZIMUTH-REQUESTED"
    assert rsm.entry("INSTRUMENT_IDLE_TIMEOUT").unit == "s"  # type: ignore[union-attr]
    assert rsm["NESTED"] == ((1, 2), (3, 4))
    image = lbl.find("IMAGE", kind="OBJECT")
    assert image is not None and image["SAMPLE_BIT_MASK"] == 4095
    assert lbl.to_dict()["IMAGE"]["LINES"] == 1024


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (ODL.replace("END\n", ""), r"x\.LBL: line \d+: no END line \(truncated label\?\)"),
        (ODL[: ODL.index("2.91926")], r"x\.LBL: line 12: ARTICULATION_DEVICE_ANGLE: unterminated"),
        (ODL.replace("= PDS3", "PDS3"), r"line 1: PDS_VERSION_ID: expected '='"),
        (ODL.replace('"B"', '"B'), r"line 6: MULTIMISSION: expected '='"),  # "B ... "
        (ODL.replace("END_GROUP\n", ""), r"END_OBJECT without a matching OBJECT|is not closed"),
        (ODL.replace("END_OBJECT                        = IMAGE", "END_OBJECT = TABLE"),
         r"line 23: END_OBJECT = TABLE closes OBJECT IMAGE \(line 19\)"),
        (ODL.replace("MONO", "MONO\nFRAME_TYPE = STEREO"), r"line 10: FRAME_TYPE: given twice"),
        (ODL.replace("= MONO", "="), r"line 9: FRAME_TYPE: missing value"),
        (ODL.replace("(2.91281 <rad>,", "(2.91281 <rad> 7,"), r"expected ',' or '\)'"),
        ("PDS_VERSION_ID = PDS3\n/* never closed\nEND\n", r"line 2: unterminated /\* comment"),
        ("", r"x\.LBL: line 1: no END line"),
        ("END_GROUP = X\nEND\n", r"line 1: END_GROUP without a matching GROUP"),
        ("%%% = 1\nEND\n", r"line 1: expected a keyword"),
        ("PDS3_X = 1\nX = " + "(" * 100 + "\nEND\n", r"line 2: X: sequences nested more than"),
    ],
)  # fmt: skip
def test_odl_syntax_errors_name_the_line(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_pds3_label(text, source="x.LBL")


# ---------------------------------------------------------------- camera model
def test_cahvor_group_gives_the_label_vectors() -> None:
    need("cahvor")
    cam = parse_pds3(label(cahvor_group()), source="n.LBL")
    assert cam.kind == "CAHVOR"
    assert (cam.width, cam.height, cam.frame) == (1024, 768, "ROVER_NAV_FRAME")
    for name, value in zip("cahvr", (C, A, H, V, R), strict=True):
        assert getattr(cam, name).tolist() == list(value), name
    assert cam.o.tolist() == list(OPT)  # type: ignore[attr-defined]


def test_parms_group_name_and_component_ids_in_another_order() -> None:
    need("cahvor")
    group = (
        "GROUP = GEOMETRIC_CAMERA_MODEL_PARMS\n  MODEL_TYPE = CAHVOR\n"
        '  MODEL_COMPONENT_ID = ("A","C","H","V","R","O")\n'
        f"  MODEL_COMPONENT_1 = {tup(A)}\n  MODEL_COMPONENT_2 = {tup(C)}\n"
        f"  MODEL_COMPONENT_3 = {tup(H)}\n  MODEL_COMPONENT_4 = {tup(V)}\n"
        f"  MODEL_COMPONENT_5 = {tup(R)}\n  MODEL_COMPONENT_6 = {tup(OPT)}\n"
        "END_GROUP = GEOMETRIC_CAMERA_MODEL_PARMS\n"
    )
    cam = parse_pds3(label(group), source="p.LBL")
    assert cam.c.tolist() == list(C)  # type: ignore[attr-defined]
    assert cam.a.tolist() == list(A)  # type: ignore[attr-defined]
    assert cam.r.tolist() == list(R)  # type: ignore[attr-defined]
    assert cam.frame is None


@pytest.mark.parametrize(
    ("mtype", "param", "linearity"), [(1, 0.0, 1.0), (2, 0.0, 0.0), (2, 0.7, 0.0), (3, 0.25, 0.25)]
)
def test_cahvore_type_and_linearity(mtype: int, param: float, linearity: float) -> None:
    need("cahvore")
    extra = (
        f"  MODEL_COMPONENT_7 = {tup(E)}\n  MODEL_COMPONENT_8 = {mtype}\n"
        f"  MODEL_COMPONENT_9 = {param!r}\n"
    )
    group = cahvor_group(extra=extra).replace("= CAHVOR\n", "= CAHVORE\n")
    group = group.replace('"O","R")', '"O","R","E","T","P")')
    cam = parse_pds3(label(group), source="hz.LBL")
    assert cam.kind == "CAHVORE"
    assert cam.model_type == mtype  # type: ignore[attr-defined]
    assert cam.linearity == linearity  # type: ignore[attr-defined]  # _9 counts for type 3 only
    assert cam.e.tolist() == list(E)  # type: ignore[attr-defined]


def test_cahv_group_and_vicar_size() -> None:
    text = (
        "LBLSIZE=400             FORMAT='BYTE'  NL=480  NS=640  PROPERTY='GEOMETRIC_CAMERA_MODEL'"
        f"  MODEL_TYPE='CAHV'  MODEL_COMPONENT_1={tup(C)}  MODEL_COMPONENT_2=(0.0,0.0,1.0)"
        "  MODEL_COMPONENT_3=(500.0,0.0,319.5)  MODEL_COMPONENT_4=(0.0,500.0,239.5)"
        "  REFERENCE_COORD_SYSTEM_NAME='LANDER_FRAME'"
    ).ljust(400, "\0")
    cam = parse_vicar(text, source="i.VIC")
    assert isinstance(cam, CAHV)
    assert (cam.width, cam.height, cam.frame) == (640, 480, "LANDER_FRAME")
    assert cam.c.tolist() == list(C)


GROUP_OK = cahvor_group()


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (label(GROUP_OK.replace(f"  MODEL_COMPONENT_3 = {tup(H)}\n", "")),
         r"n\.LBL: GEOMETRIC_CAMERA_MODEL \(line 6\): missing key MODEL_COMPONENT_3 \(H"),
        (label(GROUP_OK.replace(tup(H), "(622.069,ABC,388.444)")),
         r"n\.LBL: MODEL_COMPONENT_3 \(line 11\): expected 3 numbers for H"),
        (label(GROUP_OK.replace(tup(H), "(622.069,388.444)")),
         r"MODEL_COMPONENT_3 \(line 11\): expected 3 numbers for H, got \(622\.069, 388\.444\)"),
        (label(GROUP_OK.replace(tup(H), tup(np.array(A) * 900))),
         r"n\.LBL: MODEL_COMPONENT_3 \(line 11\): H: degenerate model"),
        (label(GROUP_OK.replace("= CAHVOR", "= PSPH")),
         r"MODEL_TYPE \(line 7\): unknown model type 'PSPH'"),
        (label(GROUP_OK.replace("  MODEL_TYPE = CAHVOR\n", "")), r"missing key MODEL_TYPE"),
        (label(GROUP_OK.replace('"O","R"', '"X","R"')),
         r"MODEL_COMPONENT_ID \(line 8\): no 'O' component"),
        (label(GROUP_OK, size=""), r"n\.LBL: no image size in the label"),
        (label(GROUP_OK, size="OBJECT = IMAGE\n LINES = 0\n LINE_SAMPLES = 5\nEND_OBJECT\n"),
         r"LINES \(line 3\): expected a positive integer, got 0"),
        (label(""), r"n\.LBL: no GEOMETRIC_CAMERA_MODEL \(or _PARMS\) group"),
        (label(GROUP_OK)[:-30], r"n\.LBL: line \d+: no END line"),
    ],
)  # fmt: skip
def test_camera_model_errors_name_the_key_and_line(text: str, pattern: str) -> None:
    need("cahvor")
    with pytest.raises(CalibrationError, match=pattern):
        parse_pds3(text, source="n.LBL")


def test_unknown_cahvore_type() -> None:
    need("cahvore")
    extra = f"  MODEL_COMPONENT_7 = {tup(E)}\n  MODEL_COMPONENT_8 = 4\n  MODEL_COMPONENT_9 = 0.0\n"
    group = cahvor_group(extra=extra).replace("= CAHVOR\n", "= CAHVORE\n")
    group = group.replace('"O","R")', '"O","R","E","T","P")')
    with pytest.raises(CalibrationError, match=r"MODEL_COMPONENT_8 \(line \d+\): unknown CAHVORE"):
        parse_pds3(label(group), source="hz.LBL")


# ----------------------------------------------------------------------- VICAR
VICAR = (
    "LBLSIZE=600             FORMAT='HALF'  TYPE='IMAGE'  EOL=0  NL=2  NS=3  NB=1"
    "  PROPERTY='IDENTIFICATION'  INSTRUMENT_NAME='IT''S A CAMERA'  IDS=(1,2,3)"
    "  PROPERTY='RSM_ARTICULATION_STATE'  ARTICULATION_DEVICE_ANGLE=(90.0,-45.0)"
    "  ARTICULATION_DEVICE_ANGLE__UNIT=('deg','deg')"
    "  ARTICULATION_DEVICE_ANGLE_NAME=('AZIMUTH-MEASURED','ELEVATION-MEASURED')"
    "  TASK='LABEL'  USER='me'  TASK='MARSRAD'  USER='you'"
    "  LBLSIZE=100  DNSCALE=64.7"
).ljust(600, "\0")


def test_vicar_sections_quotes_and_units() -> None:
    lbl = parse_vicar_label(VICAR, source="v.VIC")
    assert (lbl["LBLSIZE"], lbl["NL"], lbl["NS"], lbl["FORMAT"]) == (600, 2, 3, "HALF")
    ident = lbl.child("IDENTIFICATION", kind="PROPERTY")
    assert ident is not None
    assert ident["INSTRUMENT_NAME"] == "IT'S A CAMERA"
    assert ident["IDS"] == (1, 2, 3)
    assert ident.entry("IDS").where.startswith("byte ")  # type: ignore[union-attr]
    tasks = [c for c in lbl.children if c.kind == "TASK"]
    assert [(t.name, t["USER"]) for t in tasks] == [("LABEL", "me"), ("MARSRAD", "you")]
    assert tasks[1]["DNSCALE"] == 64.7  # after an end-of-file label's LBLSIZE: same section
    state = articulation_state(lbl, source="v.VIC")
    assert state.angles_rad == pytest.approx(
        {"AZIMUTH-MEASURED": math.pi / 2, "ELEVATION-MEASURED": -math.pi / 4}, abs=1e-15
    )


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("LBLSIZE=100  NAME='unterminated", r"v\.VIC: byte 18: unterminated"),
        ("LBLSIZE=100  NL 5", r"v\.VIC: byte 13: NL: expected '='"),
        ("LBLSIZE=100  NL=(1,2", r"v\.VIC: byte 16: NL: unterminated"),
        ("LBLSIZE=100  NL=", r"v\.VIC: byte \d+: NL: expected a value"),
        ("NL=5", r"v\.VIC: byte 0: not a VICAR label"),
        ("LBLSIZE=100  PROPERTY=5", r"PROPERTY: expected a name"),
        ("LBLSIZE=100  NL=5  NL=6", r"byte 19: NL: given twice"),
    ],
)
def test_vicar_errors_name_the_byte(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_vicar_label(text, source="v.VIC")


# ------------------------------------------------------------ pose and mast state
ROVER = """PDS_VERSION_ID = PDS3
GROUP = ROVER_COORDINATE_SYSTEM
  COORDINATE_SYSTEM_NAME = "ROVER_NAV_FRAME"
  COORDINATE_SYSTEM_INDEX = (93,3408,55)
  ORIGIN_OFFSET_VECTOR = (151.271,-156.017,22.3253)
  ORIGIN_ROTATION_QUATERNION = (0.253042,-0.103611,-0.00167164,0.96189)
  REFERENCE_COORD_SYSTEM_NAME = "SITE_FRAME"
  REFERENCE_COORD_SYSTEM_INDEX = 93
END_GROUP = ROVER_COORDINATE_SYSTEM
END
"""


def test_rover_coordinate_system_quaternion_is_w_first() -> None:
    state = coordinate_system(parse_pds3_label(ROVER, source="r.LBL"), source="r.LBL")
    assert (state.name, state.reference_name) == ("ROVER_NAV_FRAME", "SITE_FRAME")
    assert state.index == (93, 3408, 55)
    assert state.reference_index == (93,)
    assert state.q_wxyz.tolist() == [0.253042, -0.103611, -0.00167164, 0.96189]
    T = state.T_reference_from_frame()
    w, x, y, z = state.q_wxyz
    expected = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy: scalar last
    np.testing.assert_allclose(T[:3, :3], expected, atol=1e-12)
    np.testing.assert_array_equal(T[:3, 3], [151.271, -156.017, 22.3253])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_pose_and_mast_errors() -> None:
    lbl = parse_pds3_label(ROVER.replace("-0.00167164,", ""), source="r.LBL")
    with pytest.raises(
        CalibrationError, match=r"ORIGIN_ROTATION_QUATERNION \(line 6\): expected 4"
    ):
        coordinate_system(lbl, source="r.LBL")
    with pytest.raises(CalibrationError, match=r"r\.LBL: no RSM_ARTICULATION_STATE group"):
        articulation_state(lbl, source="r.LBL")
    bad_unit = ODL.replace("0.715421 <rad>", "0.715421 <m>")
    with pytest.raises(CalibrationError, match=r"'m' is not an angle unit"):
        articulation_state(parse_pds3_label(bad_unit, source="x.LBL"), source="x.LBL")


# -------------------------------------------------------------------- writing
def random_model(rng: np.random.Generator, kind: str, model_type: int = 3) -> Any:
    q, rr = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(rr))
    q[:, 0] *= np.sign(np.linalg.det(q))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = q, rng.normal(size=3)
    f = rng.uniform(300, 2000)
    K = np.array([[f, 0.0, rng.uniform(300, 700)], [0.0, f, rng.uniform(200, 500)], [0, 0, 1]])
    frame = None if rng.uniform() < 0.3 else "ROVER_NAV_FRAME"
    cam = CAHV.from_intrinsics(K, T, width=1024, height=768, frame=frame)
    if kind == "CAHV":
        return cam
    o = cam.a + 0.02 * np.cross(cam.a, rng.normal(size=3))
    r = rng.uniform(-0.02, 0.02, size=3)
    size: dict[str, Any] = {"width": 1024, "height": 768, "frame": frame}
    if kind == "CAHVOR":
        need("cahvor")
        from rovertrack.calib.cahvor import CAHVOR

        return CAHVOR(cam.c, cam.a, cam.h, cam.v, o / np.linalg.norm(o), r, **size)
    need("cahvore")
    from rovertrack.calib.cahvore import CAHVORE

    lin = {1: None, 2: None, 3: float(rng.uniform(0, 1))}[model_type]
    return CAHVORE(cam.c, cam.a, cam.h, cam.v, o / np.linalg.norm(o), r, rng.normal(size=3) * 1e-3,
                   model_type=model_type, linearity=lin, **size)  # fmt: skip


@pytest.mark.parametrize(
    ("kind", "model_type"), [("CAHV", 0), ("CAHVOR", 0), ("CAHVORE", 2), ("CAHVORE", 3)]
)
def test_format_pds3_label_reads_back_exactly(kind: str, model_type: int) -> None:
    rng = np.random.default_rng(20 + model_type)
    for _ in range(10):
        model = random_model(rng, kind, model_type)
        text = format_pds3_label(model)
        assert "\r\n" in text and text.rstrip().endswith("END")
        again: Any = parse_pds3(text, source="w.LBL")
        assert type(again) is type(model)
        assert (again.width, again.height, again.frame) == (1024, 768, model.frame)
        for name in "cahvre":
            if hasattr(model, name):
                assert np.array_equal(getattr(again, name), getattr(model, name)), name
        if hasattr(model, "o"):
            assert again.o.tolist() == model.o.tolist()
        assert getattr(again, "model_type", 0) == getattr(model, "model_type", 0)
        assert getattr(again, "linearity", 0) == getattr(model, "linearity", 0)


def test_format_pds3_label_refuses_what_it_cannot_hold() -> None:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    cam = CAHV.from_intrinsics(K, np.eye(4), width=640, height=480, frame='say "x"')
    with pytest.raises(CalibrationError, match="frame name"):
        format_pds3_label(cam)
    pinhole = pytest.importorskip("rovertrack.calib.pinhole", reason="pinhole not there yet")
    distorted = pinhole.PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=(0.1, 0, 0, 0),
                                     width=640, height=480)  # fmt: skip
    with pytest.raises(CalibrationError, match="distortion"):
        format_pds3_label(distorted)


def test_camera_model_from_label_is_the_parse_of_the_label() -> None:
    need("cahvor")
    text = label(GROUP_OK)
    a = camera_model_from_label(parse_pds3_label(text, source="n.LBL"), source="n.LBL")
    b = parse_pds3(text, source="n.LBL")
    assert np.array_equal(a.h, b.h)  # type: ignore[attr-defined]


def test_looks_like() -> None:
    assert looks_like_pds3("PDS_VERSION_ID = PDS3\r\n")
    assert looks_like_pds3("/* lead comment */\nODL_VERSION_ID = ODL3\n")
    assert looks_like_pds3("CCSD3ZF0000100000001NJPL3IF0PDS200000001 = SFDU_LABEL\n"
                           "PDS_VERSION_ID = PDS3\n")  # fmt: skip
    assert not looks_like_pds3("LBLSIZE=100  NL=5")
    assert not looks_like_pds3("Model = CAHV = perspective, linear\n")
    assert looks_like_vicar("LBLSIZE=8192            FORMAT='BYTE'")
    assert not looks_like_vicar("PDS_VERSION_ID = PDS3")
