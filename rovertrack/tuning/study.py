"""A tuning study in its storage: what it tunes on, where it lives, how trials are counted.

Storage
    An SQLAlchemy URL; by default the SQLite file ``TUNE/study.db`` (:func:`storage_url`), so a
    rerun with the same output folder loads the study and goes on. SQLite serialises writers:
    every connection waits up to :data:`SQLITE_TIMEOUT_S` for the lock instead of failing with
    "database is locked", which is plenty for trials that write a handful of rows each (use
    PostgreSQL, ``postgresql://user@host/db``, for many machines); every SQLite transaction
    starts with ``BEGIN IMMEDIATE`` (:func:`_begin_immediate`), so optuna's read-then-update
    steps (taking a waiting trial, numbering a new one) cannot interleave between processes.
    Every trial sends a heartbeat (:data:`HEARTBEAT_S`); a trial whose process was killed stops
    beating and is marked ``FAIL`` by the next trial that starts more than :data:`GRACE_S`
    later, so it never counts.

Counting
    A sweep's ``n_trials`` is the total of finished trials the study should hold
    (:func:`finished_trials`: ``COMPLETE`` plus ``PRUNED``, i.e. infeasible parameter
    combinations). A new study's first trial is the defaults (with the space's fixed values),
    so the best trial is never worse than the defaults on the tuning traverses. A stored study
    made for another objective, penalty, cameras, traverses or search space is refused.

The trials themselves are run by :mod:`rovertrack.tuning.sweep`.
"""

from __future__ import annotations

import functools
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rovertrack.errors import ConfigError
from rovertrack.tuning._deps import import_optuna
from rovertrack.tuning.objective import PENALTY_PX
from rovertrack.tuning.space import SearchSpace

__all__ = [
    "DEFAULT_STUDY",
    "GRACE_S",
    "HEARTBEAT_S",
    "SQLITE_TIMEOUT_S",
    "SweepConfig",
    "finished_trials",
    "get_storage",
    "make_sampler",
    "open_study",
    "storage_url",
]

DEFAULT_STUDY = "rovertrack-tune"
#: Seconds an SQLite connection waits for the write lock.
SQLITE_TIMEOUT_S = 120.0
#: Seconds between a running trial's heartbeats, and without one before it counts as dead.
HEARTBEAT_S, GRACE_S = 5, 20
# Tries at opening a storage whose tables another process is creating at the same moment.
_SCHEMA_ATTEMPTS = 5
_SCHEMA_RACES = ("already exists", "alembic_version")
_ATTR = "rovertrack_tune"  # study user attribute: what the study tunes on


@dataclass(frozen=True)
class SweepConfig:
    """Everything a worker needs to run a trial (picklable; sent to every worker).

    Attributes
    ----------
    storage : str
        SQLAlchemy URL of the study's storage.
    study_name : str
    traverses : tuple of str
        Absolute paths of the tuning traverses (the same on every worker).
    space : SearchSpace
    objective : {"median", "p95", "final"}
    penalty_px : float
        See :mod:`rovertrack.tuning.objective`.
    cameras : {"all", "mast"}
    seed : int, optional
        Seed of the sampler; trial ``k`` of the study's history uses ``seed`` and ``k`` (with
        parallel workers the order of trials, and so the result, still varies).
    startup_trials : int
        Random trials before TPE models the results.
    threads : int, optional
        OpenCV threads per trial (1: one core per worker); None leaves OpenCV's default.
    """

    storage: str
    study_name: str
    traverses: tuple[str, ...]
    space: SearchSpace
    objective: str = "p95"
    penalty_px: float = PENALTY_PX
    cameras: str = "all"
    seed: int | None = None
    startup_trials: int = 10
    threads: int | None = 1

    def identity(self) -> dict[str, Any]:
        """What a study's trials are comparable under; a loaded study must match it."""
        return {
            "objective": self.objective,
            "penalty_px": self.penalty_px,
            "cameras": self.cameras,
            "traverses": list(self.traverses),
            "space": self.space.fingerprint(),
        }


def storage_url(out_dir: str | os.PathLike[str], storage: str | None = None) -> str:
    """``storage``, or ``sqlite:///<absolute out_dir>/study.db`` (absolute: workers elsewhere)."""
    if storage:
        return storage
    return f"sqlite:///{Path(out_dir).resolve() / 'study.db'}"


@functools.cache
def get_storage(url: str) -> Any:
    """One optuna RDBStorage per URL and process (heartbeat, SQLite lock timeout and
    ``BEGIN IMMEDIATE``).

    Raises
    ------
    ConfigError
        A bad URL, a missing database driver, an unreachable database.
    """
    optuna = import_optuna()
    from sqlalchemy.exc import SQLAlchemyError

    sqlite = url.startswith("sqlite")
    kwargs: dict[str, Any] = {}
    if sqlite:
        # isolation_level=None: pysqlite emits no BEGIN of its own; _begin_immediate does.
        kwargs = {"connect_args": {"timeout": SQLITE_TIMEOUT_S, "isolation_level": None}}
    for attempt in range(_SCHEMA_ATTEMPTS):
        try:
            with warnings.catch_warnings():
                # The heartbeat is an "experimental" argument of optuna's RDBStorage (stable
                # since 2.x in practice); it is what turns a killed worker's trial into FAIL.
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                storage = optuna.storages.RDBStorage(
                    url, engine_kwargs=kwargs, heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S
                )
            break
        except (SQLAlchemyError, ImportError, ValueError) as err:  # bad URL, driver, database
            # Two processes creating the same new database's tables at once: the second's
            # CREATE TABLE meets the first's ("already exists"), or its schema version row
            # (alembic_version); opening it again finds them made.
            racing = any(m in str(err) for m in _SCHEMA_RACES)
            if racing and attempt + 1 < _SCHEMA_ATTEMPTS:
                time.sleep(0.2)
                continue
            msg = f"--storage {url}: cannot open the study storage: {err}"
            raise ConfigError(msg) from err
    if sqlite:
        from sqlalchemy import event

        event.listen(storage.engine, "begin", _begin_immediate)
    return storage


def _begin_immediate(conn: Any) -> None:
    """Start every SQLite transaction with the write lock (SQLAlchemy's pysqlite recipe).

    optuna reads a trial and then updates it (``SELECT ... FOR UPDATE``, which SQLite ignores);
    pysqlite begins the transaction only at the UPDATE, so two processes could both take the
    same waiting trial. ``BEGIN IMMEDIATE`` makes each transaction atomic: the others wait
    (up to :data:`SQLITE_TIMEOUT_S`).
    """
    conn.exec_driver_sql("BEGIN IMMEDIATE")


def make_sampler(config: SweepConfig, index: int) -> Any:
    """The TPE sampler of trial ``index`` of the study's history (seeded from ``config.seed``)."""
    optuna = import_optuna()
    seed = None if config.seed is None else (config.seed * 1_000_003 + index) % 2**32
    return optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=config.startup_trials, constant_liar=True
    )


def open_study(config: SweepConfig) -> Any:
    """Create the study, or load it when the storage has it (an ``optuna.Study``).

    A new study records :meth:`SweepConfig.identity` and gets the defaults as its first trial.

    Raises
    ------
    ConfigError
        The storage cannot be opened, or the stored study was made with another objective,
        penalty, cameras, traverses or search space (its trials would not be comparable).
    """
    optuna = import_optuna()
    study = optuna.create_study(
        storage=get_storage(config.storage),
        study_name=config.study_name,
        direction="minimize",
        sampler=make_sampler(config, 0),
        load_if_exists=True,
    )
    stored = study.user_attrs.get(_ATTR)
    want = config.identity()
    if stored is None:
        study.set_user_attr(_ATTR, want)
    elif stored != want:
        diff = [k for k in want if stored.get(k) != want[k]]
        msg = (
            f"--storage {config.storage}: study {config.study_name!r} was made with other "
            f"{', '.join(diff)} ({', '.join(f'{k}={stored.get(k)!r}' for k in diff)}); use "
            "another output folder, --storage or --study"
        )
        raise ConfigError(msg)
    _enqueue_defaults(study, config.space)
    return study


def _enqueue_defaults(study: Any, space: SearchSpace) -> None:
    """Queue the defaults (with the fixed values) unless a trial of them is done or pending
    (a defaults trial whose process was killed is queued again once it is marked FAIL)."""
    from rovertrack.tracking.params import TrackerParams

    live = ("COMPLETE", "PRUNED", "WAITING", "RUNNING")
    if any(
        t.user_attrs.get("origin") == "defaults" and t.state.name in live
        for t in study.get_trials(deepcopy=False)
    ):
        return
    try:
        base = TrackerParams().updated(space.fixed)
    except ConfigError:
        return  # the fixed values are feasible only with searched ones
    study.enqueue_trial(space.encode(base), user_attrs={"origin": "defaults"})


def finished_trials(study: Any) -> int:
    """Trials that count towards ``n_trials``: ``COMPLETE`` and ``PRUNED`` (infeasible)."""
    optuna = import_optuna()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return len(study.get_trials(deepcopy=False, states=states))
