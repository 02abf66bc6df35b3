"""Tests of rovertrack.calib.formats.m2020_json (Mars 2020 raw-image metadata JSON)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.m2020_json import (
    format_m2020_json,
    full_frame_model,
    looks_like_m2020_json,
    parse_m2020_json,
    parse_m2020_metadata,
)
from rovertrack.errors import CalibrationError

# The right Navcam product of shared/data/real (camera keys only).
RIGHT: dict[str, Any] = {
    "subframe_rect": [2545.0, 1.0, 2576.0, 1936.0],
    "scale_factor": 2,
    "instrument": "NAVCAM_RIGHT",
    "camera_vector": [-0.9779622748539599, 0.19551609527041863, -0.07323418226945919],
    "mast_az": 146.336,
    "mast_el": -13.3397,
    "dimension": "(1288,968)",
    "camera_position": "(0.57409,0.460145,-1.94506)",
    "camera_model_type": "CAHVORE",
    "sol": 731,
    "camera_model_component_list": "(0.57409,0.460145,-1.94506);(-0.811535,0.532626,0.240282);"
    "(-824.337,-1223.95,0.351512);(-496.164,321.169,1666.04);(-0.811482,0.533042,0.23954);"
    "(0.000000424,0.0517186,-0.0187155);(0.000000012,0.00000003,-0.000000003);2;0.0",
}


def text_of(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2)


def need(module: str) -> None:
    pytest.importorskip(f"rovertrack.calib.{module}", reason=f"{module} not there yet")


def cahv_doc(**extra: Any) -> dict[str, Any]:
    return {
        "camera_model_type": "CAHV",
        "dimension": "(640,480)",
        "camera_model_component_list": "(0.5,0.25,-1.5);(1,0,0);(319.5,500,0);(239.5,0,500)",
        **extra,
    }


def test_cahvore_keeps_the_vectors_and_the_delivered_image_size() -> None:
    need("cahvore")
    meta = parse_m2020_metadata(text_of(RIGHT), source="r.json")
    cam = meta.model
    assert cam.kind == "CAHVORE"
    assert cam.image_size == (1288, 968) == meta.image_size
    assert cam.frame == "ROVER_NAV_FRAME"
    assert cam.c.tolist() == [0.57409, 0.460145, -1.94506]  # type: ignore[attr-defined]
    assert cam.h.tolist() == [-824.337, -1223.95, 0.351512]  # type: ignore[attr-defined]
    assert cam.r.tolist() == [0.000000424, 0.0517186, -0.0187155]  # type: ignore[attr-defined]
    assert cam.e.tolist() == [0.000000012, 0.00000003, -0.000000003]  # type: ignore[attr-defined]
    o = np.array([-0.811482, 0.533042, 0.23954])
    assert cam.o.tolist() == o.tolist()  # type: ignore[attr-defined]
    assert (cam.model_type, cam.linearity) == (2, 0.0)  # type: ignore[attr-defined]
    assert meta.subframe_rect == (2545.0, 1.0, 2576.0, 1936.0)
    assert meta.scale_factor == 2
    assert meta.mast_az_rad == pytest.approx(math.radians(146.336), abs=1e-15)
    assert meta.mast_el_rad == pytest.approx(math.radians(-13.3397), abs=1e-15)
    assert meta.camera_position is not None and meta.camera_position.tolist() == cam.c.tolist()  # type: ignore[attr-defined]
    assert (meta.instrument, meta.sol) == ("NAVCAM_RIGHT", 731)


def test_camera_vector_is_the_linear_ray_through_the_delivered_image_centre() -> None:
    # The evidence that the model refers to the delivered 1288 x 968 image.
    need("cahvore")
    meta = parse_m2020_metadata(text_of(RIGHT), source="r.json")
    m = meta.model
    linear = CAHV(m.c, m.a, m.h, m.v, width=m.width, height=m.height)  # type: ignore[attr-defined]
    _, ray = linear.unproject([m.width / 2, m.height / 2])
    assert meta.camera_vector is not None
    assert math.degrees(math.acos(min(1.0, float(ray @ meta.camera_vector)))) < 1e-4


def test_full_frame_model_undoes_subframe_and_scale() -> None:
    need("cahvore")
    meta = parse_m2020_metadata(text_of(RIGHT), source="r.json")
    full = full_frame_model(meta, sensor_size=(5120, 3840))
    assert full.image_size == (5120, 3840)
    rng = np.random.default_rng(0)
    assert meta.camera_vector is not None
    pts = meta.model.c + rng.uniform(2, 20, (50, 1)) * (  # type: ignore[attr-defined]
        meta.camera_vector + rng.uniform(-0.3, 0.3, (50, 3))
    )
    q, q_full = meta.model.project(pts), full.project(pts)
    ok = np.isfinite(q).all(axis=1)
    assert ok.sum() > 40
    # delivered pixel u covers full-frame pixels 2544 + 2u and 2545 + 2u: centre 2544.5 + 2u
    np.testing.assert_allclose(q_full[ok], 2 * q[ok] + [2544.5, 0.5], atol=1e-6)  # px


def test_frame_rules() -> None:
    assert parse_m2020_json(text_of(cahv_doc()), source="x.json").frame == "ROVER_NAV_FRAME"
    heli = cahv_doc(instrument="HELI_NAV")
    assert parse_m2020_json(text_of(heli), source="x.json").frame is None
    named = cahv_doc(reference_coord_system_name="SITE_FRAME")
    assert parse_m2020_json(text_of(named), source="x.json").frame == "SITE_FRAME"
    none = cahv_doc(reference_coord_system_name=None)
    assert parse_m2020_json(text_of(none), source="x.json").frame is None


def test_msl_style_list_without_a_type_and_size_from_the_subframe() -> None:
    doc = cahv_doc(subframe_rect="(1,1,1280,960)", scale_factor=2)
    del doc["camera_model_type"], doc["dimension"]
    cam = parse_m2020_json(text_of(doc), source="msl.json")
    assert cam.kind == "CAHV"
    assert cam.image_size == (640, 480)


@pytest.mark.parametrize(("kind", "model_type"), [("CAHV", 0), ("CAHVOR", 0), ("CAHVORE", 1),
                                                  ("CAHVORE", 2), ("CAHVORE", 3)])  # fmt: skip
def test_format_reads_back_exactly(kind: str, model_type: int) -> None:
    rng = np.random.default_rng(30 + model_type)
    for i in range(10):
        fx, fy = rng.uniform(300, 3000, size=2)
        K = np.array(
            [[fx, 0.0, rng.uniform(300, 700)], [0.0, fy, rng.uniform(200, 500)], [0, 0, 1]]
        )
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q[:, 0] *= np.sign(np.linalg.det(q))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = q, rng.normal(size=3)
        frame = None if i % 3 == 0 else "ROVER_NAV_FRAME"
        model: Any = CAHV.from_intrinsics(K, T, width=1288, height=968, frame=frame)
        if kind != "CAHV":
            o = model.a + 0.01 * rng.normal(size=3)
            r = rng.uniform(-0.02, 0.02, size=3)
            size: dict[str, Any] = {"width": 1288, "height": 968, "frame": frame}
            if kind == "CAHVOR":
                need("cahvor")
                from rovertrack.calib.cahvor import CAHVOR

                model = CAHVOR(model.c, model.a, model.h, model.v, o / np.linalg.norm(o), r, **size)
            else:
                need("cahvore")
                from rovertrack.calib.cahvore import CAHVORE

                lin = float(rng.uniform(0, 1)) if model_type == 3 else None
                model = CAHVORE(model.c, model.a, model.h, model.v, o / np.linalg.norm(o), r,
                                rng.normal(size=3) * 1e-4, model_type=model_type,
                                linearity=lin, **size)  # fmt: skip
        again: Any = parse_m2020_json(format_m2020_json(model), source="w.json")
        assert type(again) is type(model)
        assert (again.width, again.height, again.frame) == (1288, 968, frame)
        for name in "cahvre":
            if hasattr(model, name):
                assert np.array_equal(getattr(again, name), getattr(model, name)), name
        if hasattr(model, "o"):
            assert again.o.tolist() == model.o.tolist()
        assert getattr(again, "linearity", 0) == getattr(model, "linearity", 0)
        assert getattr(again, "model_type", 0) == getattr(model, "model_type", 0)


def test_format_refuses_a_distorted_pinhole() -> None:
    pinhole = pytest.importorskip("rovertrack.calib.pinhole", reason="pinhole not there yet")
    cam = pinhole.PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=(0.1, 0, 0, 0),
                               width=640, height=480)  # fmt: skip
    with pytest.raises(CalibrationError, match="distortion"):
        format_m2020_json(cam)


LIST = "camera_model_component_list"


@pytest.mark.parametrize(
    ("doc", "pattern"),
    [
        ({k: v for k, v in cahv_doc().items() if k != LIST}, rf"j\.json: missing key '{LIST}'"),
        (cahv_doc(dimension="(640)"), r"j\.json: dimension: expected 2 numbers, got 1"),
        (cahv_doc(dimension="(640,-480)"), r"j\.json: dimension: expected a positive integer"),
        ({k: v for k, v in cahv_doc().items() if k != "dimension"}, r"missing key 'dimension'"),
        (cahv_doc(camera_model_component_list="(0,0,0);(1,0,0);(319.5,x,0);(239.5,0,500)"),
         rf"j\.json: {LIST} \(H\): expected numbers, got 'x'"),
        (cahv_doc(camera_model_component_list="(0,0,0);(1,0,0);(319.5,0);(239.5,0,500)"),
         rf"j\.json: {LIST} \(H\): expected 3 numbers, got 2"),
        (cahv_doc(camera_model_component_list="(0,0,0);(1,0,0);(5,0,0);(239.5,0,500)"),
         rf"j\.json: {LIST}: H: degenerate model"),
        (cahv_doc(camera_model_type="PSPH"), r"camera_model_type: unknown model type 'PSPH'"),
        (cahv_doc(camera_model_type="CAHVOR"), r"a CAHVOR model has 6 ';'-separated parts, got 4"),
        (cahv_doc(camera_model_component_list=7), rf"{LIST}: expected a string"),
        (cahv_doc(scale_factor=1.5, subframe_rect=[1, 1, 2, 2]), r"scale_factor: expected a pos"),
        (cahv_doc(reference_coord_system_name=3), r"reference_coord_system_name: expected"),
        (cahv_doc(mast_az="north"), r"j\.json: mast_az: expected numbers, got 'north'"),
    ],
)  # fmt: skip
def test_bad_input_names_the_file_and_the_key(doc: dict[str, Any], pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_m2020_metadata(text_of(doc), source="j.json")


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("", r"j\.json: empty file"),
        (text_of(cahv_doc())[:-20], r"j\.json: line \d+: not valid JSON"),
        ("[1, 2]", r"j\.json: expected a JSON object, got list"),
    ],
)
def test_bad_json(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationError, match=pattern):
        parse_m2020_json(text, source="j.json")


def test_bad_cahvore_type() -> None:
    doc = dict(RIGHT, camera_model_component_list=RIGHT[LIST].replace(";2;0.0", ";5;0.0"))
    with pytest.raises(CalibrationError, match=rf"{LIST} \(type\): unknown CAHVORE type '5'"):
        parse_m2020_json(text_of(doc), source="j.json")


def test_looks_like() -> None:
    assert looks_like_m2020_json(text_of(RIGHT))
    assert not looks_like_m2020_json('{"camera_matrix": 1}')
    assert not looks_like_m2020_json("C = 0 0 0")
