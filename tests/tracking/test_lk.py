"""Tests of rovertrack.tracking.lk: affine Lucas-Kanade against warps applied by cv2.warpAffine.

The second image is ``cv2.warpAffine(first, M)``, so ``second(M p) = first(p)`` (OpenCV's pixel
centres are at integers, as ours); a template centred on ``c`` of the first image then has the
true warp ``W(x) = M_A x + M(c)``. Errors are the largest displacement of a template corner
between the estimated and the true warp, level-0 pixels.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pytest
import skimage.data

from rovertrack.errors import ShapeError
from rovertrack.tracking.lk import AffineTemplate, LKResult, make_template, track_affine
from rovertrack.tracking.pyramid import build_pyramid, to_level

SIZE = (512, 512)


def _lk_available() -> bool:
    from rovertrack.tracking import _lk_jit

    return bool(_lk_jit.AVAILABLE)


def texture(name: str = "gravel") -> np.ndarray:
    return np.asarray(getattr(skimage.data, name)(), dtype=np.float32) / 255.0


def noisy(img: np.ndarray, rng: np.random.Generator, sigma: float = 0.002) -> np.ndarray:
    return (img + rng.normal(0.0, sigma, img.shape)).astype(np.float32)


def affine_about(
    c: np.ndarray, rot_deg: float, scale: float, shear: float, t: np.ndarray
) -> np.ndarray:
    """M (2, 3) rotating, scaling and shearing about pixel c, then translating by t."""
    a = np.deg2rad(rot_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    A = scale * R @ np.array([[1.0, shear], [0.0, 1.0]])
    return np.column_stack([A, c + t - A @ c])


def true_warp(M: np.ndarray, c: np.ndarray) -> np.ndarray:
    return np.column_stack([M[:, :2], M[:, :2] @ c + M[:, 2]])


def corner_error(warp: np.ndarray, truth: np.ndarray, half: int) -> float:
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], float)
    d = corners @ (warp[:, :2] - truth[:, :2]).T + (warp[:, 2] - truth[:, 2])
    return float(np.linalg.norm(d, axis=1).max())


def warp_image(img: np.ndarray, M: np.ndarray) -> np.ndarray:
    return cv2.warpAffine(img, M, img.shape[::-1], flags=cv2.INTER_CUBIC)


def start(c: np.ndarray, scale: float = 1.0) -> np.ndarray:
    return np.column_stack([scale * np.eye(2), c])


# --------------------------------------------------------------------------- the template
def test_template_levels_and_sizes():
    rng = np.random.default_rng(0)
    img = noisy(texture(), rng)
    T = make_template(img, (250.3, 240.8), 20, levels=3)
    assert isinstance(T, AffineTemplate)
    assert T.levels == 3 and T.half_sizes == (20, 10, 5) and all(T.usable)
    assert make_template(img, (250.0, 240.0), 10, levels=3).half_sizes == (10, 5, 4)
    assert T.patch(1).shape == (21, 21) and T.valid(2).shape == (11, 11)
    np.testing.assert_allclose(T.centre, [250.3, 240.8])


def test_template_is_the_original_pixels_of_each_level():
    """The crop's pyramid equals the full one; the patch is the pixels nearest the centre."""
    rng = np.random.default_rng(1)
    img = noisy(texture(), rng)
    c = np.array([301.7, 188.2])
    T = make_template(img, c, 12, levels=3)
    pyr, _ = build_pyramid(img, 3)
    for k, h in enumerate(T.half_sizes):
        u, v = np.round(to_level(c, k)).astype(int)
        np.testing.assert_allclose(
            T.patch(k), pyr[k][v - h : v + h + 1, u - h : u + h + 1], atol=1e-6
        )


def test_template_at_the_border_masks_outside_pixels():
    rng = np.random.default_rng(2)
    img = noisy(texture(), rng)
    T = make_template(img, (3.0, 200.0), 10, levels=2)
    valid = T.valid(0)
    assert not valid[:, :8].any() and valid[:, 9:].all()  # columns -7..1 lack a neighbour
    assert np.isnan(T.patch(0)[0, 0])


def test_template_bad_inputs():
    img = np.zeros((50, 50), np.float32)
    with pytest.raises(ShapeError, match="outside the 50x50 image"):
        make_template(img, (60.0, 10.0), 5)
    with pytest.raises(ShapeError, match="centre"):
        make_template(img, (np.nan, 10.0), 5)
    with pytest.raises(ValueError, match="half_size"):
        make_template(img, (10.0, 10.0), 0)
    with pytest.raises(ValueError, match="levels"):
        make_template(img, (10.0, 10.0), 5, levels=0)
    with pytest.raises(ShapeError, match="mask"):
        make_template(img, (10.0, 10.0), 5, mask=np.ones((5, 5), bool))


# --------------------------------------------------------------------------- tracking
@pytest.mark.parametrize(
    ("name", "tolerance_px"),
    # moon: smooth and of low contrast, its precision is limited by the noise
    [("gravel", 0.05), ("grass", 0.05), ("moon", 0.15)],
)
def test_recovers_a_known_affine_warp(name, tolerance_px):
    """3 deg rotation, 5 % scale, 2 % shear, up to 3 px translation: within 0.05 px."""
    rng = np.random.default_rng(3)
    tex = texture(name)
    errors = []
    for _ in range(4):
        c = rng.uniform(180.0, 330.0, 2)
        t = rng.uniform(-1.0, 1.0, 2)
        t *= rng.uniform(1.0, 3.0) / np.linalg.norm(t)
        M = affine_about(c, rng.choice([-3.0, 3.0]), 1.05, 0.02, t)
        first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
        T = make_template(first, c, 15, levels=3)
        pyr, _ = build_pyramid(second, 3)
        # step_limit 2: at level 2 the affine part alone moves the corners ~0.5 px
        res = track_affine(T, pyr, start(c), step_limit_px=2.0)
        assert isinstance(res, LKResult) and res.status == "ok", res.reason
        errors.append(corner_error(res.warp, true_warp(M, c), 15))
        # residual: the noise and two bicubic resamplings of fine texture
        assert res.zncc > 0.95 and res.rms < 0.03
    assert max(errors) < tolerance_px


def test_default_step_limit_from_a_one_pixel_start():
    rng = np.random.default_rng(4)
    tex = texture()
    c = np.array([260.4, 250.9])
    M = affine_about(c, 1.0, 1.03, 0.0, np.array([0.8, -0.5]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    T = make_template(first, c, 20, levels=3)
    pyr, _ = build_pyramid(second, 3)
    res = track_affine(T, pyr, start(c, 1.03))
    assert res.ok
    assert corner_error(res.warp, true_warp(M, c), 20) < 0.05  # px
    assert np.allclose(res.pixel, res.warp[:, 2])


def test_translation_only():
    rng = np.random.default_rng(5)
    tex = texture()
    c = np.array([240.0, 270.0])
    M = affine_about(c, 0.0, 1.0, 0.0, np.array([1.7, -2.2]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    T = make_template(first, c, 15, levels=3)
    pyr, _ = build_pyramid(second, 3)
    res = track_affine(T, pyr, start(c), affine=False, step_limit_px=2.0)
    assert res.ok
    np.testing.assert_array_equal(res.warp[:, :2], np.eye(2))
    np.testing.assert_allclose(res.pixel, c + np.array([1.7, -2.2]), atol=0.03)  # px


def test_illumination_change_still_converges():
    """gain 1.3 and bias 0.1 on the new image."""
    rng = np.random.default_rng(6)
    tex = 0.6 * texture()  # so that 1.3 * 0.6 + 0.1 stays below 1
    c = np.array([250.0, 230.0])
    M = affine_about(c, 2.0, 1.04, 0.01, np.array([1.5, 1.0]))
    first = noisy(tex, rng)
    second = noisy(1.3 * warp_image(tex, M) + 0.1, rng)
    T = make_template(first, c, 15, levels=3)
    pyr, _ = build_pyramid(second, 3)
    res = track_affine(T, pyr, start(c), step_limit_px=2.0)
    assert res.ok, res.reason
    assert corner_error(res.warp, true_warp(M, c), 15) < 0.05  # px
    assert res.zncc > 0.99


def test_masked_pixels_are_ignored():
    """An occluder over a quarter of the target in the new image, masked: still within 0.05 px."""
    rng = np.random.default_rng(7)
    tex = texture()
    c = np.array([256.0, 256.0])
    M = affine_about(c, 2.0, 1.03, 0.0, np.array([1.2, -0.9]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    truth = true_warp(M, c)
    u, v = truth[:, 2].astype(int)
    mask = np.ones(second.shape, bool)
    mask[v - 25 : v, u - 25 : u] = False
    a, b = second.copy(), second.copy()
    a[~mask] = 1.0
    b[~mask] = rng.random(int((~mask).sum()))
    T = make_template(first, c, 20, levels=3)
    pa, ma = build_pyramid(a, 3, mask=mask)
    pb, mb = build_pyramid(b, 3, mask=mask)
    ra = track_affine(T, pa, start(c), masks=ma, step_limit_px=2.0)
    rb = track_affine(T, pb, start(c), masks=mb, step_limit_px=2.0)
    assert ra.ok and rb.ok
    assert corner_error(ra.warp, truth, 20) < 0.05  # px
    np.testing.assert_allclose(ra.warp, rb.warp, atol=1e-9)  # what is masked does not matter
    blind = track_affine(T, pa, start(c), step_limit_px=2.0)
    assert not (blind.ok and corner_error(blind.warp, truth, 20) < 0.05)


def test_template_mask_is_ignored():
    rng = np.random.default_rng(8)
    tex = texture()
    c = np.array([230.0, 280.0])
    M = affine_about(c, -2.0, 0.97, 0.01, np.array([-1.0, 1.4]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    mask = np.ones(first.shape, bool)
    mask[280:300, 230:250] = False  # a quarter of the template
    a, b = first.copy(), first.copy()
    a[~mask], b[~mask] = 0.0, 1.0
    Ta = make_template(a, c, 20, levels=3, mask=mask)
    Tb = make_template(b, c, 20, levels=3, mask=mask)
    pyr, _ = build_pyramid(second, 3)
    ra = track_affine(Ta, pyr, start(c), step_limit_px=2.0)
    rb = track_affine(Tb, pyr, start(c), step_limit_px=2.0)
    assert ra.ok and corner_error(ra.warp, true_warp(M, c), 20) < 0.05  # px
    np.testing.assert_allclose(ra.warp, rb.warp, atol=1e-9)


def test_step_limit_keeps_the_previous_estimate():
    """A single level, 3 px from the truth: the update would exceed 1 px and is discarded."""
    rng = np.random.default_rng(9)
    tex = texture()
    c = np.array([250.0, 250.0])
    M = affine_about(c, 0.0, 1.0, 0.0, np.array([3.0, 0.0]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    T = make_template(first, c, 15, levels=1)
    pyr, _ = build_pyramid(second, 1)
    w0 = start(c)
    limited = track_affine(T, pyr, w0, step_limit_px=1.0)
    assert limited.status == "step_limit" and "level 0" in limited.reason
    assert limited.limited_levels == (0,)
    np.testing.assert_array_equal(limited.warp, w0)
    free = track_affine(T, pyr, w0, step_limit_px=5.0)
    assert free.ok and corner_error(free.warp, true_warp(M, c), 15) < 0.05  # px


def test_step_limit_per_level():
    """3 levels, 6 px off: every level would move more than its 1 px and keeps its start."""
    rng = np.random.default_rng(10)
    tex = texture()
    c = np.array([250.0, 250.0])
    M = affine_about(c, 0.0, 1.0, 0.0, np.array([6.0, 0.0]))
    first, second = noisy(tex, rng), noisy(warp_image(tex, M), rng)
    T = make_template(first, c, 15, levels=3)
    pyr, _ = build_pyramid(second, 3)
    res = track_affine(T, pyr, start(c))
    assert res.status == "step_limit"
    assert all(f"level {k}" in res.reason for k in (0, 1, 2))
    assert sorted(res.limited_levels) == [0, 1, 2]
    np.testing.assert_array_equal(res.warp, start(c))
    # level 2 absorbs the 6 px (1.5 px there) with a limit of 2; finer levels refine it
    ok = track_affine(T, pyr, start(c), step_limit_px=2.0)
    assert ok.ok and corner_error(ok.warp, true_warp(M, c), 15) < 0.05  # px


def _relief_pair(kappa: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A second image whose patch around ``c`` moved by ``t`` plus a non-affine field.

    ``first(y) = second(y + t + d(y - c))`` with ``d(x) = kappa (0, |x|^2)`` (a bowl: what a
    patch's relief does between two views): the template at ``c`` of ``first`` is found at
    ``c + t + x + d(x)`` of ``second``, and ``d(0) = 0``.
    """
    rng = np.random.default_rng(12)
    second = noisy(texture(), rng)
    c = np.array([250.3, 249.6])
    t = np.array([3.2, -1.7])
    H, W = second.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    r2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
    mx = (xx + t[0]).astype(np.float32)
    my = (yy + t[1] + kappa * r2).astype(np.float32)
    first = cv2.remap(second, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return first, second, c, t


def test_offsets_follow_a_non_affine_motion():
    """The relief's offsets remove the bias a non-affine motion gives a translation-only fit."""
    kappa = 0.01
    first, second, c, t = _relief_pair(kappa)
    T = make_template(first, c, 6, levels=1)
    pyr, _ = build_pyramid(second, 1)
    lv = T._levels[0]
    x = np.stack([lv.grid_u, lv.grid_v], axis=-1).astype(np.float64)
    d = np.stack([np.zeros(len(x)), kappa * (x**2).sum(axis=1)], axis=-1)
    w0 = start(c + t)
    plain = track_affine(T, pyr, w0, affine=False, step_limit_px=2.0)
    followed = track_affine(T, pyr, w0, affine=False, step_limit_px=2.0, offsets=d)
    assert plain.ok and followed.ok
    # The bowl's mean over the 13x13 template is 0.28 px: the plain fit lands about there.
    assert 0.15 < float(plain.pixel[1] - (c + t)[1]) < 0.45
    assert float(np.hypot(*(followed.pixel - (c + t)))) < 0.05  # px
    assert followed.zncc > plain.zncc
    with pytest.raises(ShapeError, match="offsets"):
        track_affine(T, pyr, w0, offsets=d[:-1])


def _two_surfaces(
    rng: np.random.Generator, rim_px: float, front: np.ndarray, back: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rock's face (columns left of ``rim_px`` past the centre) over the ground behind it:
    the second image moves the face by ``front`` and the ground by ``back`` (parallax), the
    rim with the face. Returns (first, second, centre)."""
    face = texture("gravel")
    ground = 0.8 * np.asarray(texture("grass"), dtype=np.float32)[: face.shape[0], : face.shape[1]]
    c = np.array([256.0, 256.0])
    cols = np.arange(face.shape[1], dtype=np.float64)[None, :]

    def shifted(img: np.ndarray, d: np.ndarray) -> np.ndarray:
        return warp_image(img, np.array([[1.0, 0.0, d[0]], [0.0, 1.0, d[1]]]))

    first = np.where(cols < c[0] + rim_px, face, ground).astype(np.float32)
    second = np.where(
        cols < c[0] + rim_px + front[0], shifted(face, front), shifted(ground, back)
    ).astype(np.float32)
    return noisy(first, rng), noisy(second, rng), c


@pytest.mark.parametrize("rim_px", [5.0, 6.0])
def test_robust_follows_the_surface_most_pixels_are_on(rim_px: float) -> None:
    """A 21x21 template a quarter or a fifth of whose pixels lie on the ground behind a rim,
    which moves 1.8 px against the face: least squares lands between the two motions (0.46
    and 0.24 px from the face's), the biweight near the face's (0.06 and 0.02 px: the ground
    pixels of weak gradient keep their weight). Translation only: an affine warp bends to fit
    both surfaces (lk.py's docstring)."""
    rng = np.random.default_rng(3)
    front, back = np.array([0.6, 0.3]), np.array([-1.2, 0.6])
    first, second, c = _two_surfaces(rng, rim_px, front, back)
    T = make_template(first, c, 10, levels=2)
    pyr, masks = build_pyramid(second, 2)
    truth = c + front
    plain = track_affine(T, pyr, start(c), masks=masks, affine=False)
    robust = track_affine(T, pyr, start(c), masks=masks, affine=False, robust=4.685)
    assert plain.ok and robust.ok
    assert np.linalg.norm(plain.pixel - truth) > 0.2
    assert np.linalg.norm(robust.pixel - truth) < 0.08


@pytest.mark.parametrize("rim_px", [5.0, 6.0])
def test_robust_moves_on_from_the_least_squares_answer(rim_px: float) -> None:
    """Started where least squares converged (its first step, unweighted, is then tiny), a
    robust level still goes on to the biweight's answer: it converges only on a weighted
    step."""
    rng = np.random.default_rng(3)
    front, back = np.array([0.6, 0.3]), np.array([-1.2, 0.6])
    first, second, c = _two_surfaces(rng, rim_px, front, back)
    pyr, masks = build_pyramid(second, 2)
    plain = track_affine(make_template(first, c, 10, levels=2), pyr, start(c), masks=masks,
                         affine=False)  # fmt: skip
    T = make_template(first, c, 10, levels=1)
    again = track_affine(T, pyr[:1], plain.warp, masks=masks[:1], affine=False)
    robust = track_affine(T, pyr[:1], plain.warp, masks=masks[:1], affine=False, robust=4.685)
    assert again.ok and again.iterations == 1
    assert robust.ok and robust.iterations > 1
    assert np.linalg.norm(robust.pixel - (c + front)) < 0.08
    assert np.linalg.norm(plain.pixel - (c + front)) > 0.2


def test_robust_recovers_a_known_affine_warp_as_least_squares_does() -> None:
    """Without outliers the biweight changes nothing that matters: the known warp within
    0.05 px, as least squares."""
    rng = np.random.default_rng(5)
    img = noisy(texture(), rng)
    c = np.array([256.3, 250.6])
    M = affine_about(c, 2.0, 1.05, 0.02, np.array([0.7, -0.4]))
    pyr, masks = build_pyramid(noisy(warp_image(img, M), rng), 2)
    T = make_template(img, c, 10, levels=2)
    res = track_affine(T, pyr, start(c), masks=masks, robust=4.685)
    assert res.ok
    assert corner_error(res.warp, true_warp(M, c), 10) < 0.05


def test_robust_bad_values() -> None:
    img = texture()
    T = make_template(img, np.array([256.0, 256.0]), 6, levels=1)
    pyr, _ = build_pyramid(img, 1)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="robust"):
            track_affine(T, pyr, start(np.array([256.0, 256.0])), robust=bad)


def test_template_without_pixels():
    tex = texture()
    T = make_template(tex, np.array([200.0, 200.0]), 6, levels=2)
    n = T._levels[0].valid.size
    drop = np.zeros(n, dtype=bool)
    drop[: n // 4] = True
    fewer = T.without(drop)
    assert fewer.levels == 1 and fewer.usable == (True,)
    assert int(fewer.valid(0).sum()) == int(T.valid(0).sum()) - n // 4
    assert not T.without(np.arange(n) < 0.6 * n).usable[0]  # under half the pixels left
    pyr, _ = build_pyramid(tex, 1)
    assert track_affine(fewer, pyr, start(np.array([200.4, 199.7]))).ok
    with pytest.raises(ShapeError, match="drop"):
        T.without(drop[:-1])


def test_failures_are_values():
    rng = np.random.default_rng(11)
    img = noisy(texture(), rng)
    pyr, masks = build_pyramid(img, 3)
    T = make_template(img, (200.0, 200.0), 15, levels=3)

    out = track_affine(T, pyr, start(np.array([-30.0, 200.0])))
    assert out.status == "outside_image" and not out.ok
    np.testing.assert_array_equal(out.warp, start(np.array([-30.0, 200.0])))

    masked = [np.zeros_like(m) for m in masks]
    res = track_affine(T, pyr, start(np.array([200.0, 200.0])), masks=masked)
    assert res.status == "outside_image" and "masked" in res.reason

    flat_img = np.full((200, 200), 0.4, np.float32)
    flat = make_template(flat_img, (100.0, 100.0), 10, levels=2)
    assert not any(flat.usable)
    fp, _ = build_pyramid(flat_img, 2)
    res = track_affine(flat, fp, start(np.array([100.0, 100.0])))
    assert res.status == "singular" and "texture" in res.reason
    assert np.isnan(res.rms) and np.isnan(res.zncc)


def test_diverges_on_an_unrelated_image():
    """Matching gravel into smooth noise with no step limit ends in a failure value."""
    rng = np.random.default_rng(12)
    T = make_template(noisy(texture(), rng), (256.0, 256.0), 15, levels=3)
    other = cv2.GaussianBlur(rng.random(SIZE).astype(np.float32), (0, 0), 6.0)
    pyr, _ = build_pyramid(other, 3)
    res = track_affine(T, pyr, start(np.array([256.0, 256.0])), step_limit_px=1e9)
    assert res.status in ("diverged", "outside_image", "ok")
    if res.ok:  # it converged somewhere: then it does not look like the template
        assert res.zncc < 0.5


def test_bad_inputs():
    rng = np.random.default_rng(13)
    img = noisy(texture(), rng)
    T = make_template(img, (200.0, 200.0), 10, levels=3)
    pyr, masks = build_pyramid(img, 3)
    w0 = start(np.array([200.0, 200.0]))
    with pytest.raises(ShapeError, match="needs 3 levels"):
        track_affine(T, pyr[:2], w0)
    with pytest.raises(ShapeError, match="masks"):
        track_affine(T, pyr, w0, masks=masks[:1])
    with pytest.raises(ShapeError, match=r"masks\[1\]"):
        track_affine(T, pyr, w0, masks=[masks[0], masks[0], masks[2]])
    with pytest.raises(ShapeError, match="warp0"):
        track_affine(T, pyr, np.eye(3))
    with pytest.raises(ShapeError, match="warp0"):
        track_affine(T, pyr, [[1.0, 0.0, np.nan], [0.0, 1.0, 3.0]])
    with pytest.raises(ValueError, match="det"):
        track_affine(T, pyr, [[1.0, 0.0, 200.0], [0.0, -1.0, 200.0]])
    with pytest.raises(ValueError, match="max_iterations"):
        track_affine(T, pyr, w0, max_iterations=0)
    with pytest.raises(ValueError, match="eps_px"):
        track_affine(T, pyr, w0, eps_px=0.0)
    with pytest.raises(ValueError, match="coarse_eps_px"):
        track_affine(T, pyr, w0, coarse_eps_px=float("nan"))
    with pytest.raises(ValueError, match="step_limit_px"):
        track_affine(T, pyr, w0, step_limit_px=-1.0)


def test_the_bounding_box_test_never_accepts_a_sample_the_exact_test_rejects() -> None:
    """The fast validity test (the warped grid's box inside the image and over valid mask
    pixels) may only answer True where every sample's own 4x4 support passes."""
    from rovertrack.tracking.lk import _all_inside, _inside_and_valid

    rng = np.random.default_rng(7)
    img = texture()[:64, :64]
    mask = np.ones(img.shape, dtype=bool)
    mask[rng.integers(0, 64, 12), rng.integers(0, 64, 12)] = False
    lv = make_template(img, (31.3, 30.6), 5, levels=1)._levels[0]
    accepted = 0
    for _ in range(3000):
        A = np.eye(2) + rng.normal(0.0, 0.15, (2, 2))
        t = rng.uniform(-2.0, 66.0, 2)
        a00, a01, a10, a11 = (float(v) for v in A.ravel())
        w = (a00, a01, a10, a11, float(t[0]), float(t[1]))
        o = rng.normal(0.0, 0.5, (2, lv.grid_u.size)).astype(np.float32)
        pad = (float(o[0].min()), float(o[0].max()), float(o[1].min()), float(o[1].max()))
        mx = (w[0] * lv.grid_u + w[1] * lv.grid_v + np.float32(w[4]) + o[0]).astype(np.float32)
        my = (w[2] * lv.grid_u + w[3] * lv.grid_v + np.float32(w[5]) + o[1]).astype(np.float32)
        for m in (mask, None):
            if _all_inside(lv, img.shape, m, w, pad):
                accepted += 1
                assert _inside_and_valid(img.shape, m, mx, my).all()
    assert accepted > 300  # the fast path is taken often enough to have been tested


# --------------------------------------------------------------------------- compiled loop
def _both(monkeypatch: pytest.MonkeyPatch, *args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """track_affine with the compiled iterations and with the Python loop."""
    import rovertrack.tracking.lk as lk

    monkeypatch.setattr(lk, "_COMPILED", True)
    fast = track_affine(*args, **kwargs)
    monkeypatch.setattr(lk, "_COMPILED", False)
    slow = track_affine(*args, **kwargs)
    return fast, slow


@pytest.mark.skipif(not _lk_available(), reason="numba is not installed")
def test_the_compiled_iterations_are_the_python_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """Same status, iterations and warp on every kind of case: affine and translation only,
    masks, offsets, a step-limited level, the template off the image. The warps agree to
    1e-4 px: both sample at float32 positions (3e-5 px apart at 250 px), summed in another
    order."""
    rng = np.random.default_rng(11)
    img = noisy(texture(), rng)
    c = np.array([256.4, 250.7])
    M = affine_about(c, 3.0, 1.06, 0.02, np.array([1.3, -0.8]))
    new = noisy(warp_image(img, M), rng)
    mask = np.ones(new.shape, dtype=bool)
    mask[c[1].astype(int) + 2 : c[1].astype(int) + 9, :] = False  # a band through the template
    pyr, masks = build_pyramid(new, 3, mask=mask)
    T = make_template(img, c, 10, levels=3)
    offsets = 0.05 * rng.standard_normal((T._levels[0].grid_u.size, 2))
    cases: list[tuple[tuple[Any, ...], dict[str, Any]]] = [
        ((T, pyr, start(c)), {}),
        ((T, pyr, start(c)), {"masks": masks}),
        ((T, pyr, start(c)), {"affine": False}),
        ((T, pyr, start(c)), {"offsets": offsets, "masks": masks}),
        ((T, pyr, start(c + np.array([4.0, 0.0]))), {"step_limit_px": 0.3}),  # step-limited
        ((T, pyr, start(np.array([3.0, 3.0]))), {}),  # mostly off the image
        ((T.finest(), pyr[:1], start(c)), {"max_iterations": 2}),
        ((T, pyr, start(c)), {"robust": 4.685, "masks": masks}),
        ((T, pyr, start(c)), {"robust": 3.0, "affine": False, "offsets": offsets}),
    ]
    for args, kwargs in cases:
        fast, slow = _both(monkeypatch, *args, **kwargs)
        assert (fast.status, fast.iterations, fast.limited_levels) == (
            slow.status,
            slow.iterations,
            slow.limited_levels,
        ), kwargs
        np.testing.assert_allclose(fast.warp, slow.warp, atol=1e-4)
        np.testing.assert_allclose([fast.zncc, fast.rms], [slow.zncc, slow.rms], atol=1e-6)
    assert {r.status for r in (_both(monkeypatch, *a, **k)[0] for a, k in cases)} >= {
        "ok",
        "step_limit",
        "outside_image",
    }


@pytest.mark.skipif(not _lk_available(), reason="numba is not installed")
@pytest.mark.parametrize(
    ("centre", "half"),
    [((60.3, 59.7), 6), ((2.4, 40.6), 5), ((117.5, 118.2), 4), ((30.0, 90.5), 10)],
)
def test_compiled_template_levels_are_the_python_ones(
    centre: tuple[float, float], half: int
) -> None:
    """The compiled preparation of a template level (numba) makes the arrays and normal
    matrices of the array-operation one, at the border and around invalid pixels too."""
    from rovertrack.tracking import lk_template

    rng = np.random.default_rng(2)
    img = texture()[:120, :120].copy()
    mask = rng.random(img.shape) > 0.05
    c = np.array(centre)
    py = lk_template._prepare_level_python(img, mask, c, half)
    jit = lk_template._prepare_level_compiled(img, mask, c, half)
    assert (jit.usable, jit.n_valid, jit.half, jit.extent) == (
        py.usable,
        py.n_valid,
        py.half,
        py.extent,
    )
    for name in ("grid_u", "grid_v", "values", "valid", "grid"):
        np.testing.assert_array_equal(getattr(jit, name), getattr(py, name), err_msg=name)
    for name in ("sd", "sd_t", "hessian", "hessian_t"):
        np.testing.assert_allclose(getattr(jit, name), getattr(py, name), rtol=1e-12, atol=1e-15)
    for a, b in zip(jit.h_inv, py.h_inv, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-12)
