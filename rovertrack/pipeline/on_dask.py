"""Traverses as tasks on an existing dask cluster (``rovertrack run --scheduler ADDRESS``).

The deployment assumption is a filesystem the client and every worker share, at the same
path: the workers read the traverses and write ``OUT/NAME`` themselves (the same files, the
same ``--resume`` as a local run; the client writes only the summary). :func:`check_workers`
makes sure of it before any work: the client writes a probe file with a random token into
``OUT``, every worker reads it back, writes its own reply beside it and looks for each
traverse's ``traverse.yaml``; the client then reads the replies. A worker that cannot (another
machine's local folder of the same name, a read-only mount, no rovertrack installed, another
rovertrack version) is a one-line error naming the worker and what to fix. The check covers
the workers present when the run starts. :func:`run_on_dask` submits the tasks and reports
each result as it arrives; ``distributed`` is imported by the caller's client only.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import socket
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rovertrack import __version__
from rovertrack.errors import ConfigError, OutputError
from rovertrack.fileio import atomic_write_text

__all__ = ["PROBE_PREFIX", "check_workers", "run_on_dask"]

#: Name prefix of the probe files :func:`check_workers` writes into OUT (and removes).
PROBE_PREFIX = ".rovertrack-probe-"
_SHARED = "--scheduler runs need OUT and the traverses on a filesystem shared by the workers"


def _write_probe(path: Path, token: str) -> None:
    atomic_write_text(path, token + "\n")


def _probe(out: str, name: str, token: str, traverses: Sequence[str]) -> dict[str, str]:
    """On a worker: read the client's probe in ``out``, write a reply, look for the traverses.

    Returns ``version`` (this worker's rovertrack), ``reply`` (the reply's file name, "" when
    none was written) and ``problem`` (what this worker cannot see or write; "" when fine).
    """
    where = f"{socket.gethostname()}-{os.getpid()}"
    answer = {"version": __version__, "reply": "", "problem": ""}
    probe = Path(out) / name
    try:
        seen = probe.read_text(encoding="utf-8").strip()
    except OSError as err:
        answer["problem"] = f"{out}: cannot read the probe file there ({type(err).__name__})"
        return answer
    if seen != token:
        answer["problem"] = f"{out}: another folder of that name (its probe file differs)"
        return answer
    reply = f"{name}.{where}"
    try:
        _write_probe(Path(out) / reply, token)
    except OutputError as err:
        answer["problem"] = f"{out}: cannot write there ({err})"
        return answer
    answer["reply"] = reply
    for t in traverses:
        if not (Path(t) / "traverse.yaml").is_file():
            answer["problem"] = f"{t}: no traverse.yaml there"
            break
    return answer


def check_workers(
    client: Any, out: Path, traverses: Sequence[Path], *, timeout_s: float
) -> list[str]:
    """The workers' addresses, after checking that each can run rovertrack's tasks here.

    Parameters
    ----------
    client : distributed.Client
    out : Path
        The run's output folder, absolute (it exists: the caller made it).
    traverses : sequence of Path
        The traverse folders, absolute.
    timeout_s : float
        Seconds to wait for a first worker when the scheduler has none.

    Raises
    ------
    ConfigError
        No worker joined within ``timeout_s``; a worker cannot import rovertrack or runs
        another version.
    OutputError
        A worker cannot read the probe in ``out``, write beside it, or see a traverse; the
        client cannot read a worker's reply.
    """
    address = str(getattr(client.scheduler, "address", "") or "")
    where = f"--scheduler {address}"
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except Exception:  # dask's TimeoutError (its class moved between versions)
        msg = (
            f"{where}: no dask worker joined the scheduler within {timeout_s:g} s; start one "
            f"with `dask worker {address}`"
        )
        raise ConfigError(msg) from None
    token = secrets.token_hex(16)
    name = f"{PROBE_PREFIX}{token[:12]}"
    probe = out / name
    _write_probe(probe, token)
    replies: list[Path] = []
    try:
        args = (str(out), name, token, [str(t) for t in traverses])
        answers = client.run(_probe, *args, on_error="return")
        for worker, ans in sorted(answers.items()):
            if isinstance(ans, BaseException):
                msg = (
                    f"{where}: worker {worker} cannot run rovertrack's check "
                    f"({type(ans).__name__}: {ans}); install rovertrack {__version__} there"
                )
                raise ConfigError(msg)
            if ans.get("reply"):
                replies.append(out / ans["reply"])
            if ans.get("version") != __version__:
                msg = (
                    f"{where}: worker {worker} runs rovertrack {ans.get('version')}, this is "
                    f"{__version__}; install the same version on the workers"
                )
                raise ConfigError(msg)
            if ans.get("problem"):
                raise OutputError(f"worker {worker}: {ans['problem']}; {_SHARED}, same paths")
            try:
                back = (out / ans["reply"]).read_text(encoding="utf-8").strip()
            except OSError:
                back = ""
            if back != token:
                msg = f"{out}: worker {worker}'s probe reply is not visible here; {_SHARED}"
                raise OutputError(msg)
        return sorted(answers)
    finally:
        for p in [probe, *replies]:
            with contextlib.suppress(OSError):
                p.unlink()


def run_on_dask(
    client: Any,
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    done: Callable[[int, Any], None],
    failed: Callable[[int, str], None],
    *,
    key_prefix: str,
) -> None:
    """Run ``fn(item)`` for every item as a dask task; report each as it finishes.

    ``done(i, result)`` gets each result; ``failed(i, error)`` a task that raised or whose
    worker died (after dask's retries). An interrupt (Ctrl-C) cancels the tasks not finished.
    """
    from distributed import as_completed

    run = secrets.token_hex(4)
    futures = [
        client.submit(fn, item, key=f"{key_prefix}-{run}-{i}", pure=False)
        for i, item in enumerate(items)
    ]
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for fut in as_completed(futures, loop=client.loop):
            i = index[fut.key]
            try:
                result = fut.result()
            except Exception as err:
                failed(i, f"{type(err).__name__}: {err} (the task on the dask cluster failed)")
            else:
                done(i, result)
    except BaseException:
        client.cancel(futures)
        raise
