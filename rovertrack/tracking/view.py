"""One image's geometry for the tracker: its camera's projection and its stereo relief.

:class:`StereoView` is the runner's :class:`~rovertrack.tracking.fine.ViewGeometry` for a left
capture of a stereo pair: the camera model of the capture in the world frame (the estimated
pose and measured joints, as the rover knows them) for :meth:`StereoView.project`, and for
:meth:`StereoView.surface` the 3D points of given pixels from the pair (the centre's stereo
match, then :func:`~rovertrack.tracking.relief.patch_points`), moved to the world frame by the
estimated pose. The pair (:class:`StereoInputs`: the partner's image, both models and their
rectification) is asked for only when a surface is (at the designation and at re-anchors);
the runner shares it with the 3D check of the same capture.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray

if TYPE_CHECKING:
    from rovertrack.calib.stereo import RectifiedPair
    from rovertrack.datasets import Capture, Traverse
    from rovertrack.tracking.near_relief import NearSurface

__all__ = ["NearView", "StereoInputs", "StereoView"]

# Range limits (metres) of the centre's stereo match.
_MIN_RANGE_M, _MAX_RANGE_M = 0.15, 100.0
# Disparities (px) searched around the 3D target's for the centre.
_SEARCH_PX = 6


class StereoInputs(NamedTuple):
    """A capture's stereo pair: both models in the rover frame, the right image, the pair."""

    left_model: CameraModel
    right_model: CameraModel
    right_image: NDArray[Any]
    pair: RectifiedPair


class StereoView:
    """The geometry of a left capture (see the module docstring).

    Parameters
    ----------
    traverse : Traverse
    capture : Capture
        A left camera's capture.
    image : (H, W) ndarray
        Its image.
    stereo : callable
        Returns the capture's :class:`StereoInputs` (None without a partner) and the
        milliseconds spent making them now (reading the partner's image, rectifying).
    model_world : CameraModel, optional
        The capture's model in the world frame, when the caller has it.
    target_world : (3,) array_like, optional
        The 3D target as last verified (world frame): its disparity starts the centre's
        search (:func:`~rovertrack.tracking.relief.patch_points` ``search_px``); without it,
        or when that search fails, the centre is matched along its row from scratch
        (:func:`~rovertrack.pointing.designate`).

    Attributes
    ----------
    io_ms : float
        Time the last :meth:`surface` spent getting the stereo inputs (the runner's, shared
        with the 3D check), which the tracker does not count as its own.
    """

    def __init__(
        self,
        traverse: Traverse,
        capture: Capture,
        image: NDArray[Any],
        stereo: Callable[[], tuple[StereoInputs | None, float]],
        *,
        model_world: CameraModel | None = None,
        target_world: FloatArray | None = None,
    ) -> None:
        self.tr, self.cap, self.image = traverse, capture, image
        self._stereo = stereo
        self._model: Any = model_world
        self._target = None if target_world is None else np.asarray(target_world, float)
        self.io_ms = 0.0

    @property
    def model(self) -> Any:
        """The capture's camera model in the world frame (estimated pose and joints)."""
        if self._model is None:
            self._model = self.tr.camera_model(self.cap, "world")
        return self._model

    def project(self, points: FloatArray) -> FloatArray:
        """Pixels of world points in this capture (estimated pose and joints)."""
        return np.asarray(self.model.project(np.asarray(points, dtype=np.float64)))

    def surface(self, pixels: FloatArray) -> FloatArray | None:
        """World points under ``pixels`` (N, 2; the centre last), or None (see the module)."""
        from rovertrack.geometry import apply, invert
        from rovertrack.tracking.relief import patch_points

        st, self.io_ms = self._stereo()
        if st is None:
            return None
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        pair = st.pair
        P = None
        if self._target is not None:
            T_rect_from_world = invert(self.cap.T_world_from_rover_est @ pair.T_frame_from_rect)
            z = float(apply(T_rect_from_world, self._target)[2])
            if z > 0:
                disparity = pair.focal_px * pair.baseline_m / z
                P = patch_points(
                    pair, self.image, st.right_image, px, disparity, search_px=_SEARCH_PX
                )
        if P is None:
            P = self._from_scratch(st, px)
        if P is None:
            return None
        known = np.all(np.isfinite(P), axis=1)
        out = np.full_like(P, np.nan)
        out[known] = apply(self.cap.T_world_from_rover_est, P[known])
        return out

    def _from_scratch(self, st: StereoInputs, px: FloatArray) -> FloatArray | None:
        """The points with the centre matched along its row (no guess of its disparity)."""
        from rovertrack.geometry import apply, invert
        from rovertrack.pointing import designate
        from rovertrack.tracking.relief import patch_points

        d = designate(
            self.image,
            st.right_image,
            st.left_model,
            st.right_model,
            px[-1],
            min_range_m=_MIN_RANGE_M,
            max_range_m=_MAX_RANGE_M,
            rectified=st.pair,
        )
        if not d.ok:
            return None
        pair = st.pair
        z = float(apply(invert(pair.T_frame_from_rect), np.asarray(d.point_rover))[2])
        if not z > 0:
            return None
        disparity = pair.focal_px * pair.baseline_m / z
        return patch_points(pair, self.image, st.right_image, px, disparity)


class NearView:
    """An earlier image's geometry with its relief from the surface measured near the rock.

    :meth:`surface` gives the points :class:`~rovertrack.tracking.near_relief.NearSurface`
    finds at the pixels (the cloud aligned on this image's ray through ``answer``, its own
    answer to the target), and this image's own stereo points (``view``) when the near
    points do not cover the centre or the image has no answer; :meth:`project` is the view's.
    """

    def __init__(self, view: StereoView, near: NearSurface, answer: FloatArray | None) -> None:
        self.view, self.near = view, near
        self.answer = None if answer is None else np.asarray(answer, dtype=np.float64)
        self.io_ms = 0.0

    def project(self, points: FloatArray) -> FloatArray:
        """Pixels of world points in this capture (estimated pose and joints)."""
        return self.view.project(points)

    def surface(self, pixels: FloatArray) -> FloatArray | None:
        """World points under ``pixels`` (N, 2; the centre last), NaN where unknown."""
        if self.answer is not None and np.all(np.isfinite(self.answer)):
            got = np.asarray(self.near.along(self.view.model, pixels, self.answer))
            if np.all(np.isfinite(got[-1])):
                self.io_ms = 0.0
                return got
        out = self.view.surface(pixels)
        self.io_ms = self.view.io_ms
        return out
