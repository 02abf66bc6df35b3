"""The answer of a registration: :class:`RegistrationResult`.

A registration always returns a result; how far it can be trusted is its ``status``:

* ``"ok"``: the clouds overlap and agree: ``fitness >= min_fitness`` and
  ``inlier_rmse_m <= max_rmse_m``;
* ``"poor"``: a transform was estimated but the clouds agree badly under it; ``reason`` says
  how (``"low_fitness"``, ``"high_rmse"``, joined with ``"+"`` when both);
* ``"failed"``: nothing was estimated and ``T_target_from_source`` is the prior;
  ``reason`` is ``"too_few_points"`` (a cloud has fewer than ``min_points`` voxels),
  ``"no_overlap"`` (enough points, but the clouds' boxes under the prior, grown by the crop
  margin, share too few of them) or ``"no_global_match"`` (FPFH + RANSAC found no
  consistent correspondences).

A ``"poor"`` result whose clouds have not one partner within the correspondence distance
has the reason ``"no_overlap"`` too.

Fitness and RMSE follow Open3D's definitions, taken in both directions (see
:attr:`RegistrationResult.fitness`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal, get_args

import numpy as np

from rovertrack.calib.base import FloatArray
from rovertrack.geometry.se3 import check_T

__all__ = ["REGISTRATION_STATUSES", "RegistrationResult", "RegistrationStatus"]

RegistrationStatus = Literal["ok", "poor", "failed"]
#: The values of :attr:`RegistrationResult.status`, from best to worst.
REGISTRATION_STATUSES: tuple[str, ...] = get_args(RegistrationStatus)


@dataclass(frozen=True)
class RegistrationResult:
    """A rigid transform between two clouds and how well it explains them.

    Attributes
    ----------
    T_target_from_source : (4, 4) ndarray of float64
        Maps source points into the target cloud's frame: ``p_target = T @ p_source``.
        Read-only. The prior when ``status == "failed"``.
    fitness : float
        In [0, 1]: the larger of Open3D's fitness in the two directions, i.e. the fraction of
        the better covered cloud's (downsampled) points with a partner in the other cloud
        within ``max_correspondence_m``. A small cloud lying inside a large one (the mast
        footprint inside a hazard camera's view) scores near 1 although most of the large
        cloud has no partner.
    inlier_rmse_m : float
        RMS distance between those partners, metres (NaN without correspondences).
    correspondences : int
        Number of those partners.
    fitness_source, fitness_target : float
        Open3D's fitness in each direction: the fraction of the source (target) points with
        a partner in the other cloud.
    method : str
        What ran, e.g. ``"point_to_plane"``, ``"colored"``, ``"fpfh_ransac+point_to_plane"``.
    status : {"ok", "poor", "failed"}
    reason : str
        Empty when ``status == "ok"``, see the module docstring.
    n_source, n_target : int
        Points used (after dropping NaN rows, cropping and voxel downsampling); for a
        ``"failed"`` result, the counts at the step that failed.
    prior_fitness, prior_rmse_m : float
        The same measures for the prior ``T_target_from_source_init``.
    timings_ms : mapping of str to float
        Wall time of the stages that ran (``"prepare"``, ``"prior"``, ``"global"``,
        ``"refine"``, ``"total"``), milliseconds. Read-only.
    """

    T_target_from_source: FloatArray
    fitness: float
    inlier_rmse_m: float
    correspondences: int
    method: str
    status: RegistrationStatus
    reason: str = ""
    fitness_source: float = 0.0
    fitness_target: float = 0.0
    n_source: int = 0
    n_target: int = 0
    prior_fitness: float = 0.0
    prior_rmse_m: float = float("nan")
    timings_ms: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = np.array(check_T(self.T_target_from_source, "T_target_from_source", atol=1e-5))
        T.setflags(write=False)
        object.__setattr__(self, "T_target_from_source", T)
        if self.status not in REGISTRATION_STATUSES:
            msg = f"status: expected one of {REGISTRATION_STATUSES}, got {self.status!r}"
            raise ValueError(msg)
        object.__setattr__(self, "timings_ms", MappingProxyType(dict(self.timings_ms)))

    @property
    def ok(self) -> bool:
        """True when ``status == "ok"``."""
        return self.status == "ok"

    def summary(self) -> str:
        """One line: status, reason, method, fitness, RMSE and the correction's size.

        Examples
        --------
        >>> r = RegistrationResult(np.eye(4), 0.9, 0.004, 1200, "point_to_plane", "ok")
        >>> r.summary()
        'ok point_to_plane: fitness 0.900, rmse 4.0 mm, 1200 pairs, |R| 0.000 deg, |t| 0.0 mm'
        """
        R = self.T_target_from_source[:3, :3]
        angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
        t_mm = 1e3 * float(np.linalg.norm(self.T_target_from_source[:3, 3]))
        why = f" ({self.reason})" if self.reason else ""
        return (
            f"{self.status}{why} {self.method}: fitness {self.fitness:.3f}, "
            f"rmse {1e3 * self.inlier_rmse_m:.1f} mm, {self.correspondences} pairs, "
            f"|R| {angle:.3f} deg, |t| {t_mm:.1f} mm"
        )
