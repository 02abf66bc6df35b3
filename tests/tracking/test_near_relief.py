"""Far templates' relief from a surface measured near it (tracking/near_relief.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rovertrack.calib.pinhole import PinholeModel
from rovertrack.errors import ShapeError
from rovertrack.tracking.near_relief import NearSurface


def _camera(at: tuple[float, float, float]) -> PinholeModel:
    """A 1000 px focal camera at ``at`` looking along world +x (image u along world -y,
    v along world -z)."""
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # world from camera
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, at
    return PinholeModel(1000.0, 1000.0, 255.5, 255.5, width=512, height=512, T_frame_from_cam=T)


def _wall(bump_m: float, *, step_m: float = 0.0005) -> tuple[np.ndarray, np.ndarray]:
    """A wall x = 2 + bump (a 5 cm wide Gaussian bump of height ``bump_m`` towards -x at the
    origin of y, z), sampled every ``step_m``; and its point at (y, z) = (0, 0)."""
    g = np.arange(-0.12, 0.12 + 1e-12, step_m)
    y, z = np.meshgrid(g, g)
    x = 2.0 - bump_m * np.exp(-(y**2 + z**2) / (2 * 0.025**2))
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    return pts, np.array([2.0 - bump_m, 0.0, 0.0])


def test_points_are_the_surface_on_each_pixel_ray() -> None:
    """A far camera's pixels get the near points' surface where their rays meet it: on a
    bumped wall, the range of each pixel is the wall's along that ray (within the points'
    spacing), the bump's 8 mm are there, and the points lie on the pixels' rays."""
    pts, target = _wall(0.008)
    near = NearSurface(pts, target)
    far = _camera((-4.0, 0.0, 0.0))  # 6 m from the wall
    answer = np.asarray(far.project(target[None]))[0]
    grid = answer + np.stack(np.meshgrid(np.arange(-6, 7), np.arange(-6, 7)), -1).reshape(-1, 2)
    got = near.along(far, grid, answer)
    assert np.all(np.isfinite(got))
    # on each ray
    np.testing.assert_allclose(np.asarray(far.project(got)), grid, atol=1e-6)
    # on the wall: x = 2 - bump(y, z)
    want_x = 2.0 - 0.008 * np.exp(-(got[:, 1] ** 2 + got[:, 2] ** 2) / (2 * 0.025**2))
    np.testing.assert_allclose(got[:, 0], want_x, atol=3e-4)
    centre = got[np.argmin(np.hypot(*(grid - answer).T))]
    np.testing.assert_allclose(centre, target, atol=3e-4)


def test_the_cloud_is_moved_onto_the_ray_of_the_images_own_answer() -> None:
    """The near image's pose estimate differs from a far image's by the rover's drift: the
    points are moved so that the near answer's point lies on the far image's ray through its
    own answer, so the bump's relief lands under that image's target."""
    pts, target = _wall(0.008)
    shifted = pts + np.array([0.0, 0.03, -0.02])  # 3 cm and 2 cm of drift across the view
    near = NearSurface(shifted, target + np.array([0.0, 0.03, -0.02]))
    far = _camera((-4.0, 0.0, 0.0))
    answer = np.asarray(far.project(target[None]))[0]
    got = near.along(far, answer[None], answer)
    # the bump's top (x = 1.992) is under the answer, not the flat wall 3.6 cm away
    assert abs(got[0, 0] - (2.0 - 0.008)) < 3e-4
    np.testing.assert_allclose(np.asarray(far.project(got)), answer[None], atol=1e-6)


def test_points_hidden_from_the_far_view_are_left_out() -> None:
    """Points the far view cannot see (a second surface 10 cm behind the first, seen through
    it by the near camera's cloud) do not pull the range back."""
    pts, target = _wall(0.0)
    behind = pts + np.array([0.10, 0.0, 0.0])
    near = NearSurface(np.vstack([pts, behind, behind]), target)
    far = _camera((-4.0, 0.0, 0.0))
    answer = np.asarray(far.project(target[None]))[0]
    got = near.along(far, answer[None] + [[0.0, 0.0], [3.0, -2.0]], answer)
    np.testing.assert_allclose(got[:, 0], 2.0, atol=5e-5)


def test_pixels_the_points_do_not_cover_are_unknown() -> None:
    pts, target = _wall(0.0)
    near = NearSurface(pts, target)
    far = _camera((-4.0, 0.0, 0.0))
    answer = np.asarray(far.project(target[None]))[0]
    # the wall spans +-0.12 m, 6 m away: +-20 px around the answer
    got = near.along(far, answer[None] + [[0.0, 0.0], [40.0, 0.0], [0.0, -60.0]], answer)
    assert np.all(np.isfinite(got[0])) and np.all(np.isnan(got[1:]))
    # a sparse cloud: fewer than min_points within the radius of every pixel
    sparse = NearSurface(pts[::997], target)
    assert np.all(np.isnan(sparse.along(far, answer[None], answer)))


def test_bad_inputs_name_what_is_wrong() -> None:
    with pytest.raises(ShapeError, match="points"):
        NearSurface(np.zeros((4, 2)), np.zeros(3))
    with pytest.raises(ShapeError, match="target"):
        NearSurface(np.zeros((4, 3)), np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ShapeError, match="radius_px"):
        NearSurface(np.zeros((4, 3)), np.zeros(3), radius_px=0.0)
    # non-finite points (invalid disparities) are dropped
    assert len(NearSurface(np.array([[1.0, 2, 3], [np.nan, 0, 0]]), np.zeros(3)).points) == 1
