"""The score of one set of tracker parameters on traverses with ground truth (lower is better).

:func:`evaluate` tracks every traverse (:func:`~rovertrack.tracking.run.track_traverse`), takes
the per-image errors against the true target pixel
(:func:`~rovertrack.evaluation.metrics.image_errors`) and scores them (:func:`score_rows`).

Which images count, and how (pooled over the traverses):

* The designation image is left out (its error is 0 by construction), and so are
  ``missing_image`` results (the file, not the tracker, failed).
* Target visible, answer ``tracked`` or ``fallback``: its error in px. A fallback is a flagged
  answer at the predicted or NCC pixel; the rover would still use it, so its true error counts.
* Target visible, answer ``lost`` (or no finite pixel): ``penalty_px`` (default
  :data:`PENALTY_PX` = 20 px). Losing a hard frame therefore costs more than answering it within
  20 px, so an objective cannot be lowered by giving up on difficult images, while a flagged
  loss still costs less than a silent answer that is farther off.
* Target hidden (occluded or outside the image), answer ``tracked``: ``penalty_px`` (the tracker
  claimed a target it cannot see). Hidden and reported lost or fallback: not counted.

Objectives (:data:`OBJECTIVES`): ``"median"`` and ``"p95"`` of that error list; ``"final"``:
the mean over the traverses of the error (or penalty) of the last mast image of the approach
with a visible target and a readable file, the one the body cameras are handed the target
from. An empty list scores ``penalty_px``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rovertrack.errors import ConfigError

if TYPE_CHECKING:
    from rovertrack.datasets import Traverse
    from rovertrack.tracking.params import TrackerParams

__all__ = ["CAMERAS", "OBJECTIVES", "PENALTY_PX", "Evaluation", "evaluate", "score_rows"]

#: Names of the objectives.
OBJECTIVES = ("median", "p95", "final")
#: Error (px) a lost image with a visible target counts as.
PENALTY_PX = 20.0
#: Which images count: every tracked camera, or the mast cameras only.
CAMERAS = ("all", "mast")


@dataclass(frozen=True)
class Evaluation:
    """A trial's score and the statistics behind it (errors in px, penalties included).

    Attributes
    ----------
    value : float
        The objective's value (px).
    objective : str
        One of :data:`OBJECTIVES`.
    median_px, p95_px, final_px : float
        All three objectives, whichever was optimised.
    images : int
        Entries of the error list.
    lost : int
        Visible images answered ``lost`` (each counted as ``penalty_px``).
    hidden_tracked : int
        Hidden targets answered ``tracked`` (each counted as ``penalty_px``).
    fallback : int
        Visible images answered ``fallback`` (their own error counted).
    seconds : float
        Wall time of the tracking and scoring.
    """

    value: float
    objective: str
    median_px: float
    p95_px: float
    final_px: float
    images: int
    lost: int
    hidden_tracked: int
    fallback: int
    seconds: float = math.nan

    def attrs(self) -> dict[str, Any]:
        """Plain values for optuna's user attributes and ``trials.csv``."""
        return asdict(self)


def _check(objective: str, penalty_px: float, cameras: str) -> None:
    if objective not in OBJECTIVES:
        msg = f"objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}"
        raise ConfigError(msg)
    if not (math.isfinite(penalty_px) and penalty_px > 0):
        msg = f"penalty_px: expected a number > 0, got {penalty_px!r}"
        raise ConfigError(msg)
    if cameras not in CAMERAS:
        msg = f"cameras: expected one of {', '.join(CAMERAS)}, got {cameras!r}"
        raise ConfigError(msg)


def _entry(row: Mapping[str, Any], penalty_px: float) -> tuple[float, str] | None:
    """The error a row counts as and why (``"error"``, ``"lost"``, ``"hidden"``), or None."""
    if row["status"] == "missing_image" or row["reason"] == "designated":
        return None
    if not row["visible"]:
        return (penalty_px, "hidden") if row["status"] == "tracked" else None
    err = float(row["error_px"])
    if row["status"] == "lost" or not math.isfinite(err):
        return penalty_px, "lost"
    return err, row["status"]


def score_rows(
    rows_per_traverse: Sequence[Sequence[Mapping[str, Any]]],
    *,
    objective: str = "p95",
    penalty_px: float = PENALTY_PX,
    cameras: str = "all",
) -> Evaluation:
    """Score :func:`~rovertrack.evaluation.metrics.image_errors` rows (see the module docstring).

    Parameters
    ----------
    rows_per_traverse : sequence of sequences of dict
        One list of rows per traverse (``camera``, ``frame``, ``stage``, ``status``,
        ``reason``, ``visible``, ``error_px``).
    objective : {"median", "p95", "final"}
    penalty_px : float
        Error a lost visible image (or a hidden one answered tracked) counts as, px.
    cameras : {"all", "mast"}
        Score every tracked camera, or the mast cameras (names starting with ``mast``) only.

    Examples
    --------
    >>> rows = [{"camera": "mast_left", "frame": i, "stage": "approach", "status": s,
    ...          "reason": "", "visible": True, "error_px": e}
    ...         for i, (s, e) in enumerate([("tracked", 0.5), ("tracked", 1.5), ("lost", 0.0)])]
    >>> ev = score_rows([rows], objective="median")
    >>> ev.value, ev.lost, ev.final_px
    (1.5, 1, 20.0)
    """
    _check(objective, penalty_px, cameras)
    errors: list[float] = []
    counts = {"lost": 0, "hidden": 0, "fallback": 0}
    finals: list[float] = []
    for rows in rows_per_traverse:
        used = [r for r in rows if cameras == "all" or str(r["camera"]).startswith("mast")]
        for r in used:
            e = _entry(r, penalty_px)
            if e is None:
                continue
            errors.append(e[0])
            if e[1] in counts:
                counts[e[1]] += 1
        mast = sorted(
            (
                r
                for r in rows
                if str(r["camera"]).startswith("mast")
                and r["stage"] in ("approach", "handoff")
                and r["visible"]
                and _entry(r, penalty_px) is not None
            ),
            key=lambda r: int(r["frame"]),
        )
        if mast:
            last = _entry(mast[-1], penalty_px)
            assert last is not None
            finals.append(last[0])
    a = np.asarray(errors, dtype=np.float64)
    median = float(np.median(a)) if a.size else penalty_px
    p95 = float(np.percentile(a, 95)) if a.size else penalty_px
    final = float(np.mean(finals)) if finals else penalty_px
    value = {"median": median, "p95": p95, "final": final}[objective]
    return Evaluation(
        value=value,
        objective=objective,
        median_px=median,
        p95_px=p95,
        final_px=final,
        images=int(a.size),
        lost=counts["lost"],
        hidden_tracked=counts["hidden"],
        fallback=counts["fallback"],
    )


def evaluate(
    params: TrackerParams,
    traverses: Sequence[Traverse],
    *,
    objective: str = "p95",
    penalty_px: float = PENALTY_PX,
    cameras: str = "all",
    method: str = "rovertrack",
) -> Evaluation:
    """Track every traverse with ``params`` and score the errors (see the module docstring).

    Parameters
    ----------
    params : TrackerParams
    traverses : sequence of Traverse
        Open traverses with a designation and ground truth (``target_pixel_true``).
    objective, penalty_px, cameras
        As in :func:`score_rows`.
    method : str
        The tracker (``"rovertrack"`` or a baseline that reads these parameters).

    Raises
    ------
    ConfigError
        Unknown objective or cameras, a non-positive penalty, or a traverse without ground
        truth (nothing to score against).
    """
    from rovertrack.evaluation.metrics import image_errors
    from rovertrack.tracking.run import track_traverse

    _check(objective, penalty_px, cameras)
    t0 = time.perf_counter()
    per: list[list[dict[str, Any]]] = []
    for tr in traverses:
        if not any(c.target_pixel_true is not None for c in tr.captures):
            msg = f"{tr.path}: the traverse has no ground truth (target_pixel_true) to tune on"
            raise ConfigError(msg)
        per.append(image_errors(tr, track_traverse(tr, method=method, params=params)))
    ev = score_rows(per, objective=objective, penalty_px=penalty_px, cameras=cameras)
    return Evaluation(**{**ev.attrs(), "seconds": time.perf_counter() - t0})
