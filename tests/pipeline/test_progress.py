"""Tests of rovertrack.pipeline.progress (the stderr progress line)."""

from __future__ import annotations

import io

from rovertrack.pipeline.progress import ProgressLine


def test_progress_line_on_a_log() -> None:
    buf = io.StringIO()
    p = ProgressLine(stream=buf, width=4)
    for k in range(1, 4):
        p("t", "tracking", k, 3)
    p.message("done")
    assert buf.getvalue() == "t: tracking [####] 3/3\ndone\n"  # a log gets the last line only


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_on_a_terminal_is_rewritten_in_place() -> None:
    buf = _Tty()
    p = ProgressLine(stream=buf, width=4)
    p("t", "tracking", 1, 2)
    p("t", "tracking", 2, 2)
    assert buf.getvalue() == "\rt: tracking [##..] 1/2\rt: tracking [####] 2/2\n"
