"""A one-line progress display on stderr (no dependency; click stays in ``cli/``).

On a terminal the line is rewritten in place (``\\r``); elsewhere (logs, pipes) one line is
written per finished stage, so logs stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressLine"]


class ProgressLine:
    """``progress(name, stage, done, total)`` callable that draws ``name: stage [###..] 3/8``.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> p = ProgressLine(stream=buf)
    >>> p("demo", "tracking", 1, 2); p("demo", "tracking", 2, 2)
    >>> buf.getvalue()
    'demo: tracking [####################] 2/2\\n'
    """

    def __init__(self, stream: TextIO | None = None, *, width: int = 20) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0

    def __call__(self, name: str, stage: str, done: int, total: int) -> None:
        finished = done >= total
        now = time.monotonic()
        if not finished and (not self.tty or now - self._last < 0.1):
            return
        self._last = now
        filled = self.width if total <= 0 else min(self.width, self.width * done // total)
        bar = "#" * filled + "." * (self.width - filled)
        line = f"{name}: {stage} [{bar}] {done}/{total}"
        if self.tty:
            self.stream.write("\r" + line + ("\n" if finished else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own."""
        self.stream.write(text + "\n")
        self.stream.flush()
