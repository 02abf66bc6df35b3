"""``report.html``: a study's optimisation history, parameter importances and best parameters.

One self-contained page (the plots are PNGs embedded as ``data:`` URIs, no scripts, no links
to fetch), drawn with matplotlib's object API (no pyplot state, any backend) from the study's
storage. Importances are optuna's default (fANOVA over the completed trials); they need a few
completed trials with varied values, and the page says so when there are too few.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rovertrack.errors import ConfigError
from rovertrack.fileio import atomic_write_text
from rovertrack.tracking.params import TrackerParams
from rovertrack.tuning._deps import import_optuna
from rovertrack.tuning.outputs import best_trial, trial_rows
from rovertrack.tuning.space import SearchSpace

__all__ = ["REPORT_NAME", "importances", "write_report"]

REPORT_NAME = "report.html"
_MIN_FOR_IMPORTANCE = 4


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _history_png(study: Any) -> str | None:
    from matplotlib.figure import Figure

    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if not done:
        return None
    done.sort(key=lambda t: t.number)
    x = [t.number for t in done]
    y = [float(t.value) for t in done]
    best, run = [], math.inf
    for v in y:
        run = min(run, v)
        best.append(run)
    fig = Figure(figsize=(7.0, 3.6))
    ax = fig.add_subplot()
    ax.plot(x, y, "o", ms=4, color="tab:blue", label="trial")
    ax.step(x, best, where="post", color="tab:red", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (px)")
    if min(y) > 0:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Optimisation history")
    return _png(fig)


def importances(study: Any) -> tuple[dict[str, float], str]:
    """optuna's parameter importances (fANOVA), or ``({}, why not)`` with too few trials."""
    optuna = import_optuna()
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if len(done) < _MIN_FOR_IMPORTANCE:
        return {}, f"importances need at least {_MIN_FOR_IMPORTANCE} completed trials"
    try:
        with warnings.catch_warnings():
            # A parameter that took one value in every trial cannot be ranked; optuna warns.
            warnings.simplefilter("ignore", UserWarning)
            return dict(optuna.importance.get_param_importances(study)), ""
    except (ValueError, RuntimeError, ZeroDivisionError) as err:
        return {}, f"importances could not be computed: {err}"


def _importance_png(values: Mapping[str, float]) -> str | None:
    from matplotlib.figure import Figure

    if not values:
        return None
    names = list(values)[::-1]
    fig = Figure(figsize=(7.0, 0.35 * len(names) + 1.2))
    ax = fig.add_subplot()
    ax.barh(names, [values[n] for n in names], color="tab:green")
    ax.set_xlabel("importance (fANOVA, share of the objective's variance)")
    ax.set_title("Parameter importances")
    ax.grid(True, axis="x", alpha=0.3)
    return _png(fig)


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _show(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (tuple, list)):
        return " ".join(str(x) for x in v)
    return str(v)


def write_report(
    study: Any,
    space: SearchSpace,
    path: str | os.PathLike[str],
    *,
    about: Mapping[str, Any],
    identity: Mapping[str, Any],
) -> Path:
    """Write the study's page to ``path`` atomically (see the module docstring)."""
    trials = study.get_trials(deepcopy=False)
    states: dict[str, int] = {}
    for t in trials:
        states[t.state.name] = states.get(t.state.name, 0) + 1
    best = best_trial(study)
    try:
        defaults = TrackerParams().updated(space.fixed)
    except ConfigError:
        defaults = TrackerParams()  # fixed values feasible only with searched ones
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>rovertrack tune: {html.escape(study.study_name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:1em auto}"
        "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
        "padding:2px 6px;text-align:right}th{background:#eee}</style></head><body>",
        f"<h1>Tuning study {html.escape(study.study_name)}</h1>",
        f"<p>Generated {html.escape(str(about['generated_utc']))} UTC by rovertrack "
        f"{html.escape(str(about['rovertrack_version']))} (git "
        f"{html.escape(str(about['git_revision'] or 'unknown'))}) with "
        f"<code>{html.escape(str(about['command']))}</code>.</p>",
        f"<p>Objective: <b>{html.escape(str(identity['objective']))}</b> error (px), lost "
        f"visible images counted as {identity['penalty_px']:g} px; cameras: "
        f"{html.escape(str(identity['cameras']))}; traverses: "
        f"{html.escape(', '.join(identity['traverses']))}.</p>",
        "<p>Trials: "
        + html.escape(", ".join(f"{n} {s.lower()}" for s, n in sorted(states.items())))
        + (
            f". Best: trial {best.number}, {best.value:.4g} px.</p>"
            if best is not None
            else ". No completed trial yet.</p>"
        ),
    ]
    history = _history_png(study)
    if history:
        parts.append(f"<img alt='optimisation history' src='{history}'>")
    imp, why = importances(study)
    png = _importance_png(imp)
    parts.append(f"<img alt='parameter importances' src='{png}'>" if png else f"<p>{why}.</p>")
    if best is not None:
        tuned = space.params_for(best.params)
        rows = [
            [n, _show(getattr(defaults, n)), _show(getattr(tuned, n)), f"{imp.get(n, 0.0):.3f}"]
            for n in space.names
        ]
        parts += [
            "<h2>Best parameters</h2>",
            _table(["parameter", "default", "best", "importance"], rows),
        ]
    header, rows = trial_rows(study, space)
    parts += ["<h2>Trials</h2>", _table(header, rows), "</body></html>"]
    atomic_write_text(path, "\n".join(parts))
    return Path(path)
