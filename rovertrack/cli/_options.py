"""Click options that several commands share (the tracker's method and parameters)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

__all__ = ["tracker_options"]

F = TypeVar("F", bound=Callable[..., Any])


def tracker_options(func: F) -> F:
    """``--method``, ``--params``, ``--set KEY=VALUE`` (repeatable) and ``--joint-sigma-rad``.

    The command receives ``method``, ``params_file``, ``overrides`` and ``joint_sigma_rad``.
    """
    options = [
        click.option("--method", default="rovertrack", show_default=True, help="Tracker to run."),
        click.option(
            "--params",
            "params_file",
            type=click.Path(dir_okay=False, exists=True, path_type=Path),
            help="YAML or JSON file of tracker parameters (e.g. an earlier run's params.json, "
            "or rovertrack tune's best_params.yaml).",
        ),
        click.option(
            "--set",
            "overrides",
            multiple=True,
            metavar="KEY=VALUE",
            help="Change one parameter, e.g. --set ncc_min_score=0.7 (repeatable).",
        ),
        click.option(
            "--joint-sigma-rad",
            type=click.FloatRange(min=0.0),
            default=0.012,
            show_default=True,
            help="Pointing accuracy of the mast head per joint (prediction and 3D check).",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func
