"""Fuzz and damage suites: every input ends in a result or a RovertrackError, never a hang.

:func:`bounded` is the hang guard of the in-process cases: it runs a call in a daemon thread
and fails the test when the call has not returned in time (the thread is left behind, the
test run goes on).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

__all__ = ["HANG_S", "bounded"]

T = TypeVar("T")
#: Seconds a single parser or reader call may take before it counts as a hang.
HANG_S = 20.0


def bounded(fn: Callable[[], T], seconds: float = HANG_S) -> T:
    """``fn()``, re-raising what it raised; AssertionError if it runs past ``seconds``."""
    box: dict[str, object] = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as err:  # handed to the caller's thread
            box["error"] = err

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        raise AssertionError(f"{fn!r} did not end within {seconds:g} s (a hang)")
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return box["value"]  # type: ignore[return-value]
