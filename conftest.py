"""pytest's root configuration (both test paths: ``tests`` and the doctests of ``rovertrack``).

``linecache.checkcache`` (Python 3.11) lists the cache's keys and then reads each: an entry that
goes away in between raises ``KeyError``. SQLAlchemy (optuna's storage, used by the tuning
tests) puts the source of the functions it generates in ``linecache`` and takes it out again in
a weakref finalizer when they are garbage collected, which can happen in the middle of that
loop. doctest calls ``checkcache`` for every example (its debugger's reset), so a collection
there failed a doctest that has nothing to do with SQLAlchemy (seen once in CI:
``KeyError: '<sqlalchemy generated __init__ for class v1_3_0_a_py.TrialModel>'``). The loop
is simply run again: a vanished entry is one ``checkcache`` had nothing to do for.
"""

from __future__ import annotations

import linecache
from typing import Any

_checkcache = linecache.checkcache
_ATTEMPTS = 5


def _checkcache_tolerant(filename: str | None = None) -> Any:
    for attempt in range(_ATTEMPTS):
        try:
            return _checkcache(filename)
        except KeyError:
            if attempt + 1 == _ATTEMPTS:
                raise
    return None


_checkcache_tolerant.__wrapped__ = _checkcache  # type: ignore[attr-defined]
linecache.checkcache = _checkcache_tolerant
