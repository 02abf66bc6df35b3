"""Tests of rovertrack.tracking.relief (the parallax model) and rovertrack.tracking.fine."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.tracking.fine import FineTemplate, agrees, cut, motion, predicted_linear
from rovertrack.tracking.lk import make_template
from rovertrack.tracking.relief import parallax_offsets


def _grid(h: int = 6) -> np.ndarray:
    o = np.arange(-h, h + 1, dtype=np.float64)
    u, v = np.meshgrid(o + 0.3, o - 0.2)
    return np.stack([u.ravel(), v.ravel()], axis=-1)


def test_parallax_offsets_of_an_affine_motion_are_zero():
    x = _grid()
    J = np.array([[1.2, 0.1], [-0.05, 1.1]])
    c = np.array([400.0, 300.0])
    F = np.vstack([c + x @ J.T, c])
    got = parallax_offsets(x, F)
    assert got is not None
    offsets, J_fit = got
    np.testing.assert_allclose(offsets, 0.0, atol=1e-9)
    np.testing.assert_allclose(J_fit, J, atol=1e-12)


def test_parallax_offsets_rebuild_the_motion_from_the_centre():
    """``F(x) = F(centre) + J x + o(x)`` exactly, whatever the motion."""
    x = _grid()
    rng = np.random.default_rng(3)
    c = np.array([123.4, 56.7])
    F_grid = (
        c + x @ np.array([[0.9, 0.2], [0.0, 1.3]]).T + 0.01 * (x**2) + rng.normal(0, 0.05, x.shape)
    )
    F = np.vstack([F_grid, c + np.array([0.02, -0.03])])
    got = parallax_offsets(x, F)
    assert got is not None
    offsets, J = got
    np.testing.assert_allclose(F[-1] + x @ J.T + offsets, F_grid, atol=1e-9)
    assert parallax_offsets(x, F[:-1]) is None  # no centre
    F[3] = np.nan
    assert parallax_offsets(x, F) is None


class _Plane:
    """A camera looking down -z at the plane z = 0 from height ``h``: pixels = f (X, Y) / h."""

    def __init__(self, h: float, f: float = 500.0, c: tuple[float, float] = (100.0, 100.0)):
        self.h, self.f, self.c = h, f, np.asarray(c)
        self.io_ms = 0.0

    def project(self, points: np.ndarray) -> np.ndarray:
        P = np.asarray(points, dtype=np.float64)
        return self.c + self.f * P[:, :2] / (self.h - P[:, 2:3])

    def surface(self, pixels: np.ndarray) -> np.ndarray:
        xy = (np.asarray(pixels) - self.c) * self.h / self.f
        return np.column_stack([xy, np.zeros(len(xy))])


def test_fine_template_follows_the_geometry():
    """Cut under one view, predicted into a nearer one: a pure scale, no parallax."""
    rng = np.random.default_rng(0)
    img = rng.random((200, 200)).astype(np.float32)
    c = np.array([100.0, 100.0])
    T = make_template(img, c, 6, levels=1)
    far, near = _Plane(2.0), _Plane(1.6)
    fine = cut(T, c, far)
    assert isinstance(fine, FineTemplate) and fine.points is not None
    assert fine.points.shape == (len(fine.grid) + 1, 3)
    got = motion(fine, near)
    assert got is not None
    offsets, J, known = got
    assert known.all()
    np.testing.assert_allclose(J, 1.25 * np.eye(2), atol=1e-9)
    np.testing.assert_allclose(offsets, 0.0, atol=1e-9)
    assert predicted_linear(fine, got, 1.2 * np.eye(2)) is not None
    # A second guess however far it is from the plane-facing one, within 100 %.
    assert predicted_linear(fine, got, 2.0 * np.eye(2)) is not None
    assert predicted_linear(fine, got, 0.5 * np.eye(2)) is None  # disagrees too much
    assert agrees(J, 1.2 * np.eye(2)) and not agrees(J, 1.5 * np.eye(2))
    # Without geometry: a template without relief, and no motion to predict.
    bare = cut(T, c, None)
    assert bare is not None and bare.points is None and motion(bare, near) is None


def test_fine_template_without_a_surface():
    class _NoStereo(_Plane):
        def surface(self, pixels: np.ndarray) -> None:  # type: ignore[override]
            return None

    rng = np.random.default_rng(1)
    img = rng.random((200, 200)).astype(np.float32)
    T = make_template(img, np.array([100.0, 100.0]), 6, levels=1)
    fine = cut(T, np.array([100.0, 100.0]), _NoStereo(2.0))
    assert fine is not None and fine.points is None


@pytest.mark.parametrize("bad", ["nan_centre", "shape"])
def test_fine_template_ignores_a_bad_surface(bad: str):
    class _Bad(_Plane):
        def surface(self, pixels: np.ndarray) -> np.ndarray:
            P = super().surface(pixels)
            if bad == "nan_centre":
                P[-1] = np.nan
                return P
            return P[:-1]

    rng = np.random.default_rng(2)
    img = rng.random((200, 200)).astype(np.float32)
    T = make_template(img, np.array([100.0, 100.0]), 6, levels=1)
    fine = cut(T, np.array([100.0, 100.0]), _Bad(2.0))
    assert fine is not None and fine.points is None


def _bend(x: np.ndarray, k: float) -> np.ndarray:
    """A non-affine displacement, zero and flat at the centre: ``k (x_u x_v, x_u^2)``, fading
    out past ~20 px."""
    fade = np.exp(-(x**2).sum(axis=-1, keepdims=True) / (2 * 20.0**2))
    return k * np.stack([x[:, 0] * x[:, 1], x[:, 0] ** 2], axis=-1) * fade


def _warped_pair(k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An image, and the same seen through ``q = c_b + A (p - c_a) + o(p - c_a)`` with the
    non-affine ``o = _bend``."""
    import cv2

    rng = np.random.default_rng(3)
    a = cv2.GaussianBlur(rng.random((160, 160)).astype(np.float32), (0, 0), 1.5)
    c_a, c_b = np.array([80.3, 79.6]), np.array([82.1, 77.4])
    A = np.array([[1.12, 0.03], [-0.02, 1.08]])
    vv, uu = np.mgrid[0:160, 0:160].astype(np.float64)
    q = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    p = c_a + (q - c_b) @ np.linalg.inv(A).T
    for _ in range(30):  # p = c_a + A^-1 (q - c_b - o(p - c_a)), a contraction here
        p = c_a + (q - c_b - _bend(p - c_a, k)) @ np.linalg.inv(A).T
    mx, my = (p[:, i].reshape(160, 160).astype(np.float32) for i in (0, 1))
    b = cv2.remap(a, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return a, np.asarray(b, dtype=np.float32), np.stack([c_a, c_b]), A


@pytest.mark.parametrize("k", [0.0, 0.01])
def test_the_backward_match_finds_the_forward_answer(k: float) -> None:
    """Forward, backward and their mean recover a known motion, its non-affine part too
    (ignoring that part, k = 0.01, puts the backward answer 0.15 px off)."""
    from rovertrack.tracking.fine import _backward, refine
    from rovertrack.tracking.params import TrackerParams

    a, b, (c_a, c_b), A = _warped_pair(k)
    fine = FineTemplate(make_template(a, c_a, 6, levels=1), anchor_image=a)
    x = fine.grid
    offsets = _bend(x, k)
    moved = (offsets, A, np.ones(len(x), dtype=bool))
    truth = np.hstack([A, c_b[:, None]])
    back = _backward(fine, b, None, truth, offsets, TrackerParams())
    assert back is not None
    np.testing.assert_allclose(back, c_b, atol=0.02)
    start = truth.copy()
    start[:, 2] += [0.4, -0.3]
    for symmetric in (False, True):
        params = TrackerParams(lk_fine_symmetric=symmetric)
        got, refined = refine(fine, [b], None, start, params, moved)
        assert refined
        np.testing.assert_allclose(got[:, 2], c_b, atol=0.02)
        np.testing.assert_array_equal(got[:, :2], start[:, :2])  # the linear part is kept


def test_without_a_backward_match_the_answer_is_the_forward_one() -> None:
    from rovertrack.tracking.fine import _backward, refine
    from rovertrack.tracking.params import TrackerParams

    a, b, (c_a, c_b), A = _warped_pair(0.0)
    bare = FineTemplate(make_template(a, c_a, 6, levels=1))  # no anchor image
    truth = np.hstack([A, c_b[:, None]])
    assert _backward(bare, b, None, truth, None, TrackerParams()) is None
    start = truth.copy()
    start[:, 2] += [0.4, -0.3]
    forward, _ = refine(bare, [b], None, start, TrackerParams(lk_fine_symmetric=False), None)
    got, _ = refine(bare, [b], None, start, TrackerParams(), None)
    np.testing.assert_array_equal(got, forward)
    far = truth.copy()
    far[:, 2] = [3.0, 3.0]  # the patch there is not the anchor's: the backward match fails
    with_anchor = FineTemplate(bare.template, anchor_image=a)
    assert _backward(with_anchor, b, None, far, None, TrackerParams()) is None


class _Squashed(_Plane):
    """The plane seen with its v axis squashed (a face turned away from the camera)."""

    def __init__(self, h: float, su: float, sv: float):
        super().__init__(h)
        self.s = np.array([su, sv])

    def project(self, points: np.ndarray) -> np.ndarray:
        P = np.asarray(points, dtype=np.float64)
        return self.c + self.s * self.f * P[:, :2] / (self.h - P[:, 2:3])


def test_the_patch_linear_map_is_tried_when_the_plane_facing_one_fails(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The prediction says the target grows 1.1x; the patch's relief says its v axis shrinks
    to 0.5x (39 % from the prediction): the coarse search through the prediction fails, the
    second guess through the patch's own map tracks it."""
    import cv2

    from rovertrack.pointing import Prediction
    from rovertrack.tracking import fine
    from rovertrack.tracking.params import TrackerParams
    from rovertrack.tracking.tracker import Tracker

    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.random((200, 200)).astype(np.float32), (0, 0), 1.5)
    img = np.clip(0.5 + 3.0 * (img - img.mean()), 0.05, 0.95).astype(np.float32)
    c = np.array([100.0, 100.0])
    A = np.diag([1.1, 0.5])
    M = np.hstack([A, (c - A @ c)[:, None]])
    new = cv2.warpAffine(img, M, (200, 200), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    pred = Prediction("ok", "", c + np.array([2.0, -1.5]), np.diag([9.0, 9.0]), "cam")
    params = TrackerParams(lk_template_half_px=(8, 12), min_search_half_px=12.0)

    def run() -> tuple[str, float]:
        t = Tracker(params)
        t.start(img, c, geometry=_Plane(2.0))
        r = t.update(
            new, pred, frame=1, camera="cam", expected_scale=1.1,
            expected_warp=1.1 * np.eye(2), geometry=_Squashed(2.0, 1.1, 0.5),
        )  # fmt: skip
        return r.status, float(np.hypot(*(r.pixel - c)))

    status, err = run()
    assert status == "tracked" and err < 0.1, (status, err)
    monkeypatch.setattr(fine, "_MAX_DEVIATION", 0.25)  # the bound before: no second guess
    status, _ = run()
    assert status != "tracked"


# ----------------------------------------------------------- per-pixel disparity fits


def _stereo_rois(disparity: float, slope: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Rectified left and right regions of one textured scene: the right pixel of left
    column ``u`` is ``u - d(u)``, ``d(u) = disparity + slope (u - 40)``."""
    import cv2
    import skimage.data

    tex = np.asarray(skimage.data.gravel(), dtype=np.float32)[100:180, 200:300] / 255.0
    left = cv2.GaussianBlur(tex, (0, 0), 1.5)
    H, W = left.shape
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    # right(x) = left(x + d): d is taken at x + d (one fixed-point step is exact for slope 0).
    d = disparity + slope * (uu + disparity - 40.0)
    right = cv2.remap(left, uu + d.astype(np.float32), vv, cv2.INTER_CUBIC)
    return left, right.astype(np.float32)


def _rect_pixels(n: int, rng: np.random.Generator) -> np.ndarray:
    return np.column_stack([rng.uniform(30, 60, n), rng.uniform(20, 60, n)])


@pytest.mark.parametrize("half", [4, 2, 1])
def test_disparity_fits_recover_a_known_disparity(half: int) -> None:
    """An integer disparity is found exactly; a fractional one within the bias of cubic
    interpolation (the right region and both windows are interpolated: on this texture,
    blurred by 1.5 px, 0.05 px median and 0.14 px at worst were measured)."""
    from rovertrack.tracking import relief

    rng = np.random.default_rng(3)
    rect = _rect_pixels(40, rng)
    origin = np.zeros(2)
    for disparity, median_px, worst_px in ((6.0, 1e-3, 1e-3), (6.4, 0.08, 0.2)):
        left, right = _stereo_rois(disparity)
        start = np.full(len(rect), disparity + 0.3)
        d, ok = relief._fit(left, right, origin, origin, rect, start, half, 30)
        assert ok.all()
        err = np.abs(d - disparity)
        assert np.median(err) < median_px
        assert err.max() < worst_px


@pytest.mark.skipif(
    not __import__("rovertrack.tracking._relief_jit", fromlist=["AVAILABLE"]).AVAILABLE,
    reason="numba is not installed",
)
@pytest.mark.parametrize("half", [4, 1])
def test_compiled_disparity_fits_are_the_python_ones(half: int) -> None:
    """The compiled fit (numba) takes the same steps as the vectorised cv2.remap one,
    invalid pixels (NaN, the region's border) included."""
    from rovertrack.tracking import _relief_jit, relief

    rng = np.random.default_rng(5)
    left, right = _stereo_rois(5.2, slope=0.01)
    right[30:36, 20:28] = np.nan  # outside the original image
    rect = np.vstack([_rect_pixels(60, rng), [[2.0, 40.0], [50.0, 2.5], [45.3, 33.2]]])
    lo, ro = np.array([0.0, 0.0]), np.array([0.5, 0.0])
    start = np.full(len(rect), 5.0)
    d_py, ok_py = relief._fit_disparities(left, right, lo, ro, rect, start, half, 8)
    d_jit, ok_jit = _relief_jit.fit_disparities(
        left, right, lo, ro, rect, start, half, 8, relief._TOL_PX, relief._MIN_TEXTURE
    )
    np.testing.assert_array_equal(ok_jit, ok_py)
    assert 0 < ok_py.sum() < len(rect)
    np.testing.assert_allclose(d_jit[ok_py], d_py[ok_py], atol=1e-3)
