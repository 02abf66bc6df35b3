"""Tracking results on disk: ``results.csv``, ``params.json``, ``provenance.json``.

``rovertrack track``'s output. :func:`write_results` writes one row per image
(:data:`~rovertrack.tracking.result.RESULT_COLUMNS`) and the parameters and provenance of the
run, every file atomically; :func:`read_results` reads the rows back into
:class:`~rovertrack.tracking.result.TrackResult` values.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rovertrack import __version__
from rovertrack.errors import DatasetError
from rovertrack.fileio import atomic_write_text, ensure_dir, read_text
from rovertrack.provenance import git_revision
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import RESULT_COLUMNS, TrackResult

__all__ = ["PARAMS_NAME", "PROVENANCE_NAME", "RESULTS_NAME", "read_results", "write_results"]

RESULTS_NAME = "results.csv"
PARAMS_NAME = "params.json"
PROVENANCE_NAME = "provenance.json"


def _cell(x: Any) -> str:
    if isinstance(x, float):
        return "" if math.isnan(x) else repr(x)
    return str(x)


def write_results(
    results: Sequence[TrackResult],
    out_dir: str | os.PathLike[str],
    *,
    params: TrackerParams | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``results.csv`` (one row per image), ``params.json`` and ``provenance.json``.

    Every file is written atomically; ``params.json`` can be given back to
    ``rovertrack track --params``. ``provenance.json`` holds the package version, the git
    revision (when the package is in a git checkout), the command line and ``provenance``.

    Returns
    -------
    Path
        The ``results.csv`` written.
    """
    out = ensure_dir(out_dir)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(RESULT_COLUMNS)
    for r in results:
        row = r.to_row()
        writer.writerow([_cell(row[c]) for c in RESULT_COLUMNS])
    path = out / RESULTS_NAME
    atomic_write_text(path, buf.getvalue())
    p = TrackerParams() if params is None else params
    atomic_write_text(out / PARAMS_NAME, json.dumps(p.to_dict(), indent=2) + "\n")
    prov = {
        "generator": "rovertrack track",
        "version": __version__,
        "git_revision": git_revision(),
        "command": sys.argv,
        "methods": sorted({r.method for r in results}),
        **dict(provenance or {}),
    }
    atomic_write_text(out / PROVENANCE_NAME, json.dumps(prov, indent=2, default=str) + "\n")
    return path


def read_results(path: str | os.PathLike[str]) -> list[TrackResult]:
    """Read a ``results.csv`` (or the folder holding one) back into results.

    Raises
    ------
    DatasetError
        Naming the file and line: unreadable file, missing columns, a bad cell.
    """
    p, text = read_text(path, default_name=RESULTS_NAME)
    reader = csv.DictReader(io.StringIO(text))
    out: list[TrackResult] = []
    for lineno, row in enumerate(reader, start=2):
        try:
            out.append(TrackResult.from_row(row, f"{p}: line {lineno}"))
        except ValueError as err:  # ShapeError included
            raise DatasetError(str(err)) from err
    if reader.fieldnames is None:
        msg = f"{p}: empty file, expected a header with columns {','.join(RESULT_COLUMNS)}"
        raise DatasetError(msg)
    return out
