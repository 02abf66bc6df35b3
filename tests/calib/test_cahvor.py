"""Tests of rovertrack.calib.cahvor: the CAHVOR model against its formulas, CAHV and mrcal."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.cahvor import CAHVOR
from rovertrack.errors import CalibrationError, ShapeError
from tests.support.mrcal_reference import (
    cahvor_text,
    mrcal_available,
    mrcal_project,
    mrcal_unproject,
)

# GROUP = GEOMETRIC_CAMERA_MODEL of the MSL Navcam right product in the shared real data
# (msl/NRB_701383954RAS_F0933408NCAM00200M1.IMG, ROVER_NAV_FRAME), copied here so that the
# tests need no file outside the repository.
MSL_NAVCAM: dict[str, Any] = {
    "c": (0.953083, 0.737269, -1.83989),
    "a": (0.61802, -0.158336, 0.770042),
    "h": (622.069, 1100.35, 388.444),
    "v": (-588.816, 157.005, 1176.66),
    "o": (0.615108, -0.158211, 0.772395),
    "r": (1.35787e-05, 0.00183074, -0.0057552),
}
SIZE = 1024


def axis_model(h: float, o: tuple[float, float, float], r: tuple[float, float, float]) -> CAHVOR:
    """A 1024x1024 model in its own frame: C = 0, A = z, focal length ``h`` px, centred."""
    return CAHVOR(
        np.zeros(3),
        np.array([0.0, 0.0, 1.0]),
        np.array([h, 0.0, 511.5]),
        np.array([0.0, h, 511.5]),
        np.array(o),
        np.array(r),
        width=SIZE,
        height=SIZE,
    )


def msl_navcam() -> CAHVOR:
    return CAHVOR(**MSL_NAVCAM, width=SIZE, height=SIZE, frame="ROVER_NAV_FRAME")


def random_navcam_vectors(
    rng: np.random.Generator, *, rotate: bool = True, digits: int | None = None
) -> dict[str, np.ndarray]:
    """A MER/MSL Navcam-like model: 1024x1024, ~45 deg, O a few degrees from A, realistic R.

    H and V are perpendicular to A and to each other (what mrcal can represent). ``digits``
    rounds the rotation vector, the intrinsics and C (mrcal keeps 10 significant digits, see
    MRCAL_CASES).
    """
    rotvec = Rotation.random(random_state=rng).as_rotvec() if rotate else np.zeros(3)
    if digits is not None:
        rotvec = np.round(rotvec, digits)
    R = Rotation.from_rotvec(rotvec).as_matrix()
    x, y, a = R[:, 0], R[:, 1], R[:, 2]
    fx, fy = rng.uniform(1180.0, 1260.0, 2)
    cx, cy = rng.uniform(500.0, 524.0, 2)
    c = rng.normal(size=3)
    if digits is not None:
        fx, fy, cx, cy = (round(float(t), digits) for t in (fx, fy, cx, cy))
        c = np.round(c, digits)
    tilt = Rotation.from_rotvec(rng.normal(size=3) * np.deg2rad(1.5)).as_matrix()
    r = np.array([rng.uniform(1e-5, 1e-4), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05)])
    return {
        "c": c,
        "a": a,
        "h": fx * x + cx * a,
        "v": fy * y + cy * a,
        "o": R @ tilt @ np.array([0.0, 0.0, 1.0]),
        "r": r,
    }


def from_vectors(vec: dict[str, np.ndarray]) -> CAHVOR:
    return CAHVOR(
        vec["c"], vec["a"], vec["h"], vec["v"], vec["o"], vec["r"], width=SIZE, height=SIZE
    )


def random_navcam(rng: np.random.Generator, **kw: Any) -> CAHVOR:
    return from_vectors(random_navcam_vectors(rng, **kw))


def whole_image_pixels(width: int, height: int, step: int) -> np.ndarray:
    """A sub-sampled grid over the image, its outer edges (at -0.5, size - 0.5), corners."""
    u = np.arange(0.0, width, step)
    v = np.arange(0.0, height, step)
    uu, vv = np.meshgrid(u, v)
    grid = np.stack([uu.ravel(), vv.ravel()], axis=1)
    eu = np.linspace(-0.5, width - 0.5, 2 * width // step + 1)
    ev = np.linspace(-0.5, height - 0.5, 2 * height // step + 1)
    edges = np.concatenate(
        [
            np.stack([eu, np.full_like(eu, -0.5)], axis=1),
            np.stack([eu, np.full_like(eu, height - 0.5)], axis=1),
            np.stack([np.full_like(ev, -0.5), ev], axis=1),
            np.stack([np.full_like(ev, width - 0.5), ev], axis=1),
        ]
    )
    corners = np.array(
        [[-0.5, -0.5], [width - 0.5, -0.5], [-0.5, height - 0.5], [width - 0.5, height - 0.5]]
    )
    return np.concatenate([grid, edges, corners])


def inside_image(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    return (
        np.isfinite(uv).all(axis=1)
        & (uv[:, 0] >= -0.5)
        & (uv[:, 0] <= width - 0.5)
        & (uv[:, 1] >= -0.5)
        & (uv[:, 1] <= height - 0.5)
    )


def reference_project(m: CAHVOR, points: np.ndarray) -> np.ndarray:
    """The CAHVOR formulas written out plainly, in extended precision (no domain checks)."""
    L = np.longdouble
    p = points.astype(L) - m.c.astype(L)
    o = m.o.astype(L) / np.sqrt(np.sum(m.o.astype(L) ** 2))  # the model uses the unit O
    zeta = p @ o
    lam = p - zeta[:, None] * o
    tau = np.sum(lam * lam, axis=1) / zeta**2
    r0, r1, r2 = (L(x) for x in m.r)
    mu = r0 + r1 * tau + r2 * tau**2
    pp = p + mu[:, None] * lam
    pa = pp @ m.a.astype(L)
    uv = np.stack([pp @ m.h.astype(L) / pa, pp @ m.v.astype(L) / pa], axis=1)
    return uv.astype(np.float64)


MODELS = ["msl", "random0", "random1", "random2", "random3"]


def make_model(name: str) -> CAHVOR:
    if name == "msl":
        return msl_navcam()
    return random_navcam(np.random.default_rng(int(name.removeprefix("random"))))


# --------------------------------------------------------------------------- basics
def test_msl_model_smoke() -> None:
    m = msl_navcam()
    assert m.kind == "CAHVOR"
    assert m.image_size == (SIZE, SIZE)
    assert m.frame == "ROVER_NAV_FRAME"
    assert m.hs == pytest.approx(1220.3, abs=0.1)
    assert m.vs == pytest.approx(1219.9, abs=0.1)
    assert m.hc == pytest.approx(509.3, abs=0.1)
    assert m.vc == pytest.approx(517.3, abs=0.1)
    fov_h, fov_v = m.field_of_view()
    assert np.degrees(fov_h) == pytest.approx(45.5, abs=0.5)
    assert np.degrees(fov_v) == pytest.approx(45.5, abs=0.5)
    assert m.max_tangent > 2.0  # the domain is far beyond the 45 deg image
    assert "CAHVOR 1024x1024" in repr(m)


def test_parameters() -> None:
    m = msl_navcam()
    p = m.parameters()
    assert set(p) == {"C", "A", "H", "V", "O", "R", "hs", "hc", "vs", "vc"}
    assert p["C"] == list(MSL_NAVCAM["c"])
    assert p["R"] == list(MSL_NAVCAM["r"])
    # O is kept exactly as the label gives it (rounded to 6 digits, so |O| != 1); the
    # equations use its unit vector.
    assert p["O"] == list(MSL_NAVCAM["o"])
    o = np.array(MSL_NAVCAM["o"])
    np.testing.assert_allclose(m.o_unit, o / np.linalg.norm(o), rtol=0, atol=1e-15)
    assert p["hs"] == m.hs
    assert all(isinstance(x, float) for x in p["O"])


def test_vectors_are_read_only() -> None:
    m = msl_navcam()
    with pytest.raises(ValueError, match="read-only"):
        m.o[0] = 1.0


def test_project_matches_formulas() -> None:
    rng = np.random.default_rng(5)
    for name in MODELS:
        m = make_model(name)
        _, d = m.unproject(rng.uniform(-0.5, SIZE - 0.5, (500, 2)))
        pts = m.c + rng.uniform(0.2, 80.0, (500, 1)) * d
        np.testing.assert_allclose(m.project(pts), reference_project(m, pts), rtol=0, atol=1e-8)


def test_leading_dimensions() -> None:
    m = msl_navcam()
    rng = np.random.default_rng(2)
    _, d = m.unproject(rng.uniform(0, SIZE - 1, (2, 5, 2)))
    assert d.shape == (2, 5, 3)
    uv = m.project(m.c + 3.0 * d)
    assert uv.shape == (2, 5, 2)
    uv2, jac = m.project_jacobian(m.c + 3.0 * d)
    assert jac.shape == (2, 5, 2, 3)
    np.testing.assert_allclose(uv2, uv, rtol=0, atol=1e-12)
    with pytest.raises(ShapeError, match=r"points: expected shape \(\.\.\., 3\)"):
        m.project(np.zeros((4, 2)))


def test_zero_distortion_equals_cahv() -> None:
    rng = np.random.default_rng(11)
    vec = random_navcam_vectors(rng)
    m = from_vectors({**vec, "o": vec["a"], "r": np.zeros(3)})
    cahv = CAHV(vec["c"], vec["a"], vec["h"], vec["v"], width=SIZE, height=SIZE)
    q = whole_image_pixels(SIZE, SIZE, 32)
    _, d = cahv.unproject(q)
    pts = vec["c"] + rng.uniform(0.5, 50.0, (len(q), 1)) * d
    np.testing.assert_allclose(m.project(pts), cahv.project(pts), rtol=0, atol=1e-9)
    _, dm = m.unproject(q)
    np.testing.assert_allclose(dm, d, rtol=0, atol=1e-12)
    _, jm = m.project_jacobian(pts)
    _, jc = cahv.project_jacobian(pts)
    np.testing.assert_allclose(jm, jc, rtol=1e-9, atol=1e-9)
    assert m.max_tangent == np.inf


# ---------------------------------------------------------------- NaN: not projecting
def test_nan_behind_camera() -> None:
    m = msl_navcam()
    a = m.a / np.linalg.norm(m.a)
    x = np.cross(a, [0.0, 0.0, 1.0])
    pts = m.c + np.array([-2.0 * a, -2.0 * a + 0.5 * x, 0.0 * a, 1e-3 * x, 3.0 * a])
    uv = m.project(pts)
    assert np.isnan(uv[:4]).all()
    assert np.isfinite(uv[4]).all()
    _, jac = m.project_jacobian(pts)
    assert np.isnan(jac[:4]).all()
    assert np.isfinite(jac[4]).all()


def test_nan_without_warnings_at_extremes() -> None:
    # zeta = 0 gives tau = inf (and inf * r2 = NaN for r2 = 0); huge points overflow.
    m = axis_model(500.0, (0.0, 0.0, 1.0), (0.0, 0.1, 0.0))
    pts = np.array([[1.0, 0.0, 0.0], [1e200, 0.0, 1.0], [np.inf, 0.0, 1.0], [0.0, 0.0, 0.0]])
    assert np.isnan(m.project(pts)).all()  # pytest turns any RuntimeWarning into an error
    assert np.isnan(m.project_jacobian(pts)[1]).all()
    _, d = m.unproject([[np.inf, 0.0], [1e300, 1e300]])
    assert np.isnan(d).all()


def test_nan_in_front_of_o_but_behind_a() -> None:
    # O tilted 40 deg from A: a ray 95 deg from A lies 55 deg from O (zeta > 0) but p'.A < 0.
    t = np.radians(40.0)
    m = axis_model(500.0, (np.sin(t), 0.0, np.cos(t)), (0.0, 0.001, 0.0))
    b = np.radians(95.0)
    p = np.array([[np.sin(b), 0.0, np.cos(b)], [np.sin(b - 0.2), 0.0, np.cos(b - 0.2)]])
    assert p[0] @ m.o > 0.0
    uv = m.project(p)
    assert np.isnan(uv[0]).all()
    assert np.isfinite(uv[1]).all()


def test_nan_beyond_domain() -> None:
    # f(r) = r - 0.3 r^3 turns at r_max = 1/sqrt(0.9); its image is f(r_max) = 2 r_max / 3.
    m = axis_model(300.0, (0.0, 0.0, 1.0), (0.0, -0.3, 0.0))
    r_max = 1.0 / np.sqrt(0.9)
    assert m.max_tangent == pytest.approx(r_max, rel=1e-12)
    tangents = np.array([0.5, 0.99 * r_max, 1.01 * r_max, 1.5, 3.0])
    pts = np.stack([tangents, np.zeros(5), np.ones(5)], axis=1)
    uv = m.project(pts)
    assert np.isfinite(uv[:2]).all()
    assert np.isnan(uv[2:]).all()
    # Without the check, the folded-back points would land on valid-looking pixels.
    assert (reference_project(m, pts[2:4])[:, 0] > 511.5).all()
    _, jac = m.project_jacobian(pts)
    assert np.isnan(jac[2:]).all()
    # Pixels: distorted tangents below / above f(r_max) = 2 r_max / 3.
    fmax = 2.0 * r_max / 3.0
    q = np.array([[511.5 + 300.0 * t, 511.5] for t in (0.3, 0.99 * fmax, 1.01 * fmax, 1.5)])
    o, d = m.unproject(q)
    assert np.isfinite(d[:2]).all()
    assert np.isnan(d[2:]).all()
    np.testing.assert_allclose(m.project(o[:2] + 2.0 * d[:2]), q[:2], rtol=0, atol=1e-6)
    assert np.arctan2(d[1, 0], d[1, 2]) < np.arctan(r_max)


def test_unproject_nan_pixels() -> None:
    _, d = msl_navcam().unproject([[np.nan, 3.0], [100.0, 200.0]])
    assert np.isnan(d[0]).all()
    assert np.isfinite(d[1]).all()


# ---------------------------------------------------------------- round trip, Jacobian
@pytest.mark.parametrize("name", MODELS)
def test_round_trip_whole_image(name: str) -> None:
    m = make_model(name)
    rng = np.random.default_rng(3)
    q = whole_image_pixels(SIZE, SIZE, 8)
    origins, d = m.unproject(q)
    assert np.isfinite(d).all()
    np.testing.assert_array_equal(origins, np.broadcast_to(m.c, origins.shape))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=0, atol=1e-14)
    s = rng.uniform(0.3, 100.0, (len(q), 1))
    err = np.abs(m.project(origins + s * d) - q).max()
    assert err < 1e-6  # px


def test_jacobian_vs_finite_differences() -> None:
    rng = np.random.default_rng(7)
    for name in MODELS:
        m = make_model(name)
        _, d = m.unproject(rng.uniform(-0.5, SIZE - 0.5, (200, 2)))
        pts = m.c + rng.uniform(0.5, 20.0, (200, 1)) * d
        uv, jac = m.project_jacobian(pts)
        np.testing.assert_allclose(uv, m.project(pts), rtol=0, atol=1e-12)
        depth = np.linalg.norm(pts - m.c, axis=1, keepdims=True)
        step = 1e-5 * depth
        fd = np.empty_like(jac)
        for k in range(3):  # the three coordinates, not points
            e = np.zeros(3)
            e[k] = 1.0
            fd[:, :, k] = (m.project(pts + step * e) - m.project(pts - step * e)) / (2 * step)
        rel = np.linalg.norm(jac - fd, axis=(1, 2)) / np.linalg.norm(jac, axis=(1, 2))
        assert rel.max() < 1e-6


# ----------------------------------------------------------------------- transformed
def test_transformed() -> None:
    rng = np.random.default_rng(13)
    m = msl_navcam()
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 10.0
    m2 = m.transformed(T, frame="SITE_FRAME")
    assert isinstance(m2, CAHVOR)
    assert m2.frame == "SITE_FRAME"
    np.testing.assert_array_equal(m2.r, m.r)
    q = whole_image_pixels(SIZE, SIZE, 64)
    o, d = m.unproject(q)
    pts = o + rng.uniform(0.5, 50.0, (len(q), 1)) * d
    pts2 = pts @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(m2.project(pts2), m.project(pts), rtol=0, atol=1e-8)
    o2, d2 = m2.unproject(q)
    np.testing.assert_allclose(d2, d @ T[:3, :3].T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(o2, o @ T[:3, :3].T + T[:3, 3], rtol=0, atol=1e-12)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ShapeError, match="T_new_from_old"):
        m.transformed(bad)


# ------------------------------------------------------------------ degenerate inputs
@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"h": (0.61802 * 900, -0.158336 * 900, 0.770042 * 900)}, "H"),  # H parallel to A
        ({"a": (0.0, 0.0, 0.0)}, "A"),
        ({"o": (0.0, 0.0, 0.0)}, "O"),
        ({"o": (0.0, 0.979, 0.2)}, "O"),  # nearly perpendicular to A
        ({"o": (0.615108, -0.158211)}, "O"),  # wrong length
        ({"o": "north"}, "O"),
        ({"r": (0.0, np.nan, 0.0)}, "R"),
        ({"r": (-1.0, 0.0, 0.0)}, "R"),  # radial map not increasing at the centre
        ({"r": (0.0, 0.0, 0.0, 0.0)}, "R"),
        ({"c": (np.inf, 0.0, 0.0)}, "C"),
        ({"v": (1.0, 2.0)}, "V"),
    ],
)
def test_degenerate_inputs(change: dict[str, Any], key: str) -> None:
    kw = {**MSL_NAVCAM, **change}
    with pytest.raises(CalibrationError, match=rf"^{key}: "):
        CAHVOR(**kw, width=SIZE, height=SIZE)


@pytest.mark.parametrize(("w", "h"), [(0, 1024), (1024.5, 1024), ("big", 1024)])
def test_bad_size(w: Any, h: Any) -> None:
    with pytest.raises(CalibrationError, match="image size"):
        CAHVOR(**MSL_NAVCAM, width=w, height=h)


# ------------------------------------------------------------------------ linearized
def linear_is_orthogonal_centred(lin: CAHV, m: CAHVOR) -> None:
    assert isinstance(lin, CAHV)
    np.testing.assert_array_equal(lin.c, m.c)
    a = lin.a
    assert np.linalg.norm(a) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(a, m.a / np.linalg.norm(m.a), rtol=0, atol=1e-15)
    hp = lin.h - lin.hc * a
    vp = lin.v - lin.vc * a
    assert abs(hp @ vp) < 1e-9 * lin.hs * lin.vs
    assert lin.hc == pytest.approx((lin.width - 1) / 2.0, abs=1e-9)
    assert lin.vc == pytest.approx((lin.height - 1) / 2.0, abs=1e-9)
    assert lin.vs / lin.hs == pytest.approx(m.vs / m.hs, rel=1e-12)
    # Same orientation as the original image: +u and +v point the same way.
    assert (lin.h - lin.hc * a) @ (m.h - m.hc * a) > 0
    assert (lin.v - lin.vc * a) @ (m.v - m.vc * a) > 0


@pytest.mark.parametrize(("name", "size"), [("msl", None), ("random1", None), ("msl", (640, 480))])
def test_linearized_inside(name: str, size: tuple[int, int] | None) -> None:
    m = make_model(name)
    lin = m.linearized() if size is None else m.linearized(width=size[0], height=size[1])
    assert lin.frame == m.frame
    if size is not None:
        assert lin.image_size == size
    linear_is_orthogonal_centred(lin, m)
    # Every pixel of the linear image (and its outer edge) sees what the original image sees.
    q = whole_image_pixels(lin.width, lin.height, 4)
    o, d = lin.unproject(q)
    uv = m.project(o + 5.0 * d)
    assert inside_image(uv, SIZE, SIZE).all()
    # ... and the fit is tight: the linear border touches the original border.
    gap = np.minimum(
        np.minimum(uv[:, 0] + 0.5, SIZE - 0.5 - uv[:, 0]),
        np.minimum(uv[:, 1] + 0.5, SIZE - 0.5 - uv[:, 1]),
    )
    assert gap.min() < 0.01  # px


@pytest.mark.parametrize("name", ["msl", "random2"])
def test_linearized_all(name: str) -> None:
    m = make_model(name)
    lin = m.linearized(fov="all")
    linear_is_orthogonal_centred(lin, m)
    q = whole_image_pixels(SIZE, SIZE, 4)
    o, d = m.unproject(q)
    uv = lin.project(o + 5.0 * d)
    assert inside_image(uv, lin.width, lin.height).all()
    gap = np.minimum(
        np.minimum(uv[:, 0] + 0.5, lin.width - 0.5 - uv[:, 0]),
        np.minimum(uv[:, 1] + 0.5, lin.height - 0.5 - uv[:, 1]),
    )
    assert gap.min() < 0.01  # px
    assert lin.hs < m.linearized(fov="inside").hs


def test_linearized_errors() -> None:
    m = msl_navcam()
    with pytest.raises(CalibrationError, match="fov: expected 'inside' or 'all', got 'most'"):
        m.linearized(fov="most")  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match="image size"):
        m.linearized(width=-3)
    # A lens whose domain ends inside the image cannot be linearized.
    narrow = axis_model(300.0, (0.0, 0.0, 1.0), (0.0, -0.3, 0.0))
    with pytest.raises(CalibrationError, match=r"border samples .* have no ray"):
        narrow.linearized()
    # Nor one whose axis A looks outside the image (principal point at u = -100).
    z = np.array([0.0, 0.0, 1.0])
    off = CAHVOR(
        np.zeros(3),
        z,
        np.array([1200.0, 0.0, -100.0]),
        np.array([0.0, 1200.0, 511.5]),
        z,
        np.array([0.0, 0.01, 0.0]),
        width=SIZE,
        height=SIZE,
    )
    with pytest.raises(CalibrationError, match=r"the axis A projects to \(-100\.\d"):
        off.linearized()


# ------------------------------------------------------------------ mrcal reference
needs_mrcal = pytest.mark.skipif(not mrcal_available(), reason="system python3-mrcal absent")

# mrcal reads a .cahvor by re-serialising it as a .cameramodel with 10 significant digits
# ("{:.10g}"), so its model is ours rounded to that: up to ~1e-6 px with arbitrary numbers.
# The models below use few-digit rotation vectors, intrinsics and C, so that only the
# camera translation -R^T C is rounded (~1e-10 m); rotated ones use points at 5 m or more.
MRCAL_CASES = [(0, False), (1, False), (2, True), (3, True)]


def mrcal_case(seed: int, rotate: bool) -> tuple[CAHVOR, str, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(100 + seed)
    vec = random_navcam_vectors(rng, rotate=rotate, digits=4)
    m = from_vectors(vec)
    text = cahvor_text(vec["c"], vec["a"], vec["h"], vec["v"], vec["o"], vec["r"])
    q = whole_image_pixels(SIZE, SIZE, 32)
    depth = rng.uniform(5.0 if rotate else 0.5, 50.0, (len(q), 1))
    return m, text, q, depth


@needs_mrcal
@pytest.mark.parametrize(("seed", "rotate"), MRCAL_CASES)
def test_mrcal_project(seed: int, rotate: bool) -> None:
    m, text, q, depth = mrcal_case(seed, rotate)
    angle = np.degrees(np.arccos(np.clip(m.o @ m.a, -1.0, 1.0)))
    assert 0.05 < angle < 10.0  # O really is tilted from A
    o, d = m.unproject(q)
    pts = o + depth * d
    ours = m.project(pts)
    ref = mrcal_project(text, pts)
    assert np.abs(ours - ref).max() < 1e-6  # px


@needs_mrcal
@pytest.mark.parametrize(("seed", "rotate"), MRCAL_CASES)
def test_mrcal_unproject(seed: int, rotate: bool) -> None:
    m, text, q, _ = mrcal_case(seed, rotate)
    _, d = m.unproject(q)
    ref = mrcal_unproject(text, q)
    angle = np.arctan2(np.linalg.norm(np.cross(d, ref), axis=1), np.sum(d * ref, axis=1))
    assert angle.max() < 1e-9  # rad
