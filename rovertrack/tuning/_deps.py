"""The optional extra ``tune``: optuna and dask.distributed, imported when first needed."""

from __future__ import annotations

import importlib
from types import ModuleType

from rovertrack.errors import RovertrackError

__all__ = ["MissingExtraError", "import_distributed", "import_optuna"]


class MissingExtraError(RovertrackError, ImportError):
    """An optional dependency of rovertrack is not installed; the message says how to get it."""


def _import(module: str, purpose: str) -> ModuleType:
    try:
        return importlib.import_module(module)
    except ImportError as err:
        msg = (
            f"{purpose} needs the {module.split('.')[0]} package, which is not installed: "
            f"pip install 'rovertrack[tune]' ({err})"
        )
        raise MissingExtraError(msg) from err


def import_optuna() -> ModuleType:
    """The ``optuna`` module, or a :class:`MissingExtraError` naming ``rovertrack[tune]``."""
    return _import("optuna", "tuning")


def import_distributed() -> ModuleType:
    """The ``distributed`` module, or a :class:`MissingExtraError` naming ``rovertrack[tune]``."""
    return _import("distributed", "running trials on a dask cluster (--scheduler)")
