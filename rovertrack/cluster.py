"""Connecting to a dask.distributed scheduler (``--scheduler ADDRESS``), failing in one line.

Every command that takes ``--scheduler`` connects through :func:`connect_scheduler`. It checks
the address (``tcp://``, ``tls://``, ``ws://`` or ``wss://`` with a host and a port), opens a
TCP connection and asks the service who it is (the dask handshake, then the ``identity`` op)
within ``--connect-timeout`` seconds, and only then builds the :class:`distributed.Client`.
dask's own ``Client`` waits forever for the handshake of a server that accepts and never
answers, tries to allocate what another service's first bytes claim as a frame size, and
prints a ``Client.__del__`` traceback at exit after a failed start; here every one of those
is a :class:`~rovertrack.errors.ConfigError` naming the option, the address and the reason.
``distributed`` is imported only when a scheduler is named (the optional extra ``tune``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import socket
import time
from collections.abc import Iterator
from typing import Any

from rovertrack.errors import ConfigError

__all__ = ["DEFAULT_CONNECT_TIMEOUT_S", "SCHEMES", "connect_scheduler", "scheduler_address"]

#: Seconds ``--connect-timeout`` waits for a scheduler by default.
DEFAULT_CONNECT_TIMEOUT_S = 5.0
#: Address schemes of dask's network transports (all over TCP).
SCHEMES = ("tcp", "tls", "ws", "wss")
_ADDRESS = re.compile(
    r"(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?"
    r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(?P<port>[0-9]{1,6}))?/?"
)
_HINT = "expected SCHEME://HOST:PORT with SCHEME tcp, tls, ws or wss, e.g. tcp://127.0.0.1:8786"
_NOT_DASK = (
    "the service there is not a dask scheduler (dask listens on 8786 by default; 8787 is "
    "its dashboard)"
)
_QUIET = ("distributed.comm", "distributed.core", "distributed.protocol", "distributed.client")


def scheduler_address(address: str, option: str = "--scheduler") -> str:
    """The normalised scheduler address (``host:port`` becomes ``tcp://host:port``).

    Raises
    ------
    ConfigError
        No host or port, a port outside 1..65535, a scheme dask cannot reach across processes.
    """
    where = f"{option} {address}"
    scheme = address.split("://", 1)[0].lower() if "://" in address else "tcp"
    if scheme == "inproc":
        msg = f"{where}: inproc:// addresses exist only inside one Python process: {_HINT}"
        raise ConfigError(msg)
    if scheme not in SCHEMES:
        raise ConfigError(f"{where}: unknown scheme {scheme!r}: {_HINT}")
    m = _ADDRESS.fullmatch(address.strip())
    if m is None or m["port"] is None:
        why = "no port" if m is not None else "not an address"
        raise ConfigError(f"{where}: {why}: {_HINT}")
    port = int(m["port"])
    if not 1 <= port <= 65535:
        raise ConfigError(f"{where}: port {port} is outside 1..65535")
    return f"{scheme}://{m['host']}:{port}"


def connect_scheduler(
    address: str,
    timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    *,
    option: str = "--scheduler",
    local: str = "--workers",
) -> Any:
    """A :class:`distributed.Client` of the scheduler at ``address``, checked within ``timeout_s``.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (or tls, ws, wss; ``host:port`` means tcp).
    timeout_s : float
        Seconds for the whole check: reaching the port, the handshake and the identity answer
        (refused connections are retried until then, for a scheduler that is starting up).
    option : str
        The option's name in messages.
    local : str
        The command's option for local processes, suggested when no scheduler answers.

    Returns
    -------
    distributed.Client
        Not the default client; close it (``client.close()``) when done.

    Raises
    ------
    ConfigError
        A bad address, a host that does not resolve, nothing listening, a service that does not
        answer or answers as something other than a dask scheduler, within ``timeout_s``.
    MissingExtraError
        ``distributed`` is not installed.
    """
    from rovertrack.tuning._deps import import_distributed

    addr = scheduler_address(address, option)
    where = f"{option} {address}"
    if not timeout_s > 0:
        raise ConfigError(f"--connect-timeout: expected seconds > 0, got {timeout_s!r}")
    distributed = import_distributed()
    deadline = time.monotonic() + timeout_s
    with _quiet_dask():
        asyncio.run(_check(addr, where, timeout_s, deadline, local))
        left = max(deadline - time.monotonic(), 1.0)
        try:
            return distributed.Client(addr, timeout=left, set_as_default=False)
        except Exception as err:  # it answered the check a moment ago: gone since, or refused
            _forget_client(err)
            msg = f"{where}: the dask client could not start ({type(err).__name__}: {err})"
            raise ConfigError(msg) from None


async def _check(
    addr: str, where: str, timeout_s: float, deadline: float, local: str = "--workers"
) -> None:
    """Reach the port, then ask the service for its identity, all before ``deadline``."""
    rest = addr.split("://", 1)[1]
    host, port = rest.rsplit(":", 1)
    await _reach(host.strip("[]"), int(port), where, timeout_s, deadline, local)
    try:
        identity = await asyncio.wait_for(_identity(addr), max(deadline - time.monotonic(), 0.01))
    except TimeoutError:
        msg = (
            f"{where}: accepted the connection but did not answer the dask handshake within "
            f"{timeout_s:g} s; {_NOT_DASK}, or it is overloaded (--connect-timeout)"
        )
        raise ConfigError(msg) from None
    except Exception as err:  # garbage frames: MemoryError, msgpack errors, a closed comm
        sent = await _first_bytes(host.strip("[]"), int(port), deadline)
        why = f"it sent {sent!r}" if sent else _brief(err)
        msg = f"{where}: {_NOT_DASK}: its answer is not the dask protocol ({why})"
        raise ConfigError(msg) from None
    kind = identity.get("type") if isinstance(identity, dict) else None
    if kind != "Scheduler":
        what = f"a dask {kind}" if isinstance(kind, str) else "something else"
        msg = f"{where}: answered as {what}, not as a dask scheduler; give the scheduler's address"
        raise ConfigError(msg)


async def _reach(
    host: str, port: int, where: str, timeout_s: float, deadline: float, local: str = "--workers"
) -> None:
    """Open and close a TCP connection, retrying a refusal until ``deadline``."""
    pause = 0.05
    while True:
        left = deadline - time.monotonic()
        try:
            _, writer = await asyncio.wait_for(asyncio.open_connection(host, port), max(left, 0.01))
        except socket.gaierror as err:
            raise ConfigError(f"{where}: cannot resolve host {host!r} ({err})") from None
        except (TimeoutError, OSError) as err:
            if time.monotonic() + pause < deadline and isinstance(err, ConnectionRefusedError):
                await asyncio.sleep(pause)
                pause = min(2 * pause, 0.5)
                continue
            why = "timed out" if isinstance(err, TimeoutError) else _brief(err)
            if isinstance(err, ConnectionRefusedError):
                why = "connection refused"
            msg = (
                f"{where}: cannot reach a dask scheduler within {timeout_s:g} s ({why}); start "
                f"one with `dask scheduler` and `dask worker ADDRESS`, or use {local}"
            )
            raise ConfigError(msg) from None
        writer.close()
        with contextlib.suppress(OSError):
            await writer.wait_closed()
        return


async def _first_bytes(host: str, port: int, deadline: float, n: int = 24) -> bytes:
    """What a service that is not dask sends first (for the message), b"" if nothing in time."""
    try:
        async with asyncio.timeout(max(deadline - time.monotonic(), 0.01)):
            reader, writer = await asyncio.open_connection(host, port)
            try:
                return await reader.read(n)
            finally:
                writer.close()
                with contextlib.suppress(OSError):
                    await writer.wait_closed()
    except (TimeoutError, OSError):
        return b""


async def _identity(addr: str) -> Any:
    """The ``identity`` answer of the dask service at ``addr`` (handshake included)."""
    from distributed.comm import connect
    from distributed.security import Security

    args = Security().get_connection_args("client")
    comm = await connect(addr, timeout=None, **args)
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        comm.abort()


def _brief(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:120]}" if text else type(err).__name__


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Keep dask's connection warnings off stderr while we check (the error says it all)."""
    loggers = [logging.getLogger(n) for n in _QUIET]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _forget_client(err: BaseException) -> None:
    """Mark the half-started Client in ``err``'s traceback closed and stop its loop thread, so
    that its ``__del__`` does not wait on a dead loop and print a TimeoutError at exit."""
    from distributed import Client

    tb = err.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, Client):
            with contextlib.suppress(Exception):
                obj.status = "closed"
                obj._loop_runner.stop()
            return
        tb = tb.tb_next
