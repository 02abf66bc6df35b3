"""Running a study's trials: in this process, in local worker processes, or as tasks on an
existing dask.distributed cluster (:func:`run_sweep`).

Each trial is one call of :func:`run_trial`: load the study, ``study.optimize(n_trials=1)`` with
a TPE sampler that reads every finished trial from the storage and, with the constant liar,
treats running ones as bad so that parallel workers spread out. The storage
(:mod:`rovertrack.tuning.study`) is the only thing the workers share; there is no scheduler of
our own. ``workers=K`` runs the calls in K local processes (spawned, not forked: a forked
SQLAlchemy engine is unsafe); ``scheduler=ADDRESS`` submits them to a dask cluster through
:class:`distributed.Client`, whose workers need rovertrack installed, the traverses at the same
paths and the storage reachable (a shared file system for SQLite).

A sweep runs only the trials the study lacks to hold ``n_trials`` finished ones, so an
interrupted sweep rerun with the same ``n_trials`` ends with exactly that many, and the trials
it had finished are kept. ``stop`` (the CLI's Ctrl-C) starts no new trial and lets the running
ones finish.
"""

from __future__ import annotations

import functools
import math
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from rovertrack.cluster import DEFAULT_CONNECT_TIMEOUT_S, connect_scheduler
from rovertrack.errors import ConfigError
from rovertrack.tuning._deps import import_optuna
from rovertrack.tuning.objective import evaluate
from rovertrack.tuning.study import (
    SweepConfig,
    finished_trials,
    get_storage,
    make_sampler,
    open_study,
)

__all__ = ["SweepSummary", "TrialOutcome", "run_sweep", "run_trial"]


@dataclass(frozen=True)
class TrialOutcome:
    """What one finished trial reports back to the driver."""

    number: int
    state: str
    value: float
    note: str = ""


@dataclass(frozen=True)
class SweepSummary:
    """The study after a sweep: trials finished before and now, and the best one."""

    finished_before: int
    ran: int
    finished: int
    best_number: int | None
    best_value: float


_TRAVERSES: dict[str, Any] = {}  # per worker process: opened once, reused by every trial


def _open(paths: Sequence[str]) -> list[Any]:
    from rovertrack.datasets import open_traverse

    for p in paths:
        if p not in _TRAVERSES:
            _TRAVERSES[p] = open_traverse(p)
    return [_TRAVERSES[p] for p in paths]


def run_trial(config: SweepConfig, index: int) -> TrialOutcome:
    """Run one trial of the study (the task every worker runs; ``index`` seeds its sampler).

    Raises
    ------
    ConfigError, DatasetError
        A traverse cannot be read or has no truth; any other exception of the tracker is a
        bug, and optuna records the trial as ``FAIL`` before it propagates.
    """
    optuna = import_optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # the driver reports each trial
    if config.threads is not None:
        import cv2

        cv2.setNumThreads(config.threads)
    traverses = _open(config.traverses)
    study = optuna.load_study(
        study_name=config.study_name,
        storage=get_storage(config.storage),
        sampler=make_sampler(config, index),
    )

    def objective(trial: Any) -> float:
        raw = config.space.suggest(trial)
        try:
            params = config.space.params_for(raw, f"trial {trial.number}")
        except ConfigError as err:
            trial.set_user_attr("infeasible", str(err))
            raise optuna.TrialPruned(str(err)) from err
        ev = evaluate(
            params,
            traverses,
            objective=config.objective,
            penalty_px=config.penalty_px,
            cameras=config.cameras,
        )
        trial.set_user_attr("evaluation", ev.attrs())
        return ev.value

    done: list[Any] = []
    study.optimize(objective, n_trials=1, callbacks=[lambda _s, t: done.append(t)])
    t = done[0]
    value = math.nan if t.value is None else float(t.value)
    return TrialOutcome(t.number, t.state.name, value, str(t.user_attrs.get("infeasible", "")))


def run_sweep(
    config: SweepConfig,
    n_trials: int,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    on_trial: Callable[[TrialOutcome], None] | None = None,
    stop: Callable[[], bool] | None = None,
    on_start: Callable[[int, int], None] | None = None,
) -> SweepSummary:
    """Run the trials the study lacks to hold ``n_trials`` finished ones.

    Parameters
    ----------
    config : SweepConfig
    n_trials : int
        Finished trials the study should hold in total (a rerun continues).
    workers : int
        Local processes running trials at once (1: this process).
    scheduler : str, optional
        Address of a dask scheduler (``tcp://host:8786``): run the trials as tasks there.
    connect_timeout_s : float
        How long to wait for the scheduler before failing
        (:func:`rovertrack.cluster.connect_scheduler`).
    on_trial : callable, optional
        Called with each :class:`TrialOutcome` as trials finish (progress).
    stop : callable, optional
        Polled while trials run; once it returns True no new trial starts, the running ones
        finish (and are stored), and the sweep returns (the CLI's Ctrl-C).
    on_start : callable, optional
        Called once before the first trial with the finished trials the study held and the
        number of trials to run now (a progress bar's total).

    Raises
    ------
    ConfigError
        Bad counts, an unreachable scheduler or storage, a study made for something else.
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        msg = f"--trials: expected an integer >= 1, got {n_trials!r}"
        raise ConfigError(msg)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        msg = f"--workers: expected an integer >= 1, got {workers!r}"
        raise ConfigError(msg)
    client = connect_scheduler(scheduler, connect_timeout_s) if scheduler else None
    outcomes: list[TrialOutcome] = []

    def report(o: TrialOutcome) -> None:
        outcomes.append(o)
        if on_trial is not None:
            on_trial(o)

    halt = stop or (lambda: False)
    try:
        study = open_study(config)
        before = finished_trials(study)
        indices = range(before, max(before, n_trials))
        if on_start is not None:
            on_start(before, len(indices))
        task = functools.partial(run_trial, config)
        if client is not None:
            _on_dask(client, task, indices, report, halt)
        elif workers == 1:
            for i in indices:
                if halt():
                    break
                report(task(i))
        else:
            _on_processes(task, indices, workers, report, halt)
    finally:
        if client is not None:
            client.close()
    optuna = import_optuna()
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    best = min(complete, key=lambda t: t.value) if complete else None
    return SweepSummary(
        finished_before=before,
        ran=len(outcomes),
        finished=finished_trials(study),
        best_number=None if best is None else best.number,
        best_value=math.nan if best is None else float(best.value),
    )


_POLL_S = 0.2  # how often a waiting driver checks ``stop``


def _ignore_sigint() -> None:
    """Worker processes leave Ctrl-C to the driver, which lets their running trial finish."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _on_processes(
    task: Callable[[int], TrialOutcome],
    indices: range,
    workers: int,
    report: Callable[[TrialOutcome], None],
    stop: Callable[[], bool],
) -> None:
    ctx = get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_ignore_sigint) as pool:
        pending = {pool.submit(task, i) for i in indices}
        try:
            while pending:
                done, pending = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for fut in done:
                    if not fut.cancelled():
                        report(fut.result())
                if stop():
                    for fut in pending:
                        fut.cancel()  # not started yet; running ones finish
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _on_dask(
    client: Any,
    task: Callable[[int], TrialOutcome],
    indices: range,
    report: Callable[[TrialOutcome], None],
    stop: Callable[[], bool],
) -> None:
    futures = client.map(task, list(indices), pure=False)
    pending = set(futures)
    try:
        while pending:
            for fut in [f for f in pending if f.done()]:
                pending.discard(fut)
                if not fut.cancelled():
                    report(fut.result())
            if stop():
                # A running trial goes on on its worker and stores its result; the rest never
                # start.
                client.cancel(list(pending))
                return
            time.sleep(_POLL_S)
    except BaseException:
        client.cancel(list(pending))
        raise
