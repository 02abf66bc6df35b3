"""The progress display of every long command: one bar on stderr with count, rate and ETA.

:class:`Progress` is what ``run`` (also with ``--jobs`` and ``--scheduler``), ``simulate``,
``tune`` and the benchmarks report through. It has three modes, chosen by :func:`progress_mode`
from the command's ``--quiet`` / ``--progress`` flags and whether stderr is a terminal:

* ``"bar"``: a tqdm bar (``run: 3/20 |###   | 00:41 elapsed, ETA 02:13, 0.07 traverse/s``),
  rewritten in place, with a short note after it (the item that finished last); lines that must
  stay (a warning, a resume note) are written above it;
* ``"log"`` (stderr is not a terminal): no bar; one line per finished item
  (``[3/20] seed03: ok``) and the same kept lines, so a log file stays short and readable;
* ``"off"`` (``--quiet``): nothing at all.

Nothing is ever written to stdout, which holds the commands' results. tqdm is imported only
when a bar is drawn.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from types import TracebackType
from typing import Any, Literal, TextIO, TypeVar

__all__ = ["BAR_FORMAT", "Mode", "Progress", "iterate", "progress_mode"]

T = TypeVar("T")

Mode = Literal["bar", "log", "off"]

#: What the bar shows: what it counts, the count, the bar, elapsed time, ETA, rate, the note.
BAR_FORMAT = (
    "{desc}: {n_fmt}/{total_fmt} |{bar}| {elapsed} elapsed, ETA {remaining}, {rate_fmt}{postfix}"
)
#: The same without a total (no bar, no ETA).
COUNT_FORMAT = "{desc}: {n_fmt} {unit} | {elapsed} elapsed, {rate_fmt}{postfix}"
_NOTE_CHARS = 48  # the note after the bar is cut to this many characters
_LOG_WIDTH = 100  # the bar's width when stderr is not a terminal (--progress into a file)


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_mode(*, quiet: bool = False, force: bool = False, stream: Any = None) -> Mode:
    """The mode a command's progress runs in.

    Parameters
    ----------
    quiet : bool
        ``--quiet``: ``"off"`` (it wins over everything).
    force : bool
        ``--progress``: a bar even when ``stream`` is not a terminal.
    stream : text stream, optional
        Where the progress goes (default ``sys.stderr``).

    Returns
    -------
    {"bar", "log", "off"}
        ``"bar"`` on a terminal or when forced, ``"log"`` elsewhere, ``"off"`` when quiet.

    Examples
    --------
    >>> import io
    >>> progress_mode(stream=io.StringIO()), progress_mode(force=True, stream=io.StringIO())
    ('log', 'bar')
    """
    if quiet:
        return "off"
    if force or _isatty(sys.stderr if stream is None else stream):
        return "bar"
    return "log"


class Progress:
    """Progress over ``total`` items of one kind, in one of the :data:`Mode` modes.

    Parameters
    ----------
    total : int or None
        Items to do (None: unknown, the bar shows a count and a rate only); see :meth:`grow`.
    desc : str
        What runs, the bar's label (``"run"``, ``"simulate"``).
    unit : str
        What is counted, singular (``"traverse"``, ``"stop"``, ``"trial"``).
    mode : {"bar", "log", "off"}
        See :func:`progress_mode`.
    stream : text stream, optional
        Default ``sys.stderr`` (read when the object is made, so tests can redirect it).

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> with Progress(2, "run", "traverse", mode="log", stream=buf) as p:
    ...     p.step("a: ok"); p.message("a note"); p.step("b: ok")
    >>> print(buf.getvalue(), end="")
    [1/2] a: ok
    a note
    [2/2] b: ok
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str,
        *,
        mode: Mode,
        stream: TextIO | None = None,
    ) -> None:
        self.total, self.desc, self.unit, self.mode = total, desc, unit, mode
        self.stream: TextIO = sys.stderr if stream is None else stream
        self.done = 0
        self._bar: Any = None
        self._closed = False

    def start(self) -> None:
        """Draw the bar now (else it appears with the first :meth:`step` or :meth:`note`)."""
        if self.mode == "bar" and self._bar is None and not self._closed:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                desc=self.desc,
                unit=self.unit,
                initial=self.done,
                file=self.stream,
                bar_format=BAR_FORMAT if self.total is not None else COUNT_FORMAT,
                ncols=None if _isatty(self.stream) else _LOG_WIDTH,
                dynamic_ncols=_isatty(self.stream),
                leave=True,
                mininterval=0.2,
                smoothing=0.1,  # the rate is mostly the average: items take a similar time
            )
            self._bar.refresh()  # shown at once, before the first item ends

    def step(self, line: str = "", n: int = 1) -> None:
        """``n`` items finished; ``line`` says which (the bar's note; a log line)."""
        self.start()
        self.done += n
        if self.total is not None and self.done > self.total:
            self.grow(self.done)
        if self._bar is not None:
            if line:
                self._bar.set_postfix_str(_cut(line), refresh=False)
            self._bar.update(n)
        elif self.mode == "log" and line:
            of = f"/{self.total}" if self.total is not None else ""
            self._write(f"[{self.done}{of}] {line}")

    def note(self, line: str) -> None:
        """Show ``line`` after the bar (what is running now); nothing in the other modes."""
        self.start()
        if self._bar is not None:
            self._bar.set_postfix_str(_cut(line))

    def grow(self, total: int) -> None:
        """A new total (an estimate turned out short, or more work was found)."""
        self.total = total
        if self._bar is not None:
            self._bar.total = total
            self._bar.refresh()

    def message(self, line: str) -> None:
        """A line that stays (above the bar); nothing when ``"off"``."""
        if self._bar is not None:
            self._bar.write(line, file=self.stream)
        elif self.mode != "off":  # a log, or a bar already closed
            self._write(line)

    def close(self) -> None:
        """Leave the bar's last state on its line (idempotent)."""
        self._closed = True
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def _write(self, line: str) -> None:
        self.stream.write(line + "\n")
        self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _cut(line: str) -> str:
    return line if len(line) <= _NOTE_CHARS else line[: _NOTE_CHARS - 3] + "..."


def iterate(
    items: Iterable[T],
    desc: str,
    unit: str,
    *,
    total: int | None = None,
    mode: Mode | None = None,
) -> Iterator[T]:
    """``items``, one by one, stepping a :class:`Progress` as each is taken (a loop's bar).

    For loops over finished work (``pool.map`` results, benchmark cases): the bar counts the
    items the loop has taken. ``total`` defaults to ``len(items)`` where it has one; ``mode``
    to :func:`progress_mode` (a bar on a terminal, nothing in a log: no item names to write).

    Examples
    --------
    >>> list(iterate(range(3), "demo", "item", mode="off"))
    [0, 1, 2]
    """
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with Progress(total, desc, unit, mode=progress_mode() if mode is None else mode) as p:
        p.start()
        for x in items:
            yield x
            p.step()
