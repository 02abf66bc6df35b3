"""``frames.csv``: one row per image of a run, the tracker's answer next to the truth.

A row joins a :class:`~rovertrack.tracking.result.TrackResult` (every column of
:data:`~rovertrack.tracking.result.RESULT_COLUMNS`), the capture it answers (time, stop, stage)
and the truth where the traverse has it (``u_true``, ``v_true``, ``err_px``, ``surface_offset_mm``
(:func:`rovertrack.evaluation.metrics.image_surface_offset_mm`), ``visibility``; empty cells when
unknown). The first columns are fixed (:data:`FRAME_COLUMNS`); ``pred_u`` / ``pred_v``
of the result are written as ``u_pred`` / ``v_pred``; ``score`` is the final match score
(``lk_zncc`` when Lucas-Kanade ran, else the coarse ``ncc_score``); ``overlay`` is the overlay
PNG, relative to the traverse's output folder.

:func:`frame_row` builds a row, :func:`format_rows` renders the CSV text (floats with ``repr``,
so that they read back exactly; NaN as an empty cell), :func:`read_frames` reads a file back
into typed rows and :func:`row_to_result` turns a row back into a ``TrackResult``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from rovertrack.errors import DatasetError
from rovertrack.fileio import read_text
from rovertrack.tracking.result import RESULT_COLUMNS, TrackResult

__all__ = [
    "FRAMES_NAME",
    "FRAME_COLUMNS",
    "TEXT_COLUMNS",
    "as_written",
    "content_key",
    "format_rows",
    "frame_row",
    "overlay_name",
    "parse_row",
    "read_frames",
    "row_to_result",
    "timing_columns",
]

FRAMES_NAME = "frames.csv"
_RENAMED = {"pred_u": "u_pred", "pred_v": "v_pred"}
_HEAD = (
    "frame", "time_ns", "stop", "stage", "camera", "u_pred", "v_pred", "u", "v", "status",
    "reason", "score", "u_true", "v_true", "err_px", "surface_offset_mm", "visibility", "overlay",
)  # fmt: skip
#: Columns of ``frames.csv``, in order: the fixed head, then the rest of the result's columns.
FRAME_COLUMNS: tuple[str, ...] = _HEAD + tuple(
    c for c in RESULT_COLUMNS if _RENAMED.get(c, c) not in _HEAD
)
#: Columns holding text; ``frame``, ``time_ns`` and ``stop`` are integers, the others floats.
TEXT_COLUMNS = ("stage", "camera", "status", "reason", "visibility", "overlay", "method")
_INT_COLUMNS = ("frame", "time_ns", "stop")
# Columns added after files were written without them: read as unknown (NaN) when absent.
_LATER_COLUMNS = ("surface_offset_mm",)


def overlay_name(frame: int, camera: str) -> str:
    """The overlay's path relative to the traverse's output folder.

    Examples
    --------
    >>> overlay_name(7, "mast_left")
    'overlays/000007_mast_left.png'
    """
    return f"overlays/{int(frame):06d}_{camera}.png"


def frame_row(
    result: TrackResult, capture: Any, *, surface_offset_mm: float = math.nan
) -> dict[str, Any]:
    """The ``frames.csv`` row of one result and the capture it answers (typed values).

    Parameters
    ----------
    result : TrackResult
    capture : rovertrack.datasets.Capture
        Of the same frame and camera (``time_ns``, ``stop``, ``stage``, ``target_pixel_true``,
        ``target_visibility``).
    surface_offset_mm : float
        The answer's offset on the target's true surface (NaN: unknown).

    Returns
    -------
    dict
        Keys :data:`FRAME_COLUMNS`; NaN for unknown numbers, ``""`` for unknown text.
    """
    res = result.to_row()
    row: dict[str, Any] = {_RENAMED.get(k, k): v for k, v in res.items()}
    truth = capture.target_pixel_true
    vis = capture.target_visibility or ""
    t = np.full(2, np.nan) if truth is None else np.asarray(truth, dtype=np.float64)
    pixel = np.asarray(result.pixel, dtype=np.float64)
    err = math.nan
    if vis == "visible" and np.all(np.isfinite(t)) and np.all(np.isfinite(pixel)):
        err = float(np.linalg.norm(pixel - t))
    score = res["lk_zncc"] if math.isfinite(res["lk_zncc"]) else res["ncc_score"]
    row.update(
        time_ns=int(capture.time_ns),
        stop=int(capture.stop),
        stage=str(capture.stage),
        score=float(score),
        u_true=float(t[0]),
        v_true=float(t[1]),
        err_px=err,
        surface_offset_mm=float(surface_offset_mm),
        visibility=vis,
        overlay=overlay_name(result.frame, result.camera),
    )
    return {c: row[c] for c in FRAME_COLUMNS}


def _cell(x: Any) -> str:
    if isinstance(x, float):
        return "" if math.isnan(x) else repr(x)
    return str(x)


def format_rows(rows: Iterable[Mapping[str, Any]]) -> str:
    """The CSV text of ``rows`` (header first), as :func:`read_frames` reads it back."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(FRAME_COLUMNS)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in FRAME_COLUMNS])
    return buf.getvalue()


def parse_row(cells: Mapping[str, str], where: str = "row") -> dict[str, Any]:
    """Typed values of one CSV row of strings (empty numbers read as NaN).

    Raises
    ------
    DatasetError
        Naming ``where`` and the column: a missing column or a cell that is not a number.
    """
    missing = [c for c in FRAME_COLUMNS if c not in cells and c not in _LATER_COLUMNS]
    if missing:
        msg = f"{where}: missing column(s) {','.join(missing)}"
        raise DatasetError(msg)
    out: dict[str, Any] = {}
    for c in FRAME_COLUMNS:
        cell = cells.get(c) or ""
        if c in TEXT_COLUMNS:
            out[c] = str(cell)
            continue
        try:
            out[c] = int(cell) if c in _INT_COLUMNS else (float(cell) if cell else math.nan)
        except ValueError as err:
            kind = "an integer" if c in _INT_COLUMNS else "a number"
            msg = f"{where}: column {c}: expected {kind}, got {cell!r}"
            raise DatasetError(msg) from err
    return out


def as_written(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` as :func:`read_frames` gives it back from the file (text, then parsed).

    Examples
    --------
    >>> from rovertrack.tracking.result import TrackResult
    >>> from types import SimpleNamespace
    >>> r = TrackResult.create(frame=1, camera="mast_left", method="m", status="lost",
    ...                        reason="a, b")
    >>> cap = SimpleNamespace(time_ns=5, stop=1, stage="approach", target_pixel_true=None,
    ...                       target_visibility=None)
    >>> w = as_written(frame_row(r, cap))
    >>> w["reason"], w["time_ns"], w["visibility"], w["u_true"]
    ('a, b', 5, '', nan)
    """
    reader = csv.DictReader(io.StringIO(format_rows([row])))
    return parse_row(next(reader))


def read_frames(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a ``frames.csv`` (or the folder holding one) into typed rows.

    Raises
    ------
    DatasetError
        Naming the file and line: unreadable or empty file, missing columns, a bad cell.
    """
    p, text = read_text(path, default_name=FRAMES_NAME)
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        msg = f"{p}: empty file, expected a header with columns {','.join(FRAME_COLUMNS)}"
        raise DatasetError(msg)
    return [parse_row(r, f"{p}: line {i}") for i, r in enumerate(reader, start=2)]


def row_to_result(row: Mapping[str, Any], where: str = "row") -> TrackResult:
    """The :class:`TrackResult` a ``frames.csv`` row holds (the truth columns are dropped)."""
    back = {k: v for k, v in row.items()}
    for old, new in _RENAMED.items():
        back[old] = back.pop(new)
    try:
        return TrackResult.from_row(back, where)
    except ValueError as err:  # ShapeError included
        raise DatasetError(str(err)) from err


def content_key(row: Mapping[str, Any]) -> str:
    """A hash of everything of a row but its timings: what its overlay depends on.

    Two runs of the same traverse with the same parameters give the same keys (tracking is
    deterministic); only the ``time_*_ms`` columns differ.
    """
    h = hashlib.sha256()
    for c in FRAME_COLUMNS:
        if not (c.startswith("time_") and c.endswith("_ms")):
            h.update(f"{c}={_cell(row[c])}\n".encode())
    return h.hexdigest()[:16]


def timing_columns(columns: Sequence[str] = FRAME_COLUMNS) -> list[str]:
    """The ``time_*_ms`` columns (they change from run to run)."""
    return [c for c in columns if c.startswith("time_") and c.endswith("_ms")]
