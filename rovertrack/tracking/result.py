"""The tracker's answer for one image: :class:`TrackResult`, and its flat CSV row.

Every tracker (ours and the baselines) returns one :class:`TrackResult` per image of a camera
stream. The status says how far the answer can be trusted:

* ``"tracked"``: every stage that ran succeeded (``reason`` may still carry a note:
  ``"reacquired"`` after a lost image, ``"reanchored"`` when new templates were cut
  (``"ncc_reanchored"``: only the coarse search's; ``"reanchored_previous"``: cut at the last
  tracked image after a second miss in a row or a poor match, and this image matched from
  there, the first attempt's time in ``timings_ms["first_try"]`` and the new templates'
  cutting in ``"retry_cut"``, both in ``"total"``; a retry that is not kept leaves its time
  in ``"retry"`` and ``"retry_cut"``), ``"designated"`` for the designation image
  itself, ``"handoff_image"`` for the first image of a body camera, ``"relief_corrected"``
  when the runner moved a close mast answer by the offsets its template chain's relief left
  on the rock, ``"relief_uncorrected:WHY"`` when it measured no such move (``within_noise``,
  ``too_large``, ``no_surface``, ``no_stereo``, ...), ``"relief_rerun"`` at the mast image
  where the runner tracked the approach again with the relief measured near the rock
  (``"relief_rerun_failed:WHY"`` / ``"relief_rerun_refused:WHY"`` when it kept the first
  run: no dense stereo; the rerun's answer not tracked, failing the 3D check, or too far);
* ``"fallback"``: an answer is given but a stage failed, e.g. Lucas-Kanade hit its step limit and
  the NCC pixel is kept (``reason="step_limit"``), or the 3D check rejected the match and the
  prediction is kept (``reason="check_3d_failed"``);
* ``"lost"``: no answer (``pixel`` is NaN); the next image is searched again from the prediction;
* ``"missing_image"``: the image could not be read (missing or corrupt file); ``reason`` names
  the file and the problem. The tracker's state is left as it was and the next image goes on.

Several notes are joined with ``"+"`` (``"reacquired+reanchored"``). :meth:`TrackResult.to_row`
flattens a result into the columns :data:`RESULT_COLUMNS` (numbers, with NaN for "none") and
:meth:`TrackResult.from_row` reads one back, so a ``results.csv`` round-trips exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError

__all__ = [
    "RESULT_COLUMNS",
    "TIMING_STAGES",
    "TRACK_STATUSES",
    "TrackResult",
    "TrackStatus",
]

TrackStatus = Literal["tracked", "fallback", "lost", "missing_image"]
#: The values of :attr:`TrackResult.status`, from best to worst.
TRACK_STATUSES: tuple[str, ...] = get_args(TrackStatus)
#: Keys of :attr:`TrackResult.timings_ms` that get a CSV column (others are dropped by to_row).
TIMING_STAGES = ("predict", "pyramid", "ncc", "lk", "relief", "stereo_inputs", "check_3d", "total")

_TEXT_COLUMNS = ("camera", "method", "status", "reason")
_WARP_COLUMNS = tuple(f"warp_{i}{j}" for i in range(2) for j in range(3))
#: Columns of :meth:`TrackResult.to_row`, in order (``frame`` and the text columns first).
RESULT_COLUMNS: tuple[str, ...] = (
    "frame", *_TEXT_COLUMNS, "u", "v", *_WARP_COLUMNS,
    "pred_u", "pred_v", "pred_cov_uu", "pred_cov_uv", "pred_cov_vv",
    "search_half_u", "search_half_v", "ncc_u", "ncc_v", "ncc_score", "lk_zncc",
    "template_half_px",
    "point_world_x_m", "point_world_y_m", "point_world_z_m", "check_3d_m",
    *(f"time_{s}_ms" for s in TIMING_STAGES),
)  # fmt: skip


def _array(x: ArrayLike | None, shape: tuple[int, ...], name: str) -> FloatArray:
    """``x`` as a read-only float64 array of ``shape`` (NaN-filled when None)."""
    if x is None:
        a = np.full(shape, np.nan)
    else:
        try:
            a = np.array(x, dtype=np.float64)
        except (TypeError, ValueError) as err:
            msg = f"{name}: expected numbers of shape {shape}, got {type(x).__name__}"
            raise ShapeError(msg) from err
        if a.shape != shape:
            msg = f"{name}: expected shape {shape}, got {a.shape}"
            raise ShapeError(msg)
    a.setflags(write=False)
    return a


def _number(cell: Any) -> float:
    if cell is None:
        return math.nan
    if isinstance(cell, str):
        return float(cell) if cell.strip() else math.nan
    return float(cell)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """What a tracker says about one image.

    Attributes
    ----------
    frame : int
        Frame index of the image (``captures.csv``).
    camera : str
    method : str
        The tracker's name (``"rovertrack"``, ``"csrt"``, ...).
    status : {"tracked", "fallback", "lost", "missing_image"}
        See the module docstring.
    reason : str
        ``""`` or why the status is not a plain "tracked": ``"ncc_below_threshold"``,
        ``"ambiguous"``, ``"step_limit"``, ``"lk_diverged"``, ``"check_3d_failed"``,
        ``"outside_image"``, ``"not_visible"``, ``"reacquired"``, ``"reanchored"``, ... (notes
        joined with ``"+"``).
    pixel : (2,) ndarray of float64
        The answer ``(u, v)``, pixels; NaN when lost.
    warp : (2, 3) ndarray of float64
        ``[A | t]``: the affine warp mapping an offset ``x`` (level-0 pixels from the centre of
        the current anchor template, the designation's until a re-anchor) to the image pixel
        ``A x + t``; NaN when the method has none.
    predicted_pixel : (2,) ndarray of float64
        The prediction the tracker was given (NaN when none).
    predicted_cov : (2, 2) ndarray of float64
        Its covariance, pixels squared (NaN when unknown).
    search_half_size : (float, float)
        Half width and half height of the search window around it, pixels.
    ncc_pixel : (2,) ndarray of float64
        Where the coarse NCC search peaked, level-0 pixels (NaN when it did not run or found
        nothing).
    ncc_score : float
        Peak of the coarse NCC search (NaN when it did not run).
    lk_zncc : float
        Zero-mean NCC of the refined warp against the template (NaN when it did not run).
    template_half_px : float
        Half size of the largest template the warp applies to (level-0 pixels of the anchor):
        the warped outline is the square ``[-h, h]^2`` mapped through :attr:`warp` (NaN when
        the method has no template).
    point_world : (3,) ndarray of float64
        The 3D check's triangulated point, metres in the world frame (NaN if not checked).
    check_3d_m : float
        Its distance to the previous 3D target, metres (NaN if not checked).
    timings_ms : mapping of str to float
        Milliseconds per stage: ``"predict"``, ``"pyramid"``, ``"ncc"``, ``"lk"``,
        ``"relief"``, ``"stereo_inputs"``, ``"check_3d"``, ``"total"`` (stages that did not
        run are absent); ``"consistent"``, the re-normalisation of both images over the pixels
        valid in both, is part of ``"lk"`` (and not written to CSV).
    """

    frame: int
    camera: str
    method: str
    status: TrackStatus
    reason: str
    pixel: FloatArray
    warp: FloatArray
    predicted_pixel: FloatArray
    predicted_cov: FloatArray
    search_half_size: tuple[float, float]
    ncc_pixel: FloatArray
    ncc_score: float
    lk_zncc: float
    template_half_px: float
    point_world: FloatArray
    check_3d_m: float
    timings_ms: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in TRACK_STATUSES:
            msg = f"status: expected one of {', '.join(TRACK_STATUSES)}, got {self.status!r}"
            raise ValueError(msg)
        put = object.__setattr__
        put(self, "frame", int(self.frame))
        put(self, "pixel", _array(self.pixel, (2,), "pixel"))
        put(self, "warp", _array(self.warp, (2, 3), "warp"))
        put(self, "predicted_pixel", _array(self.predicted_pixel, (2,), "predicted_pixel"))
        put(self, "predicted_cov", _array(self.predicted_cov, (2, 2), "predicted_cov"))
        put(self, "ncc_pixel", _array(self.ncc_pixel, (2,), "ncc_pixel"))
        put(self, "point_world", _array(self.point_world, (3,), "point_world"))
        half = tuple(float(x) for x in self.search_half_size)
        if len(half) != 2:
            msg = f"search_half_size: expected (half_u, half_v), got {self.search_half_size!r}"
            raise ShapeError(msg)
        put(self, "search_half_size", half)
        put(self, "ncc_score", float(self.ncc_score))
        put(self, "lk_zncc", float(self.lk_zncc))
        put(self, "template_half_px", float(self.template_half_px))
        put(self, "check_3d_m", float(self.check_3d_m))
        put(self, "timings_ms", MappingProxyType({k: float(v) for k, v in self.timings_ms.items()}))
        answered = self.status in ("tracked", "fallback")
        if not answered and np.any(np.isfinite(self.pixel)):
            msg = f"pixel: a {self.status!r} result has no pixel, got {self.pixel.tolist()}"
            raise ValueError(msg)
        if answered and not np.all(np.isfinite(self.pixel)):
            msg = f"pixel: a {self.status!r} result needs a finite pixel, got {self.pixel.tolist()}"
            raise ValueError(msg)

    @classmethod
    def create(
        cls,
        *,
        frame: int,
        camera: str,
        method: str,
        status: TrackStatus,
        reason: str = "",
        pixel: ArrayLike | None = None,
        warp: ArrayLike | None = None,
        predicted_pixel: ArrayLike | None = None,
        predicted_cov: ArrayLike | None = None,
        search_half_size: tuple[float, float] = (math.nan, math.nan),
        ncc_pixel: ArrayLike | None = None,
        ncc_score: float = math.nan,
        lk_zncc: float = math.nan,
        template_half_px: float = math.nan,
        point_world: ArrayLike | None = None,
        check_3d_m: float = math.nan,
        timings_ms: Mapping[str, float] | None = None,
    ) -> TrackResult:
        """A result with every field not given set to "none" (NaN, empty timings).

        Examples
        --------
        >>> r = TrackResult.create(frame=3, camera="mast_left", method="rovertrack",
        ...                        status="lost", reason="ncc_below_threshold")
        >>> r.ok, r.to_row()["reason"], r.to_row()["u"]
        (False, 'ncc_below_threshold', nan)
        """

        def arr(x: ArrayLike | None) -> FloatArray:
            return np.full(1, np.nan) if x is None else np.asarray(x, dtype=np.float64)

        nan2 = np.full(2, np.nan)
        return cls(
            frame=frame,
            camera=camera,
            method=method,
            status=status,
            reason=reason,
            pixel=nan2 if pixel is None else arr(pixel),
            warp=np.full((2, 3), np.nan) if warp is None else arr(warp),
            predicted_pixel=nan2 if predicted_pixel is None else arr(predicted_pixel),
            predicted_cov=np.full((2, 2), np.nan) if predicted_cov is None else arr(predicted_cov),
            search_half_size=search_half_size,
            ncc_pixel=nan2 if ncc_pixel is None else arr(ncc_pixel),
            ncc_score=ncc_score,
            lk_zncc=lk_zncc,
            template_half_px=template_half_px,
            point_world=np.full(3, np.nan) if point_world is None else arr(point_world),
            check_3d_m=check_3d_m,
            timings_ms=dict(timings_ms or {}),
        )

    @property
    def ok(self) -> bool:
        """True when the result gives a pixel (tracked or fallback)."""
        return self.status in ("tracked", "fallback")

    @property
    def reasons(self) -> tuple[str, ...]:
        """The notes of :attr:`reason`, split at ``"+"``."""
        return tuple(r for r in self.reason.split("+") if r)

    def to_row(self) -> dict[str, Any]:
        """The result as one flat row, keys :data:`RESULT_COLUMNS` (NaN for "none").

        ``frame`` is an int; ``camera``, ``method``, ``status``, ``reason`` are strings; every
        other value is a float. Timings of stages not in :data:`TIMING_STAGES` are left out.
        """
        row: dict[str, Any] = {
            "frame": self.frame,
            "camera": self.camera,
            "method": self.method,
            "status": self.status,
            "reason": self.reason,
            "u": float(self.pixel[0]),
            "v": float(self.pixel[1]),
        }
        row.update(
            {name: float(x) for name, x in zip(_WARP_COLUMNS, self.warp.ravel(), strict=True)}
        )
        row.update(
            {
                "pred_u": float(self.predicted_pixel[0]),
                "pred_v": float(self.predicted_pixel[1]),
                "pred_cov_uu": float(self.predicted_cov[0, 0]),
                "pred_cov_uv": float(self.predicted_cov[0, 1]),
                "pred_cov_vv": float(self.predicted_cov[1, 1]),
                "search_half_u": self.search_half_size[0],
                "search_half_v": self.search_half_size[1],
                "ncc_u": float(self.ncc_pixel[0]),
                "ncc_v": float(self.ncc_pixel[1]),
                "ncc_score": self.ncc_score,
                "lk_zncc": self.lk_zncc,
                "template_half_px": self.template_half_px,
                "point_world_x_m": float(self.point_world[0]),
                "point_world_y_m": float(self.point_world[1]),
                "point_world_z_m": float(self.point_world[2]),
                "check_3d_m": self.check_3d_m,
            }
        )
        for stage in TIMING_STAGES:
            row[f"time_{stage}_ms"] = float(self.timings_ms.get(stage, math.nan))
        return row

    @classmethod
    def from_row(cls, row: Mapping[str, Any], where: str = "row") -> TrackResult:
        """Rebuild a result from :meth:`to_row`'s values or a CSV row of strings.

        Empty cells read as NaN; timing columns that are NaN are left out of ``timings_ms``.

        Raises
        ------
        ShapeError
            Naming ``where`` and the column: a missing column or a cell that is not a number.
        ValueError
            For an unknown status (also naming ``where``).
        """
        missing = [c for c in RESULT_COLUMNS if c not in row]
        if missing:
            msg = f"{where}: missing column(s) {', '.join(missing)}"
            raise ShapeError(msg)
        num: dict[str, float] = {}
        for c in RESULT_COLUMNS:
            if c in _TEXT_COLUMNS:
                continue
            try:
                num[c] = _number(row[c])
            except (TypeError, ValueError) as err:
                msg = f"{where}: column {c}: expected a number, got {row[c]!r}"
                raise ShapeError(msg) from err
        if not (math.isfinite(num["frame"]) and num["frame"] == int(num["frame"])):
            msg = f"{where}: column frame: expected an integer, got {row['frame']!r}"
            raise ShapeError(msg)
        timings = {
            s: num[f"time_{s}_ms"] for s in TIMING_STAGES if math.isfinite(num[f"time_{s}_ms"])
        }
        try:
            return cls(
                frame=int(num["frame"]),
                camera=str(row["camera"]),
                method=str(row["method"]),
                status=str(row["status"]),  # type: ignore[arg-type]  # checked in __post_init__
                reason=str(row["reason"] or ""),
                pixel=np.array([num["u"], num["v"]]),
                warp=np.array([num[c] for c in _WARP_COLUMNS]).reshape(2, 3),
                predicted_pixel=np.array([num["pred_u"], num["pred_v"]]),
                predicted_cov=np.array(
                    [
                        [num["pred_cov_uu"], num["pred_cov_uv"]],
                        [num["pred_cov_uv"], num["pred_cov_vv"]],
                    ]
                ),
                search_half_size=(num["search_half_u"], num["search_half_v"]),
                ncc_pixel=np.array([num["ncc_u"], num["ncc_v"]]),
                ncc_score=num["ncc_score"],
                lk_zncc=num["lk_zncc"],
                template_half_px=num["template_half_px"],
                point_world=np.array([num[f"point_world_{a}_m"] for a in "xyz"]),
                check_3d_m=num["check_3d_m"],
                timings_ms=timings,
            )
        except ShapeError as err:
            msg = f"{where}: {err}"
            raise ShapeError(msg) from err
        except ValueError as err:
            msg = f"{where}: {err}"
            raise ValueError(msg) from err
