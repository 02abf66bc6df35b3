"""Tests of rovertrack.calib.cahvore."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.cahvore import CAHVORE
from rovertrack.errors import CalibrationError
from tests.support.mrcal_reference import (
    cahvor_text,
    mrcal_available,
    mrcal_project,
    mrcal_unproject,
)

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
M2020 = REAL / "m2020"

RANGES_M = (0.5, 1.0, 3.0, 10.0, 50.0)


# ----------------------------------------------------------------------------- helpers
def rotation(rng: np.random.Generator, max_deg: float = 180.0) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * np.deg2rad(rng.uniform(0.0, max_deg))).as_matrix()


def chi_of(theta: float, lin: float) -> float:
    if lin > 1e-15:
        return float(np.tan(lin * theta) / lin)
    if lin < -1e-15:
        return float(np.sin(lin * theta) / lin)
    return theta


def hazcam(
    rng: np.random.Generator,
    model_type: int,
    linearity: float | None = None,
    *,
    max_rot_deg: float = 180.0,
    e_scale: float = 1.0,
    hfov_deg: float = 120.0,
) -> CAHVORE:
    """A MER-like fish-eye body camera: 1024 x 1024, ~120 deg, O a few deg off A, mm-scale E."""
    R = rotation(rng, max_rot_deg)
    x, y, a = R[:, 0], R[:, 1], R[:, 2]
    r = np.array([rng.uniform(-2e-4, 2e-4), rng.uniform(0.01, 0.02), rng.uniform(-0.004, -0.002)])
    lin = {1: 1.0, 2: 0.0}.get(model_type, linearity)
    assert lin is not None
    chi = chi_of(np.deg2rad(hfov_deg / 2.0), lin)
    hs = 512.0 / (chi * (1.0 + r[0] + r[1] * chi**2 + r[2] * chi**4))
    hc, vc = 511.5 + rng.normal(0.0, 3.0, size=2)
    tilt = Rotation.from_rotvec(rng.normal(size=3) * np.deg2rad(1.5)).as_matrix()
    e = e_scale * np.array(
        [rng.uniform(-2e-3, 2e-3), rng.uniform(-5e-3, 5e-3), rng.uniform(-3e-3, 3e-3)]
    )
    return CAHVORE(
        rng.normal(size=3),
        a,
        hs * x + hc * a,
        hs * rng.uniform(0.995, 1.005) * y + vc * a,
        tilt @ a,
        r,
        e,
        model_type=model_type,
        linearity=linearity,
        width=1024,
        height=1024,
        frame="rover",
    )


def image_pixels(cam: CAHVORE, step: float) -> np.ndarray:
    """A grid over the image plus its outer edges and corners."""
    w, h = cam.width, cam.height
    us = np.linspace(-0.5, w - 0.5, 65)
    vs = np.linspace(-0.5, h - 0.5, 65)
    edges = np.concatenate(
        [
            np.column_stack([us, np.full_like(us, -0.5)]),
            np.column_stack([us, np.full_like(us, h - 0.5)]),
            np.column_stack([np.full_like(vs, -0.5), vs]),
            np.column_stack([np.full_like(vs, w - 0.5), vs]),
        ]
    )
    return np.concatenate([cam.pixel_grid(step), edges])


def assert_round_trip(cam: CAHVORE, q: np.ndarray, rng: np.random.Generator) -> None:
    origins, dirs = cam.unproject(q)
    assert np.all(np.isfinite(dirs)), "a pixel of the image is outside the model's domain"
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    ranges: list[float | np.ndarray] = [*RANGES_M, rng.uniform(0.5, 50.0, size=(len(q), 1))]
    for s in ranges:
        err = np.abs(cam.project(origins + s * dirs) - q).max()
        assert err < 1e-6, f"round trip at s = {np.mean(s):.2f} m: {err:.2e} px"


def m2020_model(name_prefix: str, width: int, height: int) -> CAHVORE:
    path = next(M2020.glob(f"{name_prefix}*-metadata.json"))
    parts = json.loads(path.read_text())["camera_model_component_list"].split(";")
    vecs = [np.array([float(x) for x in p.strip("()").split(",")]) for p in parts[:7]]
    return CAHVORE(
        *vecs,
        model_type=int(parts[7]),
        linearity=float(parts[8]),
        width=width,
        height=height,
    )


def reference_project(cam: CAHVORE, points: np.ndarray) -> np.ndarray:
    """JPL's equations point by point, with a bracketing root finder instead of Newton."""
    e0, e1, e2 = cam.e
    r0, r1, r2 = cam.r
    lin = cam.linearity
    assert lin is not None
    out = []
    for P in points:
        p = P - cam.c
        zeta = float(p @ cam.o)
        lam = p - zeta * cam.o
        lnorm = float(np.linalg.norm(lam))

        def F(t: float, zeta: float = zeta, lnorm: float = lnorm) -> float:
            e_t = e0 + e1 * t**2 + e2 * t**4
            return float(zeta * np.sin(t) - lnorm * np.cos(t) - (t - np.sin(t)) * e_t)

        t0 = float(np.arctan2(lnorm, zeta))
        theta = brentq(F, max(t0 - 0.05, 1e-12), t0 + 0.05, xtol=1e-15, rtol=1e-15)
        chi = chi_of(theta, lin)
        pp = (lnorm / chi) * cam.o + (1.0 + r0 + r1 * chi**2 + r2 * chi**4) * lam
        out.append([pp @ cam.h / (pp @ cam.a), pp @ cam.v / (pp @ cam.a)])
    return np.array(out)


def kwargs_of(cam: CAHVORE, **changes: Any) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "c": cam.c,
        "a": cam.a,
        "h": cam.h,
        "v": cam.v,
        "o": cam.o,
        "r": cam.r,
        "e": cam.e,
        "model_type": cam.model_type,
        "linearity": cam.linearity,
        "width": cam.width,
        "height": cam.height,
    }
    kw.update(changes)
    return kw


# ------------------------------------------------------------------------ construction
def test_effective_linearity_and_parameters() -> None:
    rng = np.random.default_rng(1)
    cam = hazcam(rng, 2)
    assert cam.linearity == 0.0
    assert CAHVORE(**kwargs_of(cam, model_type=1, linearity=None)).linearity == 1.0
    assert CAHVORE(**kwargs_of(cam, model_type=3, linearity=0.4)).linearity == 0.4
    params = cam.parameters()
    assert set(params) == {
        "C", "A", "H", "V", "O", "R", "E", "model_type", "linearity", "hs", "hc", "vs", "vc"
    }  # fmt: skip
    assert params["model_type"] == 2
    assert params["linearity"] == 0.0
    np.testing.assert_allclose(params["E"], cam.e)
    assert abs(params["hc"] - 511.5) < 15.0
    assert abs(np.linalg.norm(params["O"]) - 1.0) < 1e-15
    json.dumps(params)  # plain Python values
    assert repr(cam) == "<CAHVORE 1024x1024 frame='rover'>"


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"h": "a_parallel"}, "H"),
        ({"model_type": 4}, "model_type"),
        ({"model_type": 0}, "model_type"),
        ({"model_type": 2.5}, "model_type"),
        ({"model_type": "fisheye"}, "model_type"),
        ({"model_type": True}, "model_type"),
        ({"model_type": 1, "linearity": 0.5}, "linearity"),
        ({"model_type": 2, "linearity": 1.0}, "linearity"),
        ({"model_type": 3, "linearity": None}, "linearity"),
        ({"model_type": 3, "linearity": float("nan")}, "linearity"),
        ({"model_type": 3, "linearity": "x"}, "linearity"),
        ({"e": [1e-3, float("inf"), 0.0]}, "E"),
        ({"e": [1e-3, 0.0]}, "E"),
        ({"r": [-1.0, 0.0, 0.0]}, "R"),
        ({"o": [0.0, 0.0, 2.0]}, "O"),
        ({"o": "perpendicular"}, "O"),
        ({"c": [0.0, float("nan"), 0.0]}, "C"),
        ({"width": 0}, "image size"),
    ],
)
def test_bad_inputs_name_the_key(changes: dict[str, Any], key: str) -> None:
    cam = hazcam(np.random.default_rng(2), 2)
    if changes.get("h") == "a_parallel":
        changes["h"] = 300.0 * cam.a
    if changes.get("o") == "perpendicular":
        changes["o"] = cam.h - (cam.h @ cam.a) * cam.a
        changes["o"] /= np.linalg.norm(changes["o"])
    with pytest.raises(CalibrationError, match=rf"^{key}"):
        CAHVORE(**kwargs_of(cam, **changes))


# --------------------------------------------------------------------------- projection
@pytest.mark.parametrize(("model_type", "linearity"), [(2, None), (3, 0.3), (3, 0.5), (3, 0.7)])
def test_project_matches_reference_equations(model_type: int, linearity: float | None) -> None:
    rng = np.random.default_rng(3)
    cam = hazcam(rng, model_type, linearity)
    origins, dirs = cam.unproject(image_pixels(cam, 128.0))
    pts = origins + rng.uniform(0.5, 20.0, size=(len(dirs), 1)) * dirs
    ref = reference_project(cam, pts)
    np.testing.assert_allclose(cam.project(pts), ref, rtol=0, atol=1e-8)


@pytest.mark.parametrize(
    ("model_type", "linearity", "seed"),
    [(2, None, 4), (2, None, 5), (3, 0.3, 6), (3, 0.5, 7), (3, 0.7, 8)],
)
def test_round_trip_fisheye_hazcam(model_type: int, linearity: float | None, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = hazcam(rng, model_type, linearity)
    hfov, vfov = np.degrees(cam.field_of_view())
    assert abs(hfov - 120.0) < 1.0 and abs(vfov - 120.0) < 1.5
    assert_round_trip(cam, image_pixels(cam, 8.0), rng)


def test_rays_pass_through_the_points() -> None:
    rng = np.random.default_rng(9)
    cam = hazcam(rng, 3, 0.6)
    _, dirs = cam.unproject(image_pixels(cam, 64.0))
    pts = cam.c + rng.uniform(0.5, 30.0, size=(len(dirs), 1)) * dirs
    origins, rays = cam.unproject(cam.project(pts))
    off = pts - origins
    miss = np.linalg.norm(off - np.sum(off * rays, axis=1, keepdims=True) * rays, axis=1)
    assert miss.max() < 1e-9  # metres
    # The pupil moves: the origins are not all C, but stay on the optical axis.
    shift = (origins - cam.c) @ cam.o
    assert np.ptp(shift) > 1e-5
    np.testing.assert_allclose(origins, cam.c + shift[:, None] * cam.o, atol=1e-15)


def test_zero_e_is_central() -> None:
    rng = np.random.default_rng(10)
    cam = hazcam(rng, 2, e_scale=0.0)
    origins, dirs = cam.unproject(image_pixels(cam, 64.0))
    np.testing.assert_array_equal(origins, np.broadcast_to(cam.c, origins.shape))
    q1 = cam.project(cam.c + 0.3 * dirs)
    q2 = cam.project(cam.c + 30.0 * dirs)
    assert np.abs(q1 - q2).max() < 1e-9


def test_leading_dimensions_are_kept() -> None:
    cam = hazcam(np.random.default_rng(11), 2)
    q = cam.pixel_grid(128.0).reshape(8, 8, 2)
    origins, dirs = cam.unproject(q)
    assert origins.shape == dirs.shape == (8, 8, 3)
    uv, jac = cam.project_jacobian(origins + 2.0 * dirs)
    assert uv.shape == (8, 8, 2) and jac.shape == (8, 8, 2, 3)
    np.testing.assert_allclose(uv, q, atol=1e-8)


@pytest.mark.parametrize(
    ("model_type", "linearity", "seed"), [(1, None, 12), (2, None, 13), (3, 0.5, 14)]
)
def test_jacobian_matches_central_differences(
    model_type: int, linearity: float | None, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    cam = hazcam(rng, model_type, linearity, hfov_deg=120.0 if model_type != 1 else 90.0)
    origins, dirs = cam.unproject(image_pixels(cam, 64.0))
    pts = origins + rng.uniform(0.5, 20.0, size=(len(dirs), 1)) * dirs
    uv, jac = cam.project_jacobian(pts)
    np.testing.assert_allclose(uv, cam.project(pts), rtol=0, atol=1e-12)
    assert np.all(np.isfinite(jac))
    step = 1e-5 * np.linalg.norm(pts - cam.c, axis=1, keepdims=True)
    fd = np.empty_like(jac)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = 1.0
        fd[:, :, k] = (cam.project(pts + step * dp) - cam.project(pts - step * dp)) / (2 * step)
    scale = np.abs(jac).max(axis=(1, 2), keepdims=True)
    assert (np.abs(jac - fd) / scale).max() < 1e-5


def test_jacobian_on_the_optical_axis() -> None:
    rng = np.random.default_rng(15)
    cam = hazcam(rng, 2)
    pts = cam.c + np.array([1.0, 5.0])[:, None] * cam.o  # theta = 0 exactly
    _, jac = cam.project_jacobian(pts)
    step = 1e-6
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = step
        fd = (cam.project(pts + dp) - cam.project(pts - dp)) / (2 * step)
        np.testing.assert_allclose(jac[:, :, k], fd, rtol=0, atol=1e-5 * np.abs(jac).max())


# ---------------------------------------------------------------------- domain and NaN
@pytest.mark.parametrize(("model_type", "linearity"), [(1, None), (2, None), (3, 0.4), (3, 0.8)])
def test_nan_behind_the_camera(model_type: int, linearity: float | None) -> None:
    rng = np.random.default_rng(16)
    cam = hazcam(rng, model_type, linearity, hfov_deg=90.0)
    pts = np.array([cam.c - 2.0 * cam.o, cam.c - 0.1 * cam.o, cam.c, cam.c + 2.0 * cam.o])
    uv, jac = cam.project_jacobian(pts)
    assert np.isnan(uv[:3]).all() and np.isnan(jac[:3]).all()
    assert np.isfinite(uv[3]).all() and np.isfinite(jac[3]).all()


def test_nan_behind_the_image_plane() -> None:
    # O tilted 40 deg towards +x; rays 60 and 100 deg beyond O (100 and 140 deg from A): the
    # second one is inside the fish-eye's angular domain but bends behind the image plane.
    tilt = np.deg2rad(40.0)
    c, a, h, v, o, r, e = np.array(
        [
            [0, 0, 0],
            [0, 0, 1],
            [400, 0, 511.5],
            [0, 400, 511.5],
            [np.sin(tilt), 0, np.cos(tilt)],
            [0, 0, 0],
            [0, 0, 0],
        ]
    )
    cam = CAHVORE(c, a, h, v, o, r, e, model_type=2, width=1024, height=1024)
    off_axis = np.deg2rad([140.0, 100.0])  # from A, in the x-z plane
    pts = np.column_stack([np.sin(off_axis), np.zeros(2), np.cos(off_axis)])
    uv = cam.project(pts)
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


def test_perspective_type_stops_at_90_degrees() -> None:
    rng = np.random.default_rng(17)
    base = hazcam(rng, 1, hfov_deg=90.0)
    cam = CAHVORE(**kwargs_of(base, r=[0.0, 0.0, 0.0]))  # the angle map alone limits it
    assert cam.max_incidence_angle == pytest.approx(np.pi / 2)
    side = np.cross(cam.o, cam.h)
    side /= np.linalg.norm(side)
    angles = np.deg2rad([80.0, 89.0, 90.5, 100.0, 150.0])
    pts = cam.c + 3.0 * (np.cos(angles)[:, None] * cam.o + np.sin(angles)[:, None] * side)
    ok = np.isfinite(cam.project(pts)).all(axis=1)
    assert ok.tolist() == [True, True, False, False, False]


@pytest.mark.parametrize(("model_type", "linearity"), [(2, None), (3, 0.7)])
def test_nan_beyond_the_field_of_view(model_type: int, linearity: float | None) -> None:
    rng = np.random.default_rng(18)
    base = hazcam(rng, model_type, linearity)
    # A strong r2 folds the radial polynomial back: its turning point ends the domain.
    cam = CAHVORE(**kwargs_of(base, r=[0.0, 0.02, -0.02]))
    theta_max = cam.max_incidence_angle
    assert np.deg2rad(60.0) < theta_max < np.deg2rad(120.0)
    side = np.cross(cam.o, cam.v)
    side /= np.linalg.norm(side)
    # The pupil shift moves the incidence angle off the angle seen from C (here < 0.02 rad).
    angles = theta_max + np.array([-0.1, -0.04, 0.04, 0.1, 0.3])
    pts = cam.c + 4.0 * (np.cos(angles)[:, None] * cam.o + np.sin(angles)[:, None] * side)
    ok = np.isfinite(cam.project(pts)).all(axis=1)
    assert ok.tolist() == [True, True, False, False, False]
    # The image of the domain's edge bounds the pixels that unproject.
    q_in = cam.project(pts[:2])
    centre = np.array([cam.hc, cam.vc])
    q_far = centre + 1.5 * (q_in - centre)
    _, d_in = cam.unproject(q_in)
    _, d_far = cam.unproject(q_far)
    assert np.isfinite(d_in).all() and np.isnan(d_far).all()


def test_type_3_angle_limit() -> None:
    rng = np.random.default_rng(19)
    cam = CAHVORE(**kwargs_of(hazcam(rng, 3, 0.8), r=[0.0, 0.0, 0.0]))
    assert cam.max_incidence_angle == pytest.approx(np.pi / 1.6)  # L theta < pi / 2
    cam = CAHVORE(**kwargs_of(hazcam(rng, 3, 0.3), r=[0.0, 0.0, 0.0]))
    assert cam.max_incidence_angle == pytest.approx(np.pi)


# --------------------------------------------------------------------------- transforms
def test_transformed_consistency() -> None:
    rng = np.random.default_rng(20)
    cam = hazcam(rng, 3, 0.5)
    T = np.eye(4)
    T[:3, :3] = rotation(rng)
    T[:3, 3] = rng.normal(size=3)
    moved = cam.transformed(T, frame="site")
    assert moved.frame == "site" and moved.model_type == 3 and moved.linearity == 0.5
    np.testing.assert_array_equal(moved.e, cam.e)
    np.testing.assert_array_equal(moved.r, cam.r)
    origins, dirs = cam.unproject(image_pixels(cam, 64.0))
    pts = origins + rng.uniform(0.5, 20.0, size=(len(dirs), 1)) * dirs
    pts_new = pts @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(moved.project(pts_new), cam.project(pts), rtol=0, atol=1e-8)
    q = cam.project(pts)
    o2, d2 = moved.unproject(q)
    np.testing.assert_allclose(o2, origins @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(d2, dirs @ T[:3, :3].T, atol=1e-12)
    back = moved.transformed(np.linalg.inv(T))
    np.testing.assert_allclose(back.project(pts), cam.project(pts), rtol=0, atol=1e-8)


# ------------------------------------------------------------ CAHVOR as a special case
def cahvor_formula(cam: CAHVORE, pts: np.ndarray) -> np.ndarray:
    """reference.md: zeta, lambda, tau, mu, p' = p + mu lambda, then CAHV."""
    p = pts - cam.c
    zeta = p @ cam.o
    lam = p - zeta[:, None] * cam.o
    tau = np.sum(lam * lam, axis=1) / zeta**2
    mu = cam.r[0] + cam.r[1] * tau + cam.r[2] * tau**2
    pp = p + mu[:, None] * lam
    return np.column_stack([pp @ cam.h, pp @ cam.v]) / (pp @ cam.a)[:, None]


def test_type_1_without_pupil_terms_is_cahvor() -> None:
    rng = np.random.default_rng(21)
    cam = hazcam(rng, 1, e_scale=0.0, hfov_deg=90.0)
    origins, dirs = cam.unproject(image_pixels(cam, 32.0))
    pts = origins + rng.uniform(0.5, 50.0, size=(len(dirs), 1)) * dirs
    np.testing.assert_allclose(cam.project(pts), cahvor_formula(cam, pts), rtol=0, atol=1e-9)


def test_type_1_without_pupil_terms_equals_cahvor_class() -> None:
    try:
        module = importlib.import_module("rovertrack.calib.cahvor")
    except ImportError as err:
        pytest.skip(f"rovertrack.calib.cahvor is not importable yet ({err})")
    rng = np.random.default_rng(22)
    cam = hazcam(rng, 1, e_scale=0.0, hfov_deg=90.0)
    ref = module.CAHVOR(cam.c, cam.a, cam.h, cam.v, cam.o, cam.r, width=1024, height=1024)
    q = image_pixels(cam, 32.0)
    origins, dirs = cam.unproject(q)
    o_ref, d_ref = ref.unproject(q)
    np.testing.assert_allclose(origins, o_ref, atol=1e-12)
    np.testing.assert_allclose(dirs, d_ref, atol=1e-10)
    pts = origins + rng.uniform(0.5, 50.0, size=(len(dirs), 1)) * dirs
    np.testing.assert_allclose(cam.project(pts), ref.project(pts), rtol=0, atol=1e-8)
    _, jac = cam.project_jacobian(pts)
    _, jac_ref = ref.project_jacobian(pts)
    np.testing.assert_allclose(jac, jac_ref, rtol=1e-8, atol=1e-8)


# ------------------------------------------------------------------- mrcal as referee
needs_mrcal = pytest.mark.skipif(not mrcal_available(), reason="mrcal (system python3) absent")


@needs_mrcal
@pytest.mark.parametrize(
    ("model_type", "linearity", "seed"), [(2, None, 23), (3, 0.4, 24), (3, 0.65, 25)]
)
def test_against_mrcal(model_type: int, linearity: float | None, seed: int) -> None:
    rng = np.random.default_rng(seed)
    # mrcal re-expresses the model as a rotation (as Rodrigues r, ~1e-11 rad of rounding)
    # and a pinhole core; moderate rotations keep its own rounding well below 1e-6 px.
    cam = hazcam(rng, model_type, linearity, max_rot_deg=60.0)
    text = cahvor_text(cam.c, cam.a, cam.h, cam.v, cam.o, cam.r, cam.e, linearity=cam.linearity)
    assert f"CAHVORE3,{cam.linearity!r} = general" in text

    # Projection. mrcal (2.2) normalises the camera-frame point to unit length before the
    # CAHVORE equations, so it equals this model at 1 m from C and is blind to range.
    q = image_pixels(cam, 128.0)
    _, dirs = cam.unproject(q)
    unit_pts = cam.c + dirs
    np.testing.assert_allclose(mrcal_project(text, unit_pts), cam.project(unit_pts), atol=1e-6)
    far = mrcal_project(text, cam.c + 5.0 * dirs)
    np.testing.assert_allclose(far, cam.project(unit_pts), atol=1e-6)
    assert np.abs(far - cam.project(cam.c + 5.0 * dirs)).max() > 1e-3  # the pupil parallax

    # Unprojection: mrcal's unit direction points from C to our ray's point at 1 m from C.
    sel = q[rng.choice(len(q), size=40, replace=False)]
    v_mrcal = mrcal_unproject(text, sel)
    origins, rays = cam.unproject(sel)
    w = origins - cam.c
    b = np.sum(w * rays, axis=1)
    s = -b + np.sqrt(b * b - np.sum(w * w, axis=1) + 1.0)
    v_ours = w + s[:, None] * rays
    angle = np.linalg.norm(np.cross(v_mrcal, v_ours), axis=1)
    assert angle.max() < 1e-8  # rad


# -------------------------------------------------------------- real Mars 2020 models
@pytest.mark.real_data
@pytest.mark.skipif(not M2020.exists(), reason="../shared/data/real is absent")
@pytest.mark.parametrize(
    ("prefix", "width", "height"),
    [
        # Left: hc, vc = 2594.8, 1942.7 and hs = 2958: a full-frame 5120 x 3840 model,
        # although its JSON says 1288 x 968 at scale 1.
        ("NLF_", 5120, 3840),
        # Right: hc, vc = 17.2, 974.0 and hs = 1475: its own 1288 x 968 image, a subframe
        # (subframe_rect 2545, 1, 2576, 1936) binned by 2.
        ("NRF_", 1288, 968),
    ],
)
def test_round_trip_mars2020_navcam(prefix: str, width: int, height: int) -> None:
    cam = m2020_model(prefix, width, height)
    assert cam.model_type == 2 and cam.linearity == 0.0
    assert -0.5 < cam.hc < width - 0.5 + 20 and -0.5 < cam.vc < height - 0.5 + 20
    rng = np.random.default_rng(26)
    assert_round_trip(cam, image_pixels(cam, max(width, height) / 48.0), rng)


@pytest.mark.real_data
@pytest.mark.skipif(not M2020.exists(), reason="../shared/data/real is absent")
def test_mars2020_left_field_of_view() -> None:
    cam = m2020_model("NLF_", 5120, 3840)
    hfov, vfov = np.degrees(cam.field_of_view())
    assert abs(hfov - 96.0) < 1.5 and abs(vfov - 73.0) < 1.5  # Perseverance Navcam: 96 x 73


# --------------------------------------------------------------------------- linearized
def pixels_land_inside(cam: CAHVORE | CAHV, src: CAHVORE | CAHV, q: np.ndarray) -> np.ndarray:
    """Pixels of ``src`` mapped (at infinity, through its rays) into ``cam``."""
    _, d = src.unproject(q)
    return cam.project(src.c + 1e6 * d)


@pytest.mark.parametrize(("model_type", "linearity", "seed"), [(2, None, 27), (3, 0.5, 28)])
def test_linearized_inside_has_no_invalid_pixels(
    model_type: int, linearity: float | None, seed: int
) -> None:
    cam = hazcam(np.random.default_rng(seed), model_type, linearity)
    lin = cam.linearized()
    assert isinstance(lin, CAHV) and lin.image_size == (1024, 1024) and lin.frame == "rover"
    np.testing.assert_array_equal(lin.c, cam.c)
    np.testing.assert_allclose(lin.a, cam.a / np.linalg.norm(cam.a), atol=1e-15)
    K, _ = lin.intrinsics()
    assert abs(K[0, 1]) < 1e-9  # H and V perpendicular
    assert (lin.hc, lin.vc) == pytest.approx((511.5, 511.5), abs=1e-9)
    assert lin.vs / lin.hs == pytest.approx(cam.vs / cam.hs, rel=1e-12)
    q = pixels_land_inside(cam, lin, lin.pixel_grid(1.0))
    assert np.isfinite(q).all()
    assert q.min() >= -0.5 and q[:, 0].max() <= 1023.5 and q[:, 1].max() <= 1023.5
    # Tight: the linear image touches the original border somewhere.
    gap = np.minimum(q + 0.5, 1023.5 - q).min()
    assert gap < 1.5
    hfov, _ = np.degrees(lin.field_of_view())
    assert 100.0 < hfov < 120.0


def test_linearized_all_covers_the_image() -> None:
    rng = np.random.default_rng(29)
    cam = hazcam(rng, 3, 0.6, hfov_deg=80.0)  # narrow enough for a perspective image
    lin = cam.linearized(fov="all", width=800, height=600)
    assert lin.image_size == (800, 600)
    assert (lin.hc, lin.vc) == pytest.approx((399.5, 299.5), abs=1e-9)
    q = pixels_land_inside(lin, cam, image_pixels(cam, 16.0))
    assert np.isfinite(q).all()
    assert q.min() >= -0.5 and q[:, 0].max() <= 799.5 and q[:, 1].max() <= 599.5
    gap = min(
        (q[:, 0] + 0.5).min(), 799.5 - q[:, 0].max(), (q[:, 1] + 0.5).min(), 599.5 - q[:, 1].max()
    )
    assert gap < 1.0
    inside = cam.linearized(fov="inside", width=800, height=600)
    assert inside.hs > lin.hs  # the inside image is the narrower one


def test_linearized_all_clamps_a_wide_field() -> None:
    cam = hazcam(np.random.default_rng(30), 2, hfov_deg=170.0)
    lin = cam.linearized(fov="all")
    hfov, vfov = np.degrees(lin.field_of_view())
    assert max(hfov, vfov) == pytest.approx(150.0, abs=0.01)


def test_linearized_bad_requests() -> None:
    cam = hazcam(np.random.default_rng(31), 2)
    with pytest.raises(CalibrationError, match="fov"):
        cam.linearized(fov="most")  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match="image size"):
        cam.linearized(width=-3)
    # A subframe whose principal point lies outside it cannot be centred on A.
    off = CAHVORE(**kwargs_of(cam, h=cam.h + 700.0 * cam.a))
    with pytest.raises(CalibrationError, match="inside"):
        off.linearized(fov="inside")
    assert np.isfinite(off.linearized(fov="all").hs)
