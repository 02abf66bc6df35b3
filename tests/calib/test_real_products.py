"""read_camera_model on the real flight products of shared/data/real.

The expected numbers are copied from the products' label text. O is compared after
normalisation: the CAHVOR / CAHVORE models store a unit O, and the labels' O are not unit
vectors (|O| - 1 is 8e-6 for the Mars 2020 left Navcam, 4.3e-4 for the InSight IDC).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.formats.m2020_json import parse_m2020_metadata
from rovertrack.calib.formats.pds3 import (
    articulation_state,
    coordinate_system,
    parse_pds3_label,
)
from rovertrack.calib.io import read_camera_model

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"

pytestmark = [
    pytest.mark.real_data,
    pytest.mark.skipif(not REAL.exists(), reason=f"real products not present at {REAL}"),
]

MSL = REAL / "msl" / "NRB_701383954RAS_F0933408NCAM00200M1.IMG"
INSIGHT = REAL / "insight" / "D001L0040_600081076EDR_F0002_0010M2.VIC"
M2020 = REAL / "m2020"
M2020_LEFT = M2020 / "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01.png"
M2020_RIGHT = M2020 / "NRF_0731_0731848568_991ECM_N0361610NCAM12731_04_195J01.png"


def metadata(png: Path) -> Path:
    return png.with_name(png.stem + "-metadata.json")


def need(module: str) -> None:
    pytest.importorskip(f"rovertrack.calib.{module}", reason=f"{module} not there yet")


def check(model: Any, expected: dict[str, tuple[float, ...]]) -> None:
    for key, value in expected.items():
        got = getattr(model, key.lower())
        assert got.tolist() == list(value), key  # exactly the label's numbers, O included


def test_msl_navcam_img() -> None:
    need("cahvor")
    model = read_camera_model(MSL)
    assert model.kind == "CAHVOR"
    assert model.image_size == (1024, 1024)
    assert model.frame == "ROVER_NAV_FRAME"
    check(
        model,
        {
            "C": (0.953083, 0.737269, -1.83989),
            "A": (0.61802, -0.158336, 0.770042),
            "H": (622.069, 1100.35, 388.444),
            "V": (-588.816, 157.005, 1176.66),
            "O": (0.615108, -0.158211, 0.772395),
            "R": (1.35787e-05, 0.00183074, -0.0057552),
        },
    )


def test_msl_rover_pose_and_mast_angles() -> None:
    data = MSL.read_bytes()[: 2048 * 25].decode("latin-1")
    label = parse_pds3_label(data, source=str(MSL))
    rover = coordinate_system(label, source=str(MSL))
    assert (rover.name, rover.reference_name) == ("ROVER_NAV_FRAME", "SITE_FRAME")
    assert rover.origin_offset.tolist() == [151.271, -156.017, 22.3253]
    assert rover.q_wxyz.tolist() == [0.253042, -0.103611, -0.00167164, 0.96189]
    site = coordinate_system(label, "SITE_COORDINATE_SYSTEM", source=str(MSL))
    np.testing.assert_array_equal(site.T_reference_from_frame()[:3, :3], np.eye(3))
    rsm = articulation_state(label, source=str(MSL))
    assert rsm.device_id == "RSM"
    assert rsm.angles_rad["AZIMUTH-MEASURED"] == 2.91281
    assert rsm.angles_rad["ELEVATION-MEASURED"] == 0.715421
    assert len(rsm.angles_rad) == 8


def test_insight_idc_vic() -> None:
    need("cahvor")
    model = read_camera_model(INSIGHT)
    assert model.kind == "CAHVOR"
    assert model.image_size == (1024, 1024)
    assert model.frame == "LANDER_FRAME"
    check(
        model,
        {
            "C": (0.960073, 0.0711001, -0.238974),
            "A": (0.522497, -0.0579936, 0.850161),
            "H": (420.428, 1191.28, 423.366),
            "V": (-768.547, 106.531, 1084.65),
            "O": (0.544376, -0.0140342, 0.838211),
            "R": (0.002547, 0.003112, 0.00663),
        },
    )


# The Mars 2020 JSON does not name a frame: the rover navigation frame (see m2020_json).
@pytest.mark.parametrize(
    ("path", "expected"),
    [
        (
            M2020_LEFT,
            {
                "C": (0.950849, 0.349753, -1.89429),
                "A": (0.824195, 0.0290508, 0.565575),
                "H": (2041.2, 3032.24, 1457.62),
                "V": (-71.0941, 9.0217, 3538.0),
                "O": (0.824089, 0.0304646, 0.565654),
                "R": (0.000001736, 0.0501396, -0.0171254),
                "E": (-0.000000008, 0.00000001, -0.000000029),
            },
        ),
        (
            M2020_RIGHT,
            {
                "C": (0.57409, 0.460145, -1.94506),
                "A": (-0.811535, 0.532626, 0.240282),
                "H": (-824.337, -1223.95, 0.351512),
                "V": (-496.164, 321.169, 1666.04),
                "O": (-0.811482, 0.533042, 0.23954),
                "R": (0.000000424, 0.0517186, -0.0187155),
                "E": (0.000000012, 0.00000003, -0.000000003),
            },
        ),
    ],
    ids=["left", "right"],
)
def test_m2020_navcam_json(path: Path, expected: dict[str, tuple[float, ...]]) -> None:
    need("cahvore")
    model = read_camera_model(metadata(path))
    assert model.kind == "CAHVORE"
    assert (model.model_type, model.linearity) == (2, 0.0)  # type: ignore[attr-defined]
    assert model.image_size == (1288, 968)  # the delivered PNG, not the 5120 x 3840 sensor
    assert model.frame == "ROVER_NAV_FRAME"
    check(model, expected)


@pytest.mark.parametrize("png", [M2020_LEFT, M2020_RIGHT], ids=["left", "right"])
def test_m2020_model_pixels_are_the_delivered_image(png: Path) -> None:
    # camera_vector is the linear model's ray through the delivered image's centre.
    meta = parse_m2020_metadata(metadata(png).read_text(), source=str(metadata(png)))
    m: Any = meta.model
    if png.exists():  # the PNG's IHDR: width and height, big-endian, at bytes 16..24
        head = png.read_bytes()[:24]
        assert (int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")) == (
            m.width,
            m.height,
        )
    linear = CAHV(m.c, m.a, m.h, m.v, width=m.width, height=m.height)
    assert meta.camera_vector is not None
    _, centre = linear.unproject([m.width / 2, m.height / 2])
    assert math.degrees(math.acos(min(1.0, float(centre @ meta.camera_vector)))) < 1e-4
    _, sensor_centre = linear.unproject([2560.0, 1920.0])  # if it were the full frame
    assert math.degrees(math.acos(float(sensor_centre @ meta.camera_vector))) > 30
