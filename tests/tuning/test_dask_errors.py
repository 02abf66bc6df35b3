"""``--scheduler`` at something that is not a dask scheduler: one line, exit 2, within the
``--connect-timeout`` (rovertrack/cluster.py through ``rovertrack tune``).

Every server here listens on 127.0.0.1 only and serves a bounded loop; the CLI runs in a
subprocess with a hard ``timeout=`` so that a hang fails the test instead of blocking it.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from rovertrack.cluster import connect_scheduler, scheduler_address
from rovertrack.errors import ConfigError
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]
SMALL = ["scenario.step_m=1.0", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1"]
TIMEOUT_S = 2
# A hang is caught here: the timeout plus the start of Python, dask and a traverse check.
HARD_S = 60


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("dask")
    simulate(load_config("small", seed=5, overrides=SMALL), root / "trav")
    return root / "trav"


def _serve(on_accept: Callable[[socket.socket], None]) -> Iterator[str]:
    """A loopback server running ``on_accept`` for each connection until the test ends."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    server.settimeout(0.1)
    stop = threading.Event()
    held: list[socket.socket] = []

    def loop() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            held.append(conn)
            with contextlib.suppress(OSError):
                on_accept(conn)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5)
        for conn in held:
            conn.close()
        server.close()


@pytest.fixture
def silent_server() -> Iterator[str]:
    """Accepts every connection and never sends a byte."""
    yield from _serve(lambda conn: None)


@pytest.fixture
def http_server() -> Iterator[str]:
    """Answers every connection at once with an HTTP response and random bytes, then closes."""

    def answer(conn: socket.socket) -> None:
        head = b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: 65536\r\n\r\n"
        conn.sendall(head + os.urandom(65536))
        conn.shutdown(socket.SHUT_RDWR)

    yield from _serve(answer)


@pytest.fixture
def refused() -> str:
    with socket.socket() as s:  # a port nobody listens on once it is closed
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def run_tune(traverse: Path, out: Path, address: str) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable,
        "-m",
        "rovertrack.cli.main",
        "tune",
        str(traverse),
        "-o",
        str(out),
        "--trials",
        "1",
        "--scheduler",
        address,
        "--connect-timeout",
        str(TIMEOUT_S),
    ]
    # TimeoutExpired here is a hang (a guard, not a speed measurement).
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=HARD_S)


def assert_one_line(res: subprocess.CompletedProcess[str], address: str, reason: str) -> None:
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr  # no traceback, no Client.__del__ noise at exit
    assert lines[0].startswith(f"error: --scheduler {address}: "), lines[0]
    assert reason in lines[0], lines[0]


def test_silent_server(traverse: Path, tmp_path: Path, silent_server: str) -> None:
    res = run_tune(traverse, tmp_path / "o", silent_server)
    assert_one_line(res, silent_server, f"did not answer the dask handshake within {TIMEOUT_S} s")


def test_non_dask_service(traverse: Path, tmp_path: Path, http_server: str) -> None:
    res = run_tune(traverse, tmp_path / "o", http_server)
    assert_one_line(res, http_server, "is not a dask scheduler")
    assert "its answer is not the dask protocol (it sent b'HTTP/1.1 200 OK" in res.stderr


def test_refused_port(traverse: Path, tmp_path: Path, refused: str) -> None:
    res = run_tune(traverse, tmp_path / "o", refused)
    assert_one_line(res, refused, f"cannot reach a dask scheduler within {TIMEOUT_S} s")
    assert "connection refused" in res.stderr


def test_not_an_address(traverse: Path, tmp_path: Path) -> None:
    res = run_tune(traverse, tmp_path / "o", "notaurl")
    assert_one_line(res, "notaurl", "expected SCHEME://HOST:PORT")


@pytest.mark.parametrize(
    ("address", "expected"),
    [
        ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        ("tcp://sched.example:8786", "tcp://sched.example:8786"),
        ("TLS://10.0.0.2:8786/", "tls://10.0.0.2:8786"),
        ("ws://[::1]:8786", "ws://[::1]:8786"),
        ("wss://host-1:443", "wss://host-1:443"),
    ],
)
def test_addresses_are_normalised(address: str, expected: str) -> None:
    assert scheduler_address(address) == expected


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("notaurl", "no port"),
        ("tcp://", "not an address"),
        ("tcp://host", "no port"),
        ("http://host:8787", "unknown scheme 'http'"),
        ("ucx://host:1", "unknown scheme 'ucx'"),
        ("inproc://192.168.1.2/123/1", "exist only inside one Python process"),
        ("tcp://host:1:2", "not an address"),
        ("tcp://host:0", "port 0 is outside 1..65535"),
        ("tcp://host:70000", "port 70000 is outside 1..65535"),
        ("tcp://a b:1", "not an address"),
        ("", "not an address"),
    ],
)
def test_bad_addresses_are_refused(address: str, message: str) -> None:
    with pytest.raises(ConfigError, match=rf"^--scheduler {address}: .*{message}"):
        scheduler_address(address)


def test_timeout_must_be_positive() -> None:
    with pytest.raises(ConfigError, match="--connect-timeout: expected seconds > 0"):
        connect_scheduler("tcp://127.0.0.1:9", 0.0)


def test_unresolvable_host() -> None:
    with pytest.raises(ConfigError, match=r"cannot resolve host 'no-such-host\.invalid'"):
        connect_scheduler("tcp://no-such-host.invalid:8786", 2.0)


FAILED_START = """
import distributed
from rovertrack.cluster import _forget_client
try:
    distributed.Client("notaurl", timeout=1, set_as_default=False)
except ValueError as err:
    if {forget}:
        _forget_client(err)
print("done")
"""


@pytest.mark.parametrize("forget", [True, False])
def test_a_failed_client_start_is_quiet_at_exit(forget: bool) -> None:
    # dask's Client.__del__ waits on the dead loop of a Client whose start failed and prints a
    # TimeoutError traceback at exit; connect_scheduler marks such a Client closed.
    code = FAILED_START.format(forget=forget)
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=HARD_S
    )
    assert res.returncode == 0 and res.stdout.strip() == "done", res.stderr
    noisy = "Exception ignored" in res.stderr and "TimeoutError" in res.stderr
    if not forget and not noisy:
        pytest.skip("this dask version is quiet without the fix: the control shows nothing")
    assert noisy != forget, res.stderr  # the control (no fix) shows the noise the fix removes
