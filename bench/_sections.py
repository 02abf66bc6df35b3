"""Write one benchmark's tables into its section of ``docs/benchmarks.md``.

Each benchmark owns the block between ``<!-- bench:NAME begin -->`` and ``<!-- bench:NAME end -->``;
a missing block is appended under a heading that says how to re-run it.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["publish", "write_section"]


def write_section(path: Path, section: str, body: str, *, title: str, command: str) -> None:
    """Replace (or append) the block of ``section`` in ``path`` with ``body``, atomically."""
    from rovertrack.fileio import atomic_write_text

    begin, end = f"<!-- bench:{section} begin -->", f"<!-- bench:{section} end -->"
    block = f"{begin}\n{body.strip()}\n{end}"
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    if begin in text and end in text:
        pattern = re.escape(begin) + r".*?" + re.escape(end)
        text = re.sub(pattern, lambda _m: block, text, flags=re.S)
    else:
        text = f"{text.rstrip()}\n\n## {title}\n\n`{command}`\n\n{block}\n"
    atomic_write_text(path, text)


def publish(body: str, output: Path | None, section: str, *, title: str, command: str) -> None:
    """Print a benchmark's tables and, with an ``output`` file, write them into its section."""
    import sys

    print(body)
    if output is not None:
        write_section(output, section, body, title=title, command=command)
        print(f"\nupdated {output}", file=sys.stderr)
