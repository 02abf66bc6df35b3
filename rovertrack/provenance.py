"""Provenance of a run's outputs: package version, git revision, command line, Python."""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from rovertrack import __version__

__all__ = ["git_revision", "provenance"]


@functools.cache
def git_revision() -> str | None:
    """The git revision of the checkout rovertrack runs from (None outside a checkout)."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    rev = out.stdout.strip()
    return rev if out.returncode == 0 and rev else None


def provenance(command: list[str] | None = None, **extra: Any) -> dict[str, Any]:
    """What made an output: ``version``, ``git_revision``, ``command``, ``python`` + ``extra``.

    Examples
    --------
    >>> p = provenance(["rovertrack", "run"], traverse="t")
    >>> p["command"], p["traverse"], sorted(p)[:3]
    (['rovertrack', 'run'], 't', ['command', 'git_revision', 'python'])
    """
    return {
        "version": __version__,
        "git_revision": git_revision(),
        "command": list(sys.argv if command is None else command),
        "python": platform.python_version(),
        **extra,
    }
