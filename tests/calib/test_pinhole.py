"""Tests of rovertrack.calib.pinhole against OpenCV, mrcal and finite differences."""

from __future__ import annotations

import io
import subprocess

import cv2
import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.calib.pinhole import PinholeModel, _distort
from rovertrack.errors import CalibrationError, ShapeError
from tests.support.mrcal_reference import SYSTEM_PYTHON, mrcal_available

W, H = 640, 480

# Realistic models: a plumb-bob lens, a rational one, and every OpenCV term at once.
D5 = (-0.3, 0.1, 1e-3, -1e-3, -0.02)
D8 = (0.8, -0.05, 1e-3, -1e-3, 0.01, 1.1, 0.1, 0.005)
D12 = (-0.3, 0.1, 1e-3, -2e-3, -0.02, 0.01, 0.002, 0.001, 1e-3, 2e-4, -1e-3, 3e-4)
D14 = (*D12, 0.02, -0.03)
DISTORTIONS = {0: (), 4: D5[:4], 5: D5, 8: D8, 12: D12, 14: D14}


def rot(axis_angle: tuple[float, float, float]) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(axis_angle, dtype=np.float64))
    return np.asarray(R)


def pose(axis_angle: tuple[float, float, float], t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot(axis_angle)
    T[:3, 3] = t
    return T


T_POSE = pose((0.1, -0.2, 0.3), (0.5, -0.2, 1.5))


def model(n: int = 5, *, T: np.ndarray | None = None, skew: float = 0.0) -> PinholeModel:
    return PinholeModel(
        500.0,
        505.0,
        321.3,
        238.2,
        skew=skew,
        distortion=DISTORTIONS[n],
        width=W,
        height=H,
        T_frame_from_cam=np.eye(4) if T is None else T,
        frame="rover",
    )


def points_in_view(cam: PinholeModel, n: int, seed: int) -> np.ndarray:
    """Points in ``cam.frame`` whose undistorted normalised radius is < 0.7, 1-6 m away."""
    rng = np.random.default_rng(seed)
    r = 0.7 * np.sqrt(rng.uniform(0.0, 1.0, n))
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    z = rng.uniform(1.0, 6.0, n)
    pc = np.stack([r * np.cos(a) * z, r * np.sin(a) * z, z], axis=1)
    T = cam.T_frame_from_cam
    return pc @ T[:3, :3].T + T[:3, 3]


def edge_pixels(w: int, h: int) -> np.ndarray:
    """Every pixel centre on the edge of a w x h image."""
    u, v = np.arange(float(w)), np.arange(float(h))
    return np.concatenate(
        [
            np.stack([u, np.zeros_like(u)], axis=1),
            np.stack([u, np.full_like(u, h - 1.0)], axis=1),
            np.stack([np.zeros_like(v), v], axis=1),
            np.stack([np.full_like(v, w - 1.0), v], axis=1),
        ]
    )


def cv2_project(cam: PinholeModel, points: np.ndarray) -> np.ndarray:
    T_cam_from_frame = np.linalg.inv(cam.T_frame_from_cam)
    rvec, _ = cv2.Rodrigues(T_cam_from_frame[:3, :3])
    uv, _ = cv2.projectPoints(
        points.reshape(-1, 1, 3), rvec, T_cam_from_frame[:3, 3], cam.K, cam.distortion_coefficients
    )
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


# ---------------------------------------------------------------- construction
def test_smoke_centre_pixel() -> None:
    cam = model(5)
    assert cam.project([0.0, 0.0, 3.0]).tolist() == [321.3, 238.2]
    assert cam.n_distortion == 5
    assert cam.distortion.shape == (14,)
    assert not cam.distortion.flags.writeable
    assert cam.image_size == (W, H)
    assert "PinholeModel 640x480" in repr(cam)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fx": -500.0}, "fx: expected a positive focal length"),
        ({"fy": 0.0}, "fy: expected a positive focal length"),
        ({"cx": float("nan")}, "cx: expected a finite number"),
        ({"skew": "a"}, "skew: expected a finite number"),
        ({"distortion": (0.1, 0.2, 0.3)}, "distortion: expected 0, 4, 5, 8, 12 or 14 .* got 3"),
        ({"distortion": (0.1, np.inf, 0.0, 0.0)}, "distortion: expected finite numbers"),
        ({"distortion": ("a", "b", "c", "d")}, "distortion: expected a sequence of numbers"),
        ({"distortion": (*D12, 2.0, 0.0)}, "tilt angles"),
        ({"width": 0}, "image size"),
        ({"height": 2.5}, "image size"),
        ({"T_frame_from_cam": np.eye(3)}, r"T_frame_from_cam: expected shape \(4, 4\)"),
        ({"T_frame_from_cam": np.diag([1.0, 1.0, -1.0, 1.0])}, "T_frame_from_cam: .*reflection"),
        ({"T_frame_from_cam": np.diag([2.0, 1.0, 1.0, 1.0])}, "T_frame_from_cam: rotation"),
        ({"T_frame_from_cam": 2.0 * np.eye(4)}, "T_frame_from_cam: bottom row"),
    ],
)
def test_bad_parameters(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
    args.update(kwargs)
    kw = {k: args.pop(k) for k in list(args) if k not in ("fx", "fy", "cx", "cy")}
    kw.setdefault("width", W)
    kw.setdefault("height", H)
    with pytest.raises(CalibrationError, match=match):
        PinholeModel(args["fx"], args["fy"], args["cx"], args["cy"], **kw)  # type: ignore[arg-type]


def test_bad_shapes() -> None:
    cam = model(5)
    with pytest.raises(ShapeError, match=r"points: expected shape \(\.\.\., 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ShapeError, match=r"pixels: expected shape \(\.\.\., 2\)"):
        cam.unproject(np.zeros((4, 3)))


def test_leading_dimensions() -> None:
    cam = model(8, T=T_POSE)
    p = points_in_view(cam, 6, seed=1).reshape(2, 3, 3)
    uv, jac = cam.project_jacobian(p)
    assert uv.shape == (2, 3, 2)
    assert jac.shape == (2, 3, 2, 3)
    origins, dirs = cam.unproject(uv)
    assert origins.shape == dirs.shape == (2, 3, 3)


# ------------------------------------------------------------------ projection
@pytest.mark.parametrize("n", sorted(DISTORTIONS))
def test_project_matches_cv2(n: int) -> None:
    cam = model(n, T=T_POSE)
    p = points_in_view(cam, 2000, seed=n)
    uv = cam.project(p)
    assert np.all(np.isfinite(uv))
    assert np.max(np.abs(uv - cv2_project(cam, p))) < 1e-9  # px


def test_skew_matches_cahv() -> None:
    # cv2.projectPoints ignores K[0, 1]; CAHV holds the skew exactly.
    cam = PinholeModel(
        500.0, 505.0, 321.3, 238.2, skew=3.5, width=W, height=H, T_frame_from_cam=T_POSE
    )
    p = points_in_view(cam, 500, seed=3)
    assert np.max(np.abs(cam.project(p) - cam.to_cahv().project(p))) < 1e-9  # px


def test_project_behind_camera_is_nan() -> None:
    cam = model(5, T=T_POSE)
    pc = np.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0], [0.1, 0.0, 1.0]])
    p = pc @ T_POSE[:3, :3].T + T_POSE[:3, 3]
    uv, jac = cam.project_jacobian(p)
    assert np.all(np.isnan(uv[:2])) and np.all(np.isnan(jac[:2]))
    assert np.all(np.isfinite(uv[2])) and np.all(np.isfinite(jac[2]))


def test_radial_limit_is_the_fold() -> None:
    # r (1 + k1 r^2) folds back where 1 + 3 k1 r^2 = 0.
    cam = PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=(-0.3, 0, 0, 0), width=W, height=H)
    r_fold = 1.0 / np.sqrt(0.9)
    assert cam.radius_limit == pytest.approx(r_fold, rel=1e-12)
    a = np.deg2rad(30.0)
    inside = cam.project([[0.999 * r_fold * np.cos(a), 0.999 * r_fold * np.sin(a), 1.0]])
    outside = cam.project([[1.001 * r_fold * np.cos(a), 1.001 * r_fold * np.sin(a), 1.0]])
    assert np.all(np.isfinite(inside))
    assert np.all(np.isnan(outside))


def test_rational_denominator_limit() -> None:
    # 1 + k4 r^2 reaches zero at r = 1 / sqrt(-k4): the radial factor changes sign there
    # unless the map folded before.
    d = (0.0, 0.0, 0.0, 0.0, 0.0, -0.25, 0.0, 0.0)
    cam = PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=d, width=W, height=H)
    # f = r / (1 - r^2 / 4) grows monotonically up to the pole at r = 2.
    assert cam.radius_limit == pytest.approx(2.0, rel=1e-12)
    no_dist = PinholeModel(500.0, 500.0, 320.0, 240.0, width=W, height=H)
    assert no_dist.radius_limit == np.inf
    assert np.all(np.isfinite(no_dist.project([[1e6, 0.0, 1.0]])))


@pytest.mark.parametrize("n", [5, 12, 14])
def test_non_radial_limit_is_where_det_changes_sign(n: int) -> None:
    cam = model(n)
    r_lim = cam.radius_limit
    assert 1.0 < r_lim < 2.0
    a = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)

    def det(r: float) -> np.ndarray:
        pc = np.stack([r * np.cos(a), r * np.sin(a), np.ones_like(a)], axis=1)
        j = cam.project_jacobian(pc)[1][:, :, :2]
        return np.asarray(np.linalg.det(j))

    assert np.all(det(0.999 * r_lim) > 0.0)
    # One step past the limit the distortion map folds somewhere, and points are NaN.
    x, y = 1.001 * r_lim * np.cos(a), 1.001 * r_lim * np.sin(a)
    assert np.any(np.linalg.det(_distort(x, y, cam.distortion)[2]) <= 0.0)
    assert np.all(np.isnan(cam.project(np.stack([x, y, np.ones_like(a)], axis=1))))


@pytest.mark.parametrize("n", [0, 5, 8, 12, 14])
def test_jacobian_matches_finite_differences(n: int) -> None:
    cam = model(n, T=T_POSE, skew=1.5)
    p = points_in_view(cam, 200, seed=10 + n)
    uv, jac = cam.project_jacobian(p)
    assert np.array_equal(uv, cam.project(p))
    h = 1e-6  # m
    num = np.empty_like(jac)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        num[:, :, k] = (cam.project(p + dp) - cam.project(p - dp)) / (2.0 * h)
    assert np.max(np.abs(jac - num)) < 1e-4  # px / m (entries are ~100-1000 px / m)


# ---------------------------------------------------------------- unprojection
@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_unproject_matches_cv2(n: int) -> None:
    cam = model(n)
    rng = np.random.default_rng(20 + n)
    q = rng.uniform([0.0, 0.0], [W - 1.0, H - 1.0], (2000, 2))
    _, d = cam.unproject(q)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 10000, 1e-15)
    ref = cv2.undistortPoints(
        q.reshape(-1, 1, 2), cam.K, cam.distortion_coefficients, criteria=criteria
    ).reshape(-1, 2)
    xy = d[:, :2] / d[:, 2:]
    # Normalised coordinates; 1e-9 is 5e-7 px at fx = 500.
    assert np.max(np.abs(xy - ref)) < 1e-9


@pytest.mark.parametrize("n", [5, 8, 14])
def test_round_trip_whole_image(n: int) -> None:
    cam = model(n, T=T_POSE)
    q = cam.pixel_grid(1.0)
    edges = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
    q = np.concatenate([q, edges])
    origins, d = cam.unproject(q)
    assert np.all(np.isfinite(d))
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert np.allclose(origins, T_POSE[:3, 3], atol=0.0)
    back = cam.project(origins + 2.5 * d)
    assert np.max(np.abs(back - q)) < 1e-6  # px


def test_unproject_outside_domain_is_nan() -> None:
    cam = PinholeModel(500.0, 500.0, 320.0, 240.0, distortion=(-0.3, 0, 0, 0), width=W, height=H)
    # The largest distorted radius is r_fold (1 - 0.3 r_fold^2) = 2 / (3 sqrt(0.9)) = 0.7027.
    q = np.array([[320.0 + 500.0 * 0.70, 240.0], [320.0 + 500.0 * 0.71, 240.0], [np.nan, 1.0]])
    _, d = cam.unproject(q)
    assert np.all(np.isfinite(d[0]))
    assert np.all(np.isnan(d[1:]))
    assert np.max(np.abs(cam.project(d[:1]) - q[:1])) < 1e-6


def test_unproject_beats_cv2_default_iterations() -> None:
    # cv2.undistortPoints stops after 5 fixed-point iterations by default: visibly wrong
    # in the corners of a strongly distorted image; Newton's method is not.
    cam = model(5)
    q = np.array([[0.0, 0.0], [W - 1.0, H - 1.0]])
    ref = cv2.undistortPoints(q.reshape(-1, 1, 2), cam.K, cam.distortion_coefficients)
    ref_px = cam.project(np.concatenate([ref.reshape(-1, 2), np.ones((2, 1))], axis=1))
    _, d = cam.unproject(q)
    assert np.max(np.abs(ref_px - q)) > 0.1  # px
    assert np.max(np.abs(cam.project(d) - q)) < 1e-9  # px


# ------------------------------------------------------------ derived models
def test_transformed_composes_the_pose() -> None:
    cam = model(8, T=T_POSE)
    T_new_from_old = pose((-0.4, 0.2, 0.1), (3.0, 1.0, -2.0))
    moved = cam.transformed(T_new_from_old, frame="site")
    assert moved.frame == "site"
    assert np.allclose(moved.T_frame_from_cam, T_new_from_old @ T_POSE, atol=1e-15)
    p = points_in_view(cam, 300, seed=4)
    p_new = p @ T_new_from_old[:3, :3].T + T_new_from_old[:3, 3]
    assert np.max(np.abs(moved.project(p_new) - cam.project(p))) < 1e-9  # px
    with pytest.raises(ShapeError, match="T_new_from_old"):
        cam.transformed(np.eye(3))


@pytest.mark.parametrize("n", [5, 8, 14])
def test_linearized_inside_has_no_invalid_pixels(n: int) -> None:
    cam = model(n, T=T_POSE)
    lin = cam.linearized()
    assert not lin.has_distortion and lin.skew == 0.0
    assert (lin.cx, lin.cy) == ((W - 1) / 2.0, (H - 1) / 2.0)
    assert lin.fx / lin.fy == pytest.approx(cam.fx / cam.fy, rel=1e-12)
    assert np.array_equal(lin.T_frame_from_cam, cam.T_frame_from_cam)
    o, d = lin.unproject(np.concatenate([lin.pixel_grid(4.0), edge_pixels(W, H)]))
    uv = cam.project(o + d)
    lo, hi = np.array([0.0, 0.0]), np.array([W - 1.0, H - 1.0])
    assert np.all(uv >= lo - 1e-6) and np.all(uv <= hi + 1e-6)
    # Tight: the edge of the new image touches the edge of the old one somewhere.
    margin = np.minimum(uv - lo, hi - uv).min()
    assert abs(margin) < 1e-6  # px
    ref, _ = cv2.getOptimalNewCameraMatrix(
        cam.K, cam.distortion_coefficients, (W, H), 0.0, (W, H), centerPrincipalPoint=True
    )
    assert lin.fx == pytest.approx(ref[0, 0], rel=0.01)


@pytest.mark.parametrize("n", [5, 8, 14])
def test_linearized_all_keeps_every_pixel(n: int) -> None:
    cam = model(n)
    lin = cam.linearized(fov="all", width=800, height=600)
    assert lin.image_size == (800, 600)
    o, d = cam.unproject(np.concatenate([cam.pixel_grid(4.0), edge_pixels(W, H)]))
    uv = lin.project(o + d)
    lo, hi = np.array([0.0, 0.0]), np.array([799.0, 599.0])
    assert np.all(uv >= lo - 1e-6) and np.all(uv <= hi + 1e-6)
    edge = cam.linearized(fov="all")
    _, d_edge = cam.unproject(edge_pixels(W, H))
    uv_edge = edge.project(d_edge)
    margin = np.minimum(uv_edge, np.array([W - 1.0, H - 1.0]) - uv_edge).min()
    assert abs(margin) < 1e-6  # px
    ref, _ = cv2.getOptimalNewCameraMatrix(
        cam.K, cam.distortion_coefficients, (W, H), 1.0, (W, H), centerPrincipalPoint=True
    )
    assert edge.fx == pytest.approx(ref[0, 0], rel=0.02)


def test_linearized_bad_inputs() -> None:
    cam = model(5)
    with pytest.raises(CalibrationError, match="fov: expected 'inside' or 'all'"):
        cam.linearized(fov="most")  # type: ignore[arg-type]
    with pytest.raises(CalibrationError, match="image size"):
        cam.linearized(width=-3)
    off = PinholeModel(500.0, 500.0, -50.0, 240.0, distortion=D5, width=W, height=H)
    with pytest.raises(CalibrationError, match="optical axis"):
        off.linearized()
    linear = PinholeModel(500.0, 500.0, (W - 1) / 2, (H - 1) / 2, width=W, height=H)
    assert linear.linearized() is linear


def test_intrinsics_and_cahv_round_trip() -> None:
    cam = PinholeModel(
        500.0, 505.0, 321.3, 238.2, skew=2.0, width=W, height=H, T_frame_from_cam=T_POSE, frame="f"
    )
    K, T = cam.intrinsics()
    assert np.array_equal(K, [[500.0, 2.0, 321.3], [0.0, 505.0, 238.2], [0.0, 0.0, 1.0]])
    assert np.array_equal(T, T_POSE)
    cahv = cam.to_cahv()
    assert isinstance(cahv, CAHV) and cahv.frame == "f"
    back = PinholeModel.from_cahv(cahv)
    assert back.frame == "f" and back.image_size == (W, H)
    assert np.allclose(back.K, K, atol=1e-9)
    assert np.allclose(back.T_frame_from_cam, T_POSE, atol=1e-12)
    p = points_in_view(cam, 300, seed=5)
    assert np.max(np.abs(cahv.project(p) - cam.project(p))) < 1e-9  # px
    with pytest.raises(CalibrationError, match="to_cahv: the model has distortion"):
        model(5).to_cahv()


def test_parameters() -> None:
    par = model(5, T=T_POSE).parameters()
    assert par["fx"] == 500.0 and par["cy"] == 238.2
    assert par["distortion"] == list(D5)
    assert np.allclose(par["T_frame_from_cam"], T_POSE)
    assert (par["width"], par["height"]) == (W, H)


# ------------------------------------------------------------------------ mrcal
_MRCAL_SCRIPT = r"""
import io, sys
import numpy as np
import mrcal
lensmodel, op = sys.argv[1], sys.argv[2]
intrinsics = np.array([float(x) for x in sys.argv[3].split(",")])
size = (int(sys.argv[4]), int(sys.argv[5]))
m = mrcal.cameramodel(intrinsics=(lensmodel, intrinsics), imagersize=size)
arr = np.load(io.BytesIO(sys.stdin.buffer.read()))
if op == "project":
    out = mrcal.project(arr, *m.intrinsics())
else:
    out = mrcal.unproject(arr, *m.intrinsics(), normalize=True)
buf = io.BytesIO(); np.save(buf, np.asarray(out, dtype=np.float64))
sys.stdout.buffer.write(buf.getvalue())
"""


def mrcal_opencv(cam: PinholeModel, arr: np.ndarray, op: str) -> np.ndarray:
    n = 8 if not np.any(cam.distortion[8:] != 0.0) else 12
    intr = [cam.fx, cam.fy, cam.cx, cam.cy, *cam.distortion[:n].tolist()]
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr, dtype=np.float64))
    res = subprocess.run(
        [
            SYSTEM_PYTHON,
            "-c",
            _MRCAL_SCRIPT,
            f"LENSMODEL_OPENCV{n}",
            op,
            ",".join(repr(x) for x in intr),
            str(cam.width),
            str(cam.height),
        ],
        input=buf.getvalue(),
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr.decode(errors="replace")[-2000:]
    return np.asarray(np.load(io.BytesIO(res.stdout)), dtype=np.float64)


@pytest.mark.skipif(not mrcal_available(), reason="mrcal (system python3-mrcal) is not available")
@pytest.mark.parametrize("n", [8, 12])
def test_matches_mrcal(n: int) -> None:
    cam = model(n)
    p = points_in_view(cam, 500, seed=30 + n)
    assert np.max(np.abs(cam.project(p) - mrcal_opencv(cam, p, "project"))) < 1e-9  # px
    rng = np.random.default_rng(40 + n)
    q = rng.uniform([0.0, 0.0], [W - 1.0, H - 1.0], (500, 2))
    _, d = cam.unproject(q)
    ref = mrcal_opencv(cam, q, "unproject")
    # mrcal solves to its own tolerance: compare as angles (1e-8 rad is 5e-6 px here).
    assert np.max(np.linalg.norm(d - ref, axis=1)) < 1e-8
