"""What a traverse's run has finished: ``state.json``, the basis of ``rovertrack run --resume``.

The state records, atomically after every step:

* ``key``: what the outputs depend on (traverse path, method, tracker parameters, joint
  accuracy, rovertrack version, and ``inputs``: the SHA-256 of the traverse's content,
  :func:`input_fingerprints`, kept in ``inputs.json``). A resumed run whose key differs starts
  over, naming the files that changed.
* ``tracking``: ``done`` once the last result is in ``frames.csv``, with the file's SHA-256 and
  row count (a ``frames.csv`` that does not match is tracked again) and the seconds it took.
* ``overlays``: for each overlay PNG, the content key of the row it was drawn from
  (:func:`rovertrack.results.frames.content_key`: everything but the timings) and the PNG's
  SHA-256. A PNG is kept when its row's key and its bytes are unchanged.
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

from rovertrack.fileio import atomic_write_text, open_input

__all__ = [
    "INPUTS_NAME",
    "STATE_NAME",
    "RunState",
    "changed_inputs",
    "clean_temporaries",
    "input_fingerprints",
    "inputs_digest",
    "save_inputs",
    "sha256_file",
    "sha256_text",
]

STATE_NAME = "state.json"
INPUTS_NAME = "inputs.json"
_NAMED = 5  # changed files named in a note, at most


def sha256_text(text: str) -> str:
    """SHA-256 of UTF-8 text, hex."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def sha256_file(path: Path) -> str | None:
    """SHA-256 of a regular file's bytes, hex; None when it cannot be read."""
    try:
        h = hashlib.sha256()
        with open_input(path) as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def input_fingerprints(tr: Any) -> dict[str, Any]:
    """What a run's outputs depend on in a traverse folder, file by file.

    ``traverse.yaml``, the captures table and the rover's camera-model files by SHA-256 (small,
    or read whole anyway); every image, range map and per-capture model the table names by
    ``[size, mtime_ns]`` (null when missing), so that a replaced image is seen without reading
    it. Keys are paths relative to the traverse folder.
    """
    root = Path(tr.path)
    files: dict[str, Any] = {}
    cameras = (tr.manifest.get("rover") or {}).get("cameras") or {}
    hashed = ["traverse.yaml", str(tr.manifest.get("captures", "captures.csv"))]
    hashed += [str(e["model"]) for e in cameras.values() if isinstance(e, dict) and "model" in e]
    for rel in hashed:
        digest = sha256_file(root / rel)
        files[rel] = None if digest is None else f"sha256:{digest}"
    for c in tr.captures:
        for rel in (c.image, c.depth, c.model):
            if rel and rel not in files:
                try:
                    st = (root / rel).stat()
                except OSError:
                    files[rel] = None
                else:
                    files[rel] = [st.st_size, st.st_mtime_ns]
    return {"files": files}


def inputs_digest(inputs: dict[str, Any]) -> str:
    """The SHA-256 of :func:`input_fingerprints` (the state key's ``inputs``)."""
    return sha256_text(json.dumps(inputs, sort_keys=True))


def save_inputs(folder: Path, inputs: dict[str, Any]) -> None:
    """Write ``inputs.json`` atomically (not at all when it would not change)."""
    text = json.dumps(inputs, indent=0, sort_keys=True) + "\n"
    path = folder / INPUTS_NAME
    try:
        if path.read_text(encoding="utf-8") == text:
            return
    except (OSError, UnicodeDecodeError):
        pass
    atomic_write_text(path, text)


def changed_inputs(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The files whose fingerprints differ between two :func:`input_fingerprints`, in the order
    of ``new`` (files only in ``old`` last)."""
    a, b = dict(old.get("files") or {}), dict(new.get("files") or {})
    out = [k for k, v in b.items() if _plain(a.get(k, "absent")) != _plain(v)]
    return out + [k for k in a if k not in b]


def _describe_change(folder: Path, doc: dict[str, Any], key: dict[str, Any],
                     inputs: dict[str, Any] | None) -> str:  # fmt: skip
    """Why a saved state does not fit ``key``: the inputs that changed, or the rest."""
    saved = doc.get("key")
    old_key: dict[str, Any] = saved if isinstance(saved, dict) else {}
    rest = {k: v for k, v in _plain(key).items() if k != "inputs"}
    if inputs is None or {k: v for k, v in old_key.items() if k != "inputs"} != rest:
        return f"{folder / STATE_NAME}: made with other inputs or parameters; starting over"
    try:
        old = json.loads((folder / INPUTS_NAME).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        old = {}
    if not isinstance(old, dict) or not old.get("files"):
        why = f"its {INPUTS_NAME} is missing or unreadable"
        return f"the traverse changed since the earlier run ({why}); starting over"
    names = changed_inputs(old, inputs) or [f"{INPUTS_NAME} itself"]
    shown = ", ".join(names[:_NAMED]) + (
        f" and {len(names) - _NAMED} more" if len(names) > _NAMED else ""
    )
    return f"the traverse changed since the earlier run ({shown}); starting over"


@dataclass
class RunState:
    """The finished work of one traverse's run (see the module docstring)."""

    key: dict[str, Any]
    tracking: dict[str, Any] = field(default_factory=lambda: {"done": False})
    overlays: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(
        cls, folder: Path, key: dict[str, Any], inputs: dict[str, Any] | None = None
    ) -> tuple[RunState, str]:
        """The state saved in ``folder`` when its key is ``key``, else a fresh one.

        ``inputs`` (:func:`input_fingerprints`, whose digest is ``key["inputs"]``) lets the note
        name the files that changed since the earlier run (its ``inputs.json``).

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
        if not isinstance(doc, dict):
            return cls(key), f"{path}: unreadable (not a mapping); starting over"
        if doc.get("key") != _plain(key):
            return cls(key), _describe_change(folder, doc, key, inputs)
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
