"""What a handoff takes and gives: :class:`HandoffParams`, :class:`HandoffResult`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.handoff.geometric import EXTRINSIC_SIGMA_M, EXTRINSIC_SIGMA_RAD
from rovertrack.handoff.match import MatchParams
from rovertrack.handoff.reproject import Rendering
from rovertrack.handoff.stereo import StereoParams

__all__ = ["METHODS", "HandoffParams", "HandoffResult", "HandoffStatus", "Method", "scaled_params"]

Method = Literal["image", "geometric", "registration", "combined"]
METHODS: tuple[str, ...] = ("image", "geometric", "registration", "combined")
HandoffStatus = Literal["ok", "failed"]


@dataclass(frozen=True)
class HandoffParams:
    """Parameters of the handoff.

    Attributes
    ----------
    stereo : StereoParams
        Dense stereo of the mast (and, for registration, the body) pair; its depth interval is
        replaced by ``depth_interval`` times the target's depth when that is set.
    depth_interval : (float, float) or None
        Depths matched by the stereo, as multiples of the target's depth from the left camera
        (default 0.7 to 2.0: the ground around a target seen from above, within the region of
        interest).
    match : MatchParams
    n_sigma, min_search_half_px, max_search_half_px : float
        The search window: the ``n_sigma`` box of the prior's covariance, clamped.
    extrinsic_sigma_rad, extrinsic_sigma_m : float
        Assumed 1-sigma error of the logged mast-to-body extrinsic (prior covariance).
    combined_search_half_px : float
        Half size of the window around the registration's projection (``"combined"``).
    registration_voxel_m : float
    registration_method : str
        :func:`rovertrack.registration.register`'s method, from the logged extrinsic (the
        prior is good to a degree, so no global search): ``"colored"`` ICP, whose
        intensities pin the nearly flat ground patches that geometry alone lets slide (on the
        benchmark's handoff clouds: 0.58 px median against 0.97 px for
        ``"point_to_plane"``). A correction whose projection of the target leaves the prior's
        search window is rejected (``"registration_outside_prior"``).
    saturation : float
        Body pixels at or above it are ignored by the match.
    """

    stereo: StereoParams = field(default_factory=StereoParams)
    depth_interval: tuple[float, float] | None = (0.7, 2.0)
    match: MatchParams = field(default_factory=MatchParams)
    n_sigma: float = 3.0
    min_search_half_px: float = 12.0
    max_search_half_px: float = 160.0
    extrinsic_sigma_rad: float = EXTRINSIC_SIGMA_RAD
    extrinsic_sigma_m: float = EXTRINSIC_SIGMA_M
    combined_search_half_px: float = 16.0
    registration_voxel_m: float = 0.01
    registration_method: str = "colored"
    saturation: float = 0.999


def scaled_params(
    mast_width: int, body_width: int, base: HandoffParams | None = None
) -> HandoffParams:
    """:class:`HandoffParams` with the pixel sizes of ``base`` (sized for 1024 px images)
    scaled to the mast and body image widths.

    Examples
    --------
    >>> p = scaled_params(512, 256)
    >>> p.stereo.roi_half_px, p.match.ncc_template_half_px, p.match.lk_levels
    (64, 6, 1)
    """
    b = HandoffParams() if base is None else base
    kb, km = body_width / 1024.0, mast_width / 1024.0
    match = dataclasses.replace(
        b.match,
        ncc_template_half_px=max(6, round(b.match.ncc_template_half_px * kb)),
        lk_template_half_px=max(4, round(b.match.lk_template_half_px * kb)),
        lk_levels=b.match.lk_levels if body_width >= 512 else 1,
    )
    roi = b.stereo.roi_half_px
    stereo = dataclasses.replace(
        b.stereo, roi_half_px=None if roi is None else max(32, round(roi * km))
    )
    return dataclasses.replace(
        b,
        match=match,
        stereo=stereo,
        min_search_half_px=max(4.0, b.min_search_half_px * kb),
        combined_search_half_px=max(4.0, b.combined_search_half_px * kb),
    )


@dataclass(frozen=True, eq=False)
class HandoffResult:
    """The target handed over to a body camera at one stop.

    Attributes
    ----------
    method : str
    camera : str
        The body camera.
    frame, stop : int
        The body image's frame and the stop (-1 when unknown).
    status : {"ok", "failed"}
    reason : str
        ``""`` when ok, else why (e.g. ``"no_stereo_partner"``, ``"all_invalid_disparity"``,
        ``"empty_overlap"``, ``"match:ncc_below_threshold"``); a note of what was used
        instead is appended after ``+`` when something fell back but the result stands.
    pixel : (2,) ndarray of float64
        The target in the body image (NaN when failed).
    score : float
        The match's ZNCC (image methods), the registration's fitness, NaN for geometric.
    prior_pixel : (2,) ndarray of float64
        The geometric handoff (the window's centre).
    search_half_px : (float, float)
    synthetic_pixel : (2,) ndarray of float64
        The target in the synthetic image (image methods).
    error_px, prior_error_px : float
        Distance of ``pixel`` / ``prior_pixel`` from the true pixel, when known (NaN otherwise).
    timings_ms : dict of str to float
        ``"designate"``, ``"stereo"``, ``"render"``, ``"match"``, ``"registration"``,
        ``"total"`` (those that ran).
    synthetic : Rendering or None
        The synthetic body image and its mask (for the CLI's files).
    notes : str
        Where the inputs came from (e.g. ``"mast_pixel=truth"``).
    registration : Any
        The :class:`~rovertrack.registration.RegistrationResult` when one ran.
    """

    method: str
    camera: str
    frame: int
    stop: int
    status: HandoffStatus
    reason: str
    pixel: FloatArray
    score: float = math.nan
    prior_pixel: FloatArray = field(default_factory=lambda: np.full(2, np.nan))
    search_half_px: tuple[float, float] = (math.nan, math.nan)
    synthetic_pixel: FloatArray = field(default_factory=lambda: np.full(2, np.nan))
    error_px: float = math.nan
    prior_error_px: float = math.nan
    timings_ms: dict[str, float] = field(default_factory=dict)
    synthetic: Rendering | None = field(default=None, repr=False)
    notes: str = ""
    registration: Any = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """True when the handoff gave a pixel."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (NaN as None), without the synthetic image."""

        def num(x: float) -> float | None:
            return None if not math.isfinite(float(x)) else float(x)

        def vec(a: Any) -> list[float | None]:
            return [num(v) for v in np.asarray(a, dtype=np.float64).ravel()]

        reg = self.registration
        return {
            "method": self.method,
            "camera": self.camera,
            "frame": self.frame,
            "stop": self.stop,
            "status": self.status,
            "reason": self.reason,
            "pixel": vec(self.pixel),
            "score": num(self.score),
            "prior_pixel": vec(self.prior_pixel),
            "search_half_px": vec(self.search_half_px),
            "synthetic_pixel": vec(self.synthetic_pixel),
            "error_px": num(self.error_px),
            "prior_error_px": num(self.prior_error_px),
            "timings_ms": {k: num(v) for k, v in self.timings_ms.items()},
            "synthetic_coverage": None if self.synthetic is None else self.synthetic.coverage,
            "notes": self.notes,
            "registration": None
            if reg is None or isinstance(reg, str)
            else {
                "status": reg.status,
                "reason": reg.reason,
                "fitness": num(reg.fitness),
                "inlier_rmse_m": num(reg.inlier_rmse_m),
                "method": reg.method,
            },
        }
