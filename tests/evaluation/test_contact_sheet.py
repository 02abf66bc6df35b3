"""Tests of rovertrack.evaluation.contact_sheet: the display stretch and the sheet's layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import TraverseWriter, open_traverse
from rovertrack.evaluation.contact_sheet import contact_sheet, display_stretch
from rovertrack.sim.rover import default_rig

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
MSL = REAL / "msl" / "NRB_701383954RAS_F0933408NCAM00200M1.IMG"


def _dim_12bit(shape: tuple[int, int] = (48, 64), seed: int = 0) -> np.ndarray:
    """Counts like the MSL Navcam product: 35..793 of 4095, skewed, a few highlights."""
    rng = np.random.default_rng(seed)
    img = 35.0 + rng.gamma(2.0, 50.0, size=shape)
    img.flat[:: max(img.size // 50, 1)] = 793.0
    return np.clip(img, 35, 793).astype(np.uint16)


def test_a_dim_12_bit_image_gets_the_full_range() -> None:
    counts = _dim_12bit((200, 300))
    out = display_stretch(counts / 4095.0)  # as Traverse.image gives it
    assert out.dtype == np.uint8 and out.shape == counts.shape
    lo, hi = np.percentile(out, [0.5, 99.5])
    assert out.min() == 0 and out.max() == 255
    assert lo <= 1 and hi >= 254
    assert abs(float(np.median(out)) - 128.0) <= 2.0  # median at mid-grey
    # The stretch does not depend on the units: raw counts give the same picture.
    np.testing.assert_array_equal(display_stretch(counts), out)


def test_stretch_keeps_order_and_never_darkens() -> None:
    rng = np.random.default_rng(1)
    bright = rng.uniform(0.6, 1.0, size=(50, 50)) ** 0.2  # median above mid-grey
    out = display_stretch(bright)
    x = (bright - np.percentile(bright, 0.5)) / np.ptp(np.percentile(bright, [0.5, 99.5]))
    np.testing.assert_allclose(out, np.round(255 * np.clip(x, 0, 1)), atol=1)  # gamma 1: linear
    order = np.argsort(bright, axis=None)
    assert np.all(np.diff(out.ravel()[order].astype(int)) >= 0)


def test_stretch_of_degenerate_images() -> None:
    assert not display_stretch(np.full((4, 5), 0.3)).any()
    assert not display_stretch(np.full((4, 5), np.nan)).any()
    img = np.linspace(0.0, 1.0, 20).reshape(4, 5)
    img[0, 0] = np.nan
    out = display_stretch(img)
    assert out[0, 0] == 0 and out.max() == 255


@pytest.fixture
def dim_traverse(tmp_path: Path) -> Path:
    rig = default_rig(mast_size=(64, 48), haz_size=(64, 48))
    with TraverseWriter(tmp_path / "dim", rig, name="dim", image_bits=12) as w:
        for frame in range(2):
            for cam in ("mast_left", "mast_right"):
                w.add_capture(
                    time_ns=frame, frame=frame, stop=0, stage="panorama", camera=cam,
                    image=_dim_12bit(seed=frame), T_world_from_rover_est=np.eye(4),
                    pan_measured_rad=0.0, tilt_measured_rad=-0.3,
                    target_pixel_true=(30.0, 20.0), target_visibility="visible",
                )  # fmt: skip
    return tmp_path / "dim"


def test_contact_sheet_of_dim_images(dim_traverse: Path) -> None:
    with open_traverse(dim_traverse) as tr:
        sheet = contact_sheet(tr, columns=6, thumb_px=64)
    # Two left images: one row of two cells (not six), 4 px apart.
    assert sheet.shape == (64, 2 * 64 + 4, 3)
    cell = sheet[20:48, :64].astype(int)  # below the label, the image's 48 rows
    grey = cell[(cell[..., 0] == cell[..., 1]) & (cell[..., 1] == cell[..., 2])][:, 0]
    assert np.percentile(grey, 1) < 20 and np.percentile(grey, 99) > 235
    assert 100 < np.median(grey) < 156
    green = (cell[..., 1] > 180) & (cell[..., 0] < 120) & (cell[..., 2] < 120)
    assert green.any()  # the target's marker


@pytest.mark.skipif(not MSL.exists(), reason="../shared/data/real is absent")
def test_contact_sheet_of_the_real_msl_product(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(cli, ["import", "pds3", str(tmp_path / "t"), str(MSL)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["contact-sheet", str(tmp_path / "t"), str(tmp_path / "cs.png")])
    assert res.exit_code == 0, res.output
    import cv2

    sheet = cv2.imread(str(tmp_path / "cs.png"), cv2.IMREAD_GRAYSCALE)
    assert sheet is not None and sheet.shape == (256, 256)  # one image, one cell
    body = sheet[20:]
    assert np.percentile(body, 1) < 50 and np.percentile(body, 99) > 200
    assert 100 < np.median(body) < 156  # was 54 with a linear 1-99.5 % stretch
