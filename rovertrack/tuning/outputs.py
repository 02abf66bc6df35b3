"""A study's results on disk: ``best_params.yaml``, ``trials.csv`` (and ``report.html``).

Everything is read back from the study's storage, so the files can be rewritten at any time
(``rovertrack tune`` with ``--trials`` not above the finished count only rewrites them), and
every file is written atomically.
"""

from __future__ import annotations

import csv
import datetime
import io
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from rovertrack import __version__
from rovertrack.fileio import atomic_write_text
from rovertrack.tracking.params import TrackerParams
from rovertrack.tuning.space import SearchSpace

__all__ = [
    "BEST_NAME",
    "EVALUATION_COLUMNS",
    "TRIALS_NAME",
    "best_trial",
    "provenance",
    "trial_rows",
    "write_best_params",
    "write_trials_csv",
]

BEST_NAME = "best_params.yaml"
TRIALS_NAME = "trials.csv"
#: Statistics of each trial's :class:`~rovertrack.tuning.objective.Evaluation`, in trials.csv.
EVALUATION_COLUMNS = (
    "median_px",
    "p95_px",
    "final_px",
    "images",
    "lost",
    "hidden_tracked",
    "fallback",
    "seconds",
)


def provenance(command: Sequence[str] | None = None) -> dict[str, Any]:
    """Version, git revision, time (UTC) and command line of this run."""
    from rovertrack.provenance import git_revision

    return {
        "rovertrack_version": __version__,
        "git_revision": git_revision(),
        "generated_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(sys.argv if command is None else command),
    }


def best_trial(study: Any) -> Any | None:
    """The completed trial with the lowest value (the earliest of ties), or None."""
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, (tuple, list)):
        return " ".join(str(v) for v in value)
    return str(value)


def trial_rows(study: Any, space: SearchSpace) -> tuple[list[str], list[list[str]]]:
    """The header and one row of cells per trial (parameters decoded, tuples as ``6 8 10``)."""
    header = [
        "number",
        "state",
        "value",
        "origin",
        *EVALUATION_COLUMNS,
        "started_utc",
        "duration_s",
        "note",
        *space.names,
    ]
    rows = []
    for t in study.get_trials(deepcopy=False):
        ev = t.user_attrs.get("evaluation", {})
        params = space.decode(t.params)
        duration = (
            (t.datetime_complete - t.datetime_start).total_seconds()
            if t.datetime_complete is not None and t.datetime_start is not None
            else None
        )
        started = None if t.datetime_start is None else t.datetime_start.isoformat(" ", "seconds")
        cells = [
            t.number,
            t.state.name,
            t.value,
            t.user_attrs.get("origin", "sampler"),
            *(ev.get(c) for c in EVALUATION_COLUMNS),
            started,
            duration,
            t.user_attrs.get("infeasible", ""),
            *(params.get(n) for n in space.names),
        ]
        rows.append([_cell(c) for c in cells])
    return header, rows


def write_trials_csv(study: Any, space: SearchSpace, path: str | os.PathLike[str]) -> Path:
    """Every trial of the study, one row each (see :func:`trial_rows`), atomically."""
    header, rows = trial_rows(study, space)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())
    return Path(path)


def write_best_params(
    study: Any,
    space: SearchSpace,
    path: str | os.PathLike[str],
    *,
    about: dict[str, Any],
) -> TrackerParams | None:
    """The best trial's complete parameters as a ``--params`` file; None without a completed
    trial (nothing is written then).

    The file holds every ``TrackerParams`` field (defaults, fixed and tuned values), so it does
    not depend on the defaults of a later version; comments say where it came from.
    """
    best = best_trial(study)
    if best is None:
        return None
    params = space.params_for(best.params, f"trial {best.number}")
    ev = best.user_attrs.get("evaluation", {})
    lines = [
        "# rovertrack tracker parameters: the best trial of a tuning study.",
        f"# generated {about['generated_utc']} UTC by rovertrack {about['rovertrack_version']}"
        f" (git {about['git_revision'] or 'unknown'})",
        f"# command: {about['command']}",
        f"# study {study.study_name!r}: trial {best.number}, {ev.get('objective', 'value')} ="
        f" {best.value:.4g} px (median {ev.get('median_px', math.nan):.4g},"
        f" p95 {ev.get('p95_px', math.nan):.4g}, final {ev.get('final_px', math.nan):.4g} px,"
        f" {ev.get('lost', '?')} lost of {ev.get('images', '?')})",
        "# use: rovertrack track TRAVERSE -o OUT --params best_params.yaml",
        "",
    ]
    body = yaml.safe_dump(params.to_dict(), sort_keys=False, default_flow_style=None)
    atomic_write_text(path, "\n".join(lines) + body)
    return params
