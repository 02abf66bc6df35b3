"""Write a traverse's navigation: ``navigation.csv``, ``navigation.json`` and one overlay per stop.

Files (all written atomically, under the output folder ``OUT``):

* ``navigation.csv``: one row per stop (:meth:`StopNavigation.row`; empty cells for NaN);
* ``navigation.json``: the same rows with every candidate arc's costs, the parameters, the
  goal and the provenance;
* ``navigation/stop_NNN.png``: :func:`~rovertrack.navigation.overlay.navigation_overlay`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

from rovertrack.fileio import atomic_write_text, ensure_dir
from rovertrack.navigation.run import StopNavigation

__all__ = ["CSV_NAME", "JSON_NAME", "OVERLAY_DIR", "write_navigation"]

CSV_NAME = "navigation.csv"
JSON_NAME = "navigation.json"
OVERLAY_DIR = "navigation"


def _plain(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_navigation(
    out: Path, stops: list[StopNavigation], *, extra: dict[str, Any] | None = None
) -> Path:
    """Write the outputs of :func:`~rovertrack.navigation.run.navigate_traverse` into ``out``.

    Returns the path of ``navigation.json``.
    """
    from rovertrack.datasets.images import write_picture
    from rovertrack.navigation.overlay import navigation_overlay

    ensure_dir(out / OVERLAY_DIR)
    rows = [s.row() for s in stops]
    for s, row in zip(stops, rows, strict=True):
        name = f"{OVERLAY_DIR}/stop_{s.stop:03d}.png"
        write_picture(out / name, navigation_overlay(s))
        row["overlay"] = name
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for row in rows:
            w.writerow({k: "" if _plain(v) is None else v for k, v in row.items()})
    atomic_write_text(out / CSV_NAME, buf.getvalue())
    params: dict[str, Any] = {}
    grid = next((s.grid for s in stops if s.grid is not None), None)
    if grid is not None:
        params["grid"] = dataclasses.asdict(grid.params)
    doc: dict[str, Any] = {
        "stops": [
            {
                **{k: _plain(v) for k, v in row.items()},
                "arcs_evaluated": s.choice.to_dict()["candidates"] if s.choice else [],
            }
            for s, row in zip(stops, rows, strict=True)
        ],
        "parameters": params,
        **(extra or {}),
    }
    path = out / JSON_NAME
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
    return path
