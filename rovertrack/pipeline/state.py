"""What a traverse's run has finished: ``state.json``, the basis of ``rovertrack run --resume``.

The state records, atomically after every step:

* ``key``: what the outputs depend on (traverse path, method, tracker parameters, joint
  accuracy, rovertrack version). A resumed run whose key differs starts over.
* ``tracking``: ``done`` once the last result is in ``frames.csv``, with the file's SHA-256 and
  row count (a ``frames.csv`` that does not match is tracked again) and the seconds it took.
* ``overlays``: for each overlay PNG, the content key of the row it was drawn from
  (:func:`rovertrack.pipeline.frames.content_key`: everything but the timings). A PNG is kept
  when it exists and its row's key is unchanged.
* ``metrics``: the SHA-256 of the ``frames.csv`` ``metrics.json`` was computed from.

Granularity: tracking restarts from the first image when it was interrupted (it is cheap, a few
seconds a traverse, and deterministic, so it gives the same rows); overlays and metrics are
per file. Leftover temporary files of an interrupted atomic write (``.NAME.*.tmp``) are
removed by :func:`clean_temporaries`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rovertrack.fileio import atomic_write_text

__all__ = ["STATE_NAME", "RunState", "clean_temporaries", "sha256_text"]

STATE_NAME = "state.json"


def sha256_text(text: str) -> str:
    """SHA-256 of UTF-8 text, hex."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass
class RunState:
    """The finished work of one traverse's run (see the module docstring)."""

    key: dict[str, Any]
    tracking: dict[str, Any] = field(default_factory=lambda: {"done": False})
    overlays: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, folder: Path, key: dict[str, Any]) -> tuple[RunState, str]:
        """The state saved in ``folder`` when its key is ``key``, else a fresh one.

        Returns
        -------
        (RunState, str)
            The state and a note: ``""`` when resumed, else why it starts over.
        """
        path = folder / STATE_NAME
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return cls(key), "no earlier run"
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            return cls(key), f"{path}: unreadable ({err}); starting over"
        if not isinstance(doc, dict) or doc.get("key") != _plain(key):
            return cls(key), f"{path}: made with other inputs or parameters; starting over"
        return (
            cls(
                key,
                dict(doc.get("tracking") or {"done": False}),
                {str(k): str(v) for k, v in (doc.get("overlays") or {}).items()},
                dict(doc.get("metrics") or {}),
            ),
            "",
        )

    def save(self, folder: Path) -> None:
        """Write ``state.json`` atomically (not at all when it would not change)."""
        doc = {
            "key": _plain(self.key),
            "tracking": self.tracking,
            "overlays": dict(sorted(self.overlays.items())),
            "metrics": self.metrics,
        }
        text = json.dumps(doc, indent=1) + "\n"
        path = folder / STATE_NAME
        try:
            if path.read_text(encoding="utf-8") == text:
                return
        except (OSError, UnicodeDecodeError):
            pass
        atomic_write_text(path, text)


def _plain(x: Any) -> Any:
    """``x`` as JSON gives it back (tuples as lists)."""
    return json.loads(json.dumps(x))


def clean_temporaries(folder: Path) -> int:
    """Remove the temporary files interrupted atomic writes left in ``folder`` and below.

    Returns the number removed. Only names of the form ``.NAME.XXXX.tmp`` (those
    :func:`rovertrack.fileio.atomic_write_bytes` makes) are touched.
    """
    n = 0
    if not folder.is_dir():
        return 0
    for p in folder.rglob(".*.tmp"):
        if p.is_file():
            p.unlink()
            n += 1
    return n
