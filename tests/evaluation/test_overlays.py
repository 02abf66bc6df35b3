"""Tests of rovertrack.evaluation.overlays: each element lands where the row says."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rovertrack.evaluation.display import display_stretch
from rovertrack.evaluation.overlays import draw_overlay

YELLOW, GREEN, CYAN = (0, 220, 255), (60, 220, 60), (255, 220, 0)


def _row(**kw: Any) -> dict[str, Any]:
    nan = math.nan
    row = dict(
        frame=4, camera="mast_left", stage="approach", stop=4, status="tracked", reason="",
        u_pred=300.0, v_pred=200.0, search_half_u=40.0, search_half_v=30.0,
        ncc_u=nan, ncc_v=nan, u=310.0, v=205.0, u_true=330.0, v_true=260.0, err_px=1.0,
        score=0.9, template_half_px=10.0,
        warp_00=1.0, warp_01=0.0, warp_02=310.0, warp_10=0.0, warp_11=1.0, warp_12=205.0,
    )  # fmt: skip
    row.update(kw)
    return row


def _near(img: np.ndarray, u: float, v: float, colour: tuple[int, int, int], r: int = 2) -> bool:
    patch = img[int(v) - r : int(v) + r + 1, int(u) - r : int(u) + r + 1].reshape(-1, 3)
    return bool(np.any(np.all(np.abs(patch.astype(int) - colour) < 40, axis=1)))


def test_elements_are_drawn_at_their_pixels() -> None:
    rng = np.random.default_rng(0)
    image = rng.uniform(0.0, 0.02, (600, 640)).astype(np.float32)  # dark 12-bit-like data
    img = draw_overlay(image, _row())
    assert img.shape == (600, 640, 3) and img.dtype == np.uint8
    assert _near(img, 300 - 40, 200, YELLOW) and _near(img, 300, 200 + 30, YELLOW)  # window
    assert _near(img, 310 + 10, 205, CYAN) and _near(img, 310, 205 - 10, CYAN)  # template
    assert _near(img, 330 + 9, 260, GREEN)  # truth circle, radius 9 px
    assert not _near(img, 500, 400, YELLOW, r=20)
    # Stretched for view: the dark image fills the 8-bit range.
    assert img[300:500, 50:250].mean() > 60


def test_rotated_warp_and_covariance_ellipse() -> None:
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    row = _row(warp_00=c, warp_01=-s, warp_10=s, warp_11=c, template_half_px=20.0)
    img = draw_overlay(np.zeros((600, 640)), row)
    d = 20.0 * math.sqrt(2.0)  # corners of the rotated square lie on the axes
    assert _near(img, 310 + d, 205, CYAN) and _near(img, 310, 205 + d, CYAN)
    cov = draw_overlay(np.zeros((600, 640)), _row(pred_cov_uu=100.0, pred_cov_uv=0.0,
                                                  pred_cov_vv=4.0))  # fmt: skip
    a = math.sqrt(-2 * math.log(0.05)) * 10.0  # 95 % semi-axis along u
    assert _near(cov, 300 + a, 200, YELLOW)


def test_small_images_are_enlarged_and_missing_ones_get_a_placeholder() -> None:
    img = draw_overlay(np.zeros((256, 256)), _row(u_pred=100.0, v_pred=100.0, search_half_u=20,
                                                  search_half_v=20))  # fmt: skip
    assert img.shape == (512, 512, 3)
    assert _near(img, (100 - 20 + 0.5) * 2 - 0.5, (100 + 0.5) * 2 - 0.5, YELLOW)
    row = _row(status="missing_image", reason="missing_image:images/mast_left/000004.png: gone",
               u=math.nan, v=math.nan)  # fmt: skip
    ph = draw_overlay(None, row, shape=(300, 400))
    assert ph.shape == (300, 400, 3)  # 512 // 400 = 1: not enlarged
    red = np.all(np.abs(ph[:80].astype(int) - (60, 60, 255)) < 40, axis=2)
    assert red.sum() > 50  # the status and the reason naming the file, in red


def test_stretch_ignores_non_finite_pixels() -> None:
    a = np.array([[0.0, 0.5], [1.0, np.nan]])
    row = _row(u_pred=0.0, v_pred=0.0, u=0.0, v=0.0, u_true=1.0, v_true=1.0)
    img = draw_overlay(a, row, min_size_px=2)  # not enlarged, annotations over everything
    assert img.shape == (2, 2, 3) and img.dtype == np.uint8
    assert display_stretch(np.full((3, 3), np.nan)).max() == 0


def test_a_dim_12_bit_image_is_drawn_with_the_full_range() -> None:
    # Counts like the MSL Navcam product (35..793 of 4095, median ~130, a few highlights), in
    # [0, 1] as Traverse.image gives them.
    rng = np.random.default_rng(3)
    counts = np.clip(35.0 + rng.gamma(2.0, 50.0, size=(600, 640)), 35, 793)
    counts.flat[::500] = 793.0
    image = counts / 4095.0
    out = draw_overlay(image, _row())
    assert out.shape == (600, 640, 3)  # 512 // 640 = 0: not enlarged
    # Away from the annotations (around u 300-330, v 200-260) and the captions the picture is
    # the shared display stretch itself: the full range, the median at mid-grey.
    patch = out[300:450, 400:620]
    assert np.all(patch[..., 0] == patch[..., 1]) and np.all(patch[..., 1] == patch[..., 2])
    np.testing.assert_array_equal(patch[..., 0], display_stretch(image)[300:450, 400:620])
    grey = patch[..., 0]
    assert grey.min() <= 2 and grey.max() >= 253
    assert abs(float(np.median(grey)) - 128.0) <= 8.0
