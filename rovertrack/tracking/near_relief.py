"""The relief of far templates, measured once the camera is near the rock.

Why. The fine stage (:mod:`rovertrack.tracking.fine`) matches each template pixel where its
own 3D point goes, but a template cut far away gets those points from its own stereo pair,
which resolves no relief there (bench/bench_relief.py: 0.005-0.03 px of disparity beyond
4 m): it follows a smooth surface, and the millimetres the target lies off it stay on the rock
through every re-anchor. Where the target is seen at a grazing angle those millimetres grow
into pixels near the rock: on simulated seed07 (designated 63 deg from the surface normal)
the first four direct matches of the designation's templates already land 0.4-1.7 mm off the
target, and the last mast image, at 1.2 m, ends 3.3 px off. With the simulator's true
surface under the far templates instead (its range maps in place of their stereo points), the
same chain stays within 0.6 mm of the target and ends 0.15-0.33 px off.

What. Near the rock (``relief_rerun_range_m``) the dense stereo of one mast image measures
the surface around the target to a millimetre. :class:`NearSurface` holds those points
(world frame, as that image's estimated pose puts them) and, for an earlier image's camera
model, gives the points of given pixels of that image (:meth:`NearSurface.along`):

* the cloud is moved rigidly so that its point at the target lies on the earlier image's ray
  through that image's own answer (the two images' estimated poses differ by the rover's
  drift, centimetres: far more than the template's footprint's relief);
* it is projected into the earlier image; each pixel's range is the median of the ranges of
  the points projected within ``radius_px`` of it, over the front ones (within ``front_m``
  of the nearest tenth: points the earlier view does not see, behind a rim, are left out);
* pixels with fewer than ``min_points`` points are NaN (unknown).

The runner (:mod:`rovertrack.tracking.run`) then runs the tracker again from the designation
over the images so far with these points as their templates' relief, and goes on with that
tracker; its relief correction near the rock (:mod:`rovertrack.tracking.relief_correction`)
follows as before. seed07's last mast image: 3.33 -> 0.23 px; the benchmark's 55 noise draws
under 1 px: 38 -> 48 (``relief_rerun_range_m`` has the other figures). Pure arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray, as_pixels, as_points
from rovertrack.errors import ShapeError

__all__ = ["NearSurface"]


@dataclass(frozen=True)
class NearSurface:
    """Points of the surface around the target, measured near it (see the module).

    Attributes
    ----------
    points : (N, 3) ndarray
        World points (metres) of the near image's dense stereo; non-finite rows are dropped.
    target : (3,) ndarray
        The world point of the near image's answer (the target, as that image sees it).
    radius_px, min_points, front_m : float, int, float
        The look-up's radius (pixels of the image asked for), fewest points per pixel, and
        how far behind the nearest tenth a point may be and still count (metres).
    """

    points: FloatArray
    target: FloatArray
    radius_px: float = 0.6
    min_points: int = 3
    front_m: float = 0.02

    def __post_init__(self) -> None:
        pts, _ = as_points(self.points, "points")
        object.__setattr__(self, "points", pts[np.all(np.isfinite(pts), axis=1)])
        t = np.asarray(self.target, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            msg = f"target: expected a finite (3,) point, got {t!r}"
            raise ShapeError(msg)
        object.__setattr__(self, "target", t)
        if not self.radius_px > 0 or self.min_points < 1 or not self.front_m > 0:
            msg = (
                f"radius_px, min_points, front_m: expected > 0, >= 1, > 0, got "
                f"{self.radius_px}, {self.min_points}, {self.front_m}"
            )
            raise ShapeError(msg)

    def along(self, model: Any, pixels: ArrayLike, answer: ArrayLike) -> FloatArray:
        """World points (N, 3) seen at ``pixels`` (N, 2) by ``model`` (a camera model in the
        world frame, of an image whose answer, the target, is at pixel ``answer``), NaN where
        the near points do not cover a pixel."""
        from scipy.spatial import cKDTree

        px, _ = as_pixels(pixels, "pixels")
        out = np.full((len(px), 3), np.nan)
        if len(self.points) < self.min_points or len(px) == 0:
            return out
        a = np.asarray(answer, dtype=np.float64).reshape(1, 2)
        origin, ray = (np.asarray(x, dtype=np.float64) for x in model.unproject(a))
        o, d = origin[0], ray[0] / np.linalg.norm(ray[0])
        shift = o + d * float((self.target - o) @ d) - self.target
        P = self.points + shift
        uv = np.asarray(model.project(P), dtype=np.float64)
        lo, hi = px.min(axis=0) - 2 * self.radius_px, px.max(axis=0) + 2 * self.radius_px
        near = np.all(np.isfinite(uv), axis=1) & np.all((uv >= lo) & (uv <= hi), axis=1)
        if int(near.sum()) < self.min_points:
            return out
        P, uv = P[near], uv[near]
        origins, rays = (np.asarray(a, dtype=np.float64) for a in model.unproject(px))
        rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        found = cKDTree(uv).query_ball_point(px, r=self.radius_px)
        for i in range(len(px)):
            idx = np.asarray(found[i], dtype=np.intp)
            if idx.size < self.min_points:
                continue
            r = np.linalg.norm(P[idx] - origins[i], axis=1)
            front = r[r <= np.percentile(r, 10) + self.front_m]
            out[i] = origins[i] + rays[i] * float(np.median(front))
        return out
