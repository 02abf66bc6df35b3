"""The navigation section of a run report: an HTML fragment from ``navigation.json``.

:func:`navigation_section` reads what ``rovertrack navigate`` wrote into a folder (never runs
anything) and returns a table of the stops (chosen arc against the one driven, refused arcs,
unknown cells, time) and each stop's overlay, embedded as a PNG data URI.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

from rovertrack.navigation.outputs import JSON_NAME

__all__ = ["navigation_section"]

_COLUMNS = (
    ("stop", "stop"),
    ("stage", "stage"),
    ("status", "status"),
    ("pairs", "stereo"),
    ("chosen_curvature", "chosen k (1/m)"),
    ("chosen_length_m", "chosen L (m)"),
    ("driven_curvature", "driven k (1/m)"),
    ("driven_length_m", "driven L (m)"),
    ("arcs_refused", "arcs refused"),
    ("unknown_cells", "unknown cells"),
    ("time_ms", "map + arcs (ms)"),
)


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def navigation_section(folder: str | Path) -> str | None:
    """The HTML fragment (``<h3>`` heading, table, overlays) of ``folder``'s navigation.

    Returns None when the folder holds no ``navigation.json``; a fragment saying so when the
    file cannot be read.
    """
    p = Path(folder)
    path = p / JSON_NAME
    if not path.is_file():
        return None
    title = "<h3>navigation</h3>"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        stops = list(doc["stops"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        why = html.escape(f"{path.name}: {err}")
        return f'{title}<p class="bad">navigation outputs unreadable: {why}</p>'
    head = "".join(f"<th>{html.escape(h)}</th>" for _, h in _COLUMNS)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(s.get(k)))}</td>" for k, _ in _COLUMNS) + "</tr>"
        for s in stops
    )
    goal = html.escape(str(doc.get("goal_source", "?")))
    note = (
        f"<p>goal: {goal}, {html.escape(_fmt(doc.get('standoff_m')))} m short of the target; "
        "cyan: the arc chosen, magenta: the arc driven to the next stop, grey: unknown, "
        "red: obstacle.</p>"
    )
    images = []
    for s in stops:
        name = s.get("overlay")
        f = p / str(name) if name else None
        if f is None or not f.is_file():
            continue
        uri = "data:image/png;base64," + base64.b64encode(f.read_bytes()).decode("ascii")
        images.append(
            f'<img src="{uri}" alt="navigation map, stop {html.escape(_fmt(s.get("stop")))}">'
        )
    return (
        f"{title}{note}<table><tr>{head}</tr>{body}</table>"
        f'<div class="thumbs">{"".join(images)}</div>'
    )
