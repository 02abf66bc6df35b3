"""Rendering points into a camera with a z-buffer (rovertrack/handoff/reproject.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.calib.cahv import CAHV
from rovertrack.errors import ShapeError
from rovertrack.handoff.reproject import render_points


def _texture(P: np.ndarray) -> np.ndarray:
    """A smooth analytic texture on the plane (intensity as a function of the 3D point)."""
    return 0.5 + 0.3 * np.sin(9.0 * P[..., 0]) * np.cos(7.0 * P[..., 1])


def _pinhole(w: int = 64, f: float = 60.0) -> CAHV:
    K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (w - 1) / 2.0], [0.0, 0.0, 1.0]])
    return CAHV.from_intrinsics(K, np.eye(4), width=w, height=w)


def _plane_points(step: float, z0: float = 1.0, slope: float = 0.3, half: float = 0.9):
    g = np.arange(-half, half + 1e-9, step)
    x, y = np.meshgrid(g, g)
    z = z0 + slope * x
    return np.stack([x, y, z], axis=-1).reshape(-1, 3)


def _ray_plane(model, z0: float = 1.0, slope: float = 0.3) -> np.ndarray:
    """The plane z = z0 + slope x hit by every pixel's ray, (H, W, 3)."""
    o, d = model.unproject(model.pixel_grid().reshape(model.height, model.width, 2))
    n = np.array([-slope, 0.0, 1.0])
    lam = (z0 - o @ n) / (d @ n)
    return o + lam[..., None] * d


def test_a_textured_plane_renders_as_the_camera_sees_it() -> None:
    cam = _pinhole()
    pts = _plane_points(0.004)  # ~4x denser than the pixels' ~16 mm footprint at 1 m
    r = render_points(pts, _texture(pts), cam)
    truth = _texture(_ray_plane(cam))
    assert r.mask[4:-4, 4:-4].all() and r.n_points > 0
    err = np.abs(r.image - truth)[r.mask]
    assert np.median(err) < 0.01 and err.max() < 0.05  # intensity units (contrast 0.6)
    X = _ray_plane(cam)
    dist = np.linalg.norm(X, axis=-1)
    assert np.nanmax(np.abs(r.depth - dist)[r.mask]) < 0.01  # m


def test_a_plane_through_the_cahvore_fisheye() -> None:
    from rovertrack.sim.rover import default_rig

    rig = default_rig(haz_size=(128, 128))
    cam = rig.camera_in("hazcam_front_left")  # rover frame: x forward, z down
    # Ground plane z = 0 (rover frame), textured; points on a fine grid in front of the camera.
    g = np.arange(0.3, 2.5, 0.003)
    h = np.arange(-1.2, 1.2, 0.003)
    x, y = np.meshgrid(g, h)
    pts = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
    r = render_points(pts, _texture(pts), cam)
    oo, dd = cam.unproject(cam.pixel_grid().reshape(128, 128, 2))
    lam = -oo[..., 2] / dd[..., 2]
    hit = oo + lam[..., None] * dd
    seen = (lam > 0) & (hit[..., 0] > 0.35) & (hit[..., 0] < 2.4) & (np.abs(hit[..., 1]) < 1.1)
    assert r.mask[seen].mean() > 0.99
    err = np.abs(r.image - _texture(hit))[seen & r.mask]
    assert np.median(err) < 0.01  # intensity units


def test_the_nearest_surface_hides_the_farther_one() -> None:
    cam = _pinhole()
    near = _plane_points(0.004, z0=1.0, slope=0.0, half=0.2)
    far = _plane_points(0.008, z0=2.0, slope=0.0, half=1.2)
    pts = np.concatenate([far, near])
    inten = np.concatenate([np.full(len(far), 0.8), np.full(len(near), 0.2)])
    r = render_points(pts, inten, cam)
    c = 31  # the image centre sees the near square (+-12 px), the edges the far plane
    assert np.allclose(r.image[c - 8 : c + 8, c - 8 : c + 8], 0.2, atol=1e-6)
    assert np.allclose(r.image[:8, :8], 0.8, atol=1e-6)
    assert abs(float(r.depth[c, c]) - 1.0) < 0.01


def test_small_holes_are_filled_large_ones_stay_invalid() -> None:
    cam = _pinhole()
    rng = np.random.default_rng(3)
    pts = _plane_points(0.004, slope=0.0)
    # Drop 60 % of the points at random (small gaps) and every point of a disc (a large hole).
    keep = rng.random(len(pts)) > 0.6
    sparse = _plane_points(0.03, slope=0.0)  # sparser than the ~17 mm pixel footprint
    disc = np.hypot(sparse[:, 0], sparse[:, 1]) < 0.15  # ~9 px radius at 1 m
    r = render_points(sparse[~disc], _texture(sparse[~disc]), cam)
    assert r.mask[4:10, 4:60].all()  # gaps between samples filled
    assert not r.mask[28:36, 28:36].any()  # the disc stays without data
    r0 = render_points(sparse[~disc], _texture(sparse[~disc]), cam, fill_passes=0)
    assert r0.mask.sum() < r.mask.sum()
    assert render_points(pts[keep], _texture(pts[keep]), cam).mask[4:-4, 4:-4].all()


def test_nothing_in_view_gives_an_empty_rendering() -> None:
    cam = _pinhole()
    behind = _plane_points(0.05, z0=-1.0, slope=0.0)
    r = render_points(behind, np.ones(len(behind)), cam)
    assert r.n_points == 0 and not r.mask.any() and r.coverage == 0.0
    r = render_points(np.full((3, 3), np.nan), np.ones(3), cam)
    assert r.n_points == 0


def test_bad_shapes_are_named() -> None:
    cam = _pinhole()
    with pytest.raises(ShapeError, match=r"points: expected shape \(N, 3\)"):
        render_points(np.zeros((4, 2)), np.zeros(4), cam)
    with pytest.raises(ShapeError, match=r"intensities: expected shape \(4,\)"):
        render_points(np.zeros((4, 3)), np.zeros(5), cam)
