"""Hypothesis feeds every text parser random and mutated valid files.

Whatever the input, a parser returns a valid model (or label) or raises CalibrationError:
never another exception, never a numpy warning (warnings are errors in the test run).
"""

from __future__ import annotations

import importlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rovertrack.calib.base import CameraModel
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.cmod import format_cmod, parse_cmod
from rovertrack.calib.formats.m2020_json import format_m2020_json, parse_m2020_json
from rovertrack.calib.formats.pds3 import (
    Label,
    format_pds3_label,
    parse_pds3,
    parse_pds3_label,
    parse_vicar,
    parse_vicar_label,
)
from rovertrack.calib.io import read_camera_model
from rovertrack.errors import CalibrationError
from tests.support.mutations import mutated

FUZZ = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# Characters and tokens that matter to the parsers.


def optional(module: str) -> Any:
    try:
        return importlib.import_module(f"rovertrack.calib.{module}")
    except ModuleNotFoundError:
        return None


def models() -> list[Any]:
    K = np.array([[800.0, 0.25, 511.5], [0.0, 805.0, 383.5], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    T[:3, 3] = [0.9, 0.4, -1.9]
    cam = CAHV.from_intrinsics(K, T, width=1024, height=768, frame="ROVER_NAV_FRAME")
    out: list[Any] = [cam]
    args = (cam.c, cam.a, cam.h, cam.v, cam.a, [1e-5, 0.02, -0.005])
    size = {"width": 1024, "height": 768, "frame": "ROVER_NAV_FRAME"}
    cahvor, cahvore = optional("cahvor"), optional("cahvore")
    if cahvor is not None:
        out.append(cahvor.CAHVOR(*args, **size))
    if cahvore is not None:
        out.append(cahvore.CAHVORE(*args, [1e-4, 0, -1e-4], model_type=3, linearity=0.5, **size))
        out.append(cahvore.CAHVORE(*args, [0.0, 0, 0], model_type=2, **size))
    return out


MODELS = models()

ODL = """PDS_VERSION_ID = PDS3
/* comment */
^IMAGE = ("X.IMG", 25)
NAME = "two
        lines"
GROUP = RSM_ARTICULATION_STATE
  ARTICULATION_DEVICE_ANGLE = (2.9 <rad>, 0.7 <rad>)
  ARTICULATION_DEVICE_ANGLE_NAME = ("AZ", "EL")
END_GROUP = RSM_ARTICULATION_STATE
"""
VICAR_ITEMS = (
    "LBLSIZE=1000            FORMAT='BYTE'  NL=768  NS=1024  PROPERTY='GEOMETRIC_CAMERA_MODEL'"
    "  MODEL_TYPE='CAHV'  MODEL_COMPONENT_ID=('C','A','H','V')"
    "  MODEL_COMPONENT_1=(0.9,0.4,-1.9)  MODEL_COMPONENT_2=(1.0,0.0,0.0)"
    "  MODEL_COMPONENT_3=(383.5,800.0,0.25)  MODEL_COMPONENT_4=(511.5,0.0,805.0)"
    "  REFERENCE_COORD_SYSTEM_NAME='ROVER_NAV_FRAME'  TASK='LABEL'  USER='it''s me'"
)
M2020 = {
    "subframe_rect": [2545.0, 1.0, 2576.0, 1936.0],
    "scale_factor": 2,
    "mast_az": 146.336,
    "dimension": "(1288,968)",
    "camera_model_type": "CAHVORE",
    "camera_model_component_list": "(0.57409,0.460145,-1.94506);(-0.811535,0.532626,0.240282);"
    "(-824.337,-1223.95,0.351512);(-496.164,321.169,1666.04);(-0.811482,0.533042,0.23954);"
    "(0.000000424,0.0517186,-0.0187155);(0.000000012,0.00000003,-0.000000003);2;0.0",
}

CMOD_SEEDS = [format_cmod(m) for m in MODELS] + [
    "Model = CAHV = perspective, linear\nDimensions = 64 48\nC = 0 0 0\nA = 0 0 1\n"
    "H = 50 0 31.5\nV = 0 50 23.5\nLENSMODEL_OPENCV4 = -0.1 0.01 0 0\n"
]
PDS3_SEEDS = [format_pds3_label(m) for m in MODELS] + [
    ODL + format_pds3_label(MODELS[-1]).split("\r\n", 1)[1]
]
VICAR_SEEDS = [VICAR_ITEMS.ljust(1000, "\0")]
JSON_SEEDS = [format_m2020_json(m) for m in MODELS] + [json.dumps(M2020, indent=2)]


def random_or_mutated(seeds: list[str]) -> st.SearchStrategy[str]:
    return st.one_of(mutated(seeds), st.text(max_size=300))


def check(parse: Callable[..., Any], text: str, kind: type = CameraModel) -> None:
    try:
        result = parse(text, source="fuzz")
    except CalibrationError as err:
        assert str(err).startswith("fuzz"), str(err)  # the message names the file
        return
    assert isinstance(result, kind)
    if isinstance(result, CameraModel):
        assert result.width > 0 and result.height > 0


@FUZZ
@given(random_or_mutated(CMOD_SEEDS))
def test_cmod(text: str) -> None:
    check(parse_cmod, text)


@FUZZ
@given(random_or_mutated(PDS3_SEEDS))
def test_pds3(text: str) -> None:
    check(parse_pds3_label, text, Label)
    check(parse_pds3, text)


@FUZZ
@given(random_or_mutated(VICAR_SEEDS))
def test_vicar(text: str) -> None:
    check(parse_vicar_label, text, Label)
    check(parse_vicar, text)


@FUZZ
@given(random_or_mutated(JSON_SEEDS))
def test_m2020_json(text: str) -> None:
    check(parse_m2020_json, text)


def yaml_cases() -> list[Any]:
    pinhole = optional("pinhole")
    cases = []
    for module, fmt, parse in (
        ("formats.opencv_yaml", "format_opencv_yaml", "parse_opencv_yaml"),
        ("formats.ros_yaml", "format_ros_camera_info", "parse_ros_camera_info"),
    ):
        mod = optional(module)
        if mod is None or pinhole is None:
            cases.append(pytest.param(None, None, marks=pytest.mark.skip(f"{module} missing")))
            continue
        seeds = [
            getattr(mod, fmt)(
                pinhole.PinholeModel(
                    500.0, 505.0, 320.0, 240.0, distortion=d, width=640, height=480
                )
            )
            for d in ((), (-0.2, 0.05, 0.001, -0.002, 0.01))
        ]
        cases.append(pytest.param(getattr(mod, parse), seeds, id=module))
    return cases


@pytest.mark.parametrize(("parse", "seeds"), yaml_cases())
def test_yaml(parse: Callable[..., Any], seeds: list[str]) -> None:
    @FUZZ
    @given(random_or_mutated(seeds))
    def run(text: str) -> None:
        check(parse, text)

    run()


@settings(FUZZ, max_examples=60)
@given(
    st.one_of(
        mutated(CMOD_SEEDS + PDS3_SEEDS + VICAR_SEEDS + JSON_SEEDS).map(str.encode),
        st.binary(max_size=300),
    ),
    st.sampled_from([".cahv", ".cahvor", ".LBL", ".IMG", ".VIC", ".json", ".yaml", ".bin"]),
)
def test_read_camera_model_on_random_files(data: bytes, suffix: str) -> None:
    fd, name = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        try:
            model = read_camera_model(name)
        except CalibrationError as err:
            assert str(err).startswith(name), str(err)
            return
        assert isinstance(model, CameraModel)
    finally:
        Path(name).unlink()
