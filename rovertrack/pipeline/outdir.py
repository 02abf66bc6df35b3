"""Write beside and swap: a traverse's outputs are made in ``OUT/.NAME.partial`` and become
``OUT/NAME`` only when complete, so ``OUT/NAME`` always holds one whole run (or none).

* :func:`prepare` gives the folder to write into: ``OUT/.NAME.partial``, emptied for a fresh
  run; with ``resume`` an interrupted partial folder is continued, or else the complete
  ``OUT/NAME``'s files are hard-linked into it (every output is replaced through
  :func:`rovertrack.fileio.atomic_write_bytes`, never modified in place, so the complete folder
  is never touched; files are copied where links are refused).
* :func:`commit` swaps it in: ``OUT/NAME`` -> ``OUT/.NAME.old``, the partial folder ->
  ``OUT/NAME``, the old one removed. :func:`recover` finishes or undoes a swap that a crash
  interrupted (called by :func:`prepare`).

Folder operations raise :class:`~rovertrack.errors.OutputError` naming the folder and the
operating system's reason (file writes go through :mod:`rovertrack.fileio`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rovertrack.errors import OutputError
from rovertrack.fileio import ensure_dir, reason

__all__ = ["commit", "old_path", "partial_path", "prepare", "recover"]


def partial_path(final: Path) -> Path:
    """``OUT/.NAME.partial``: where the run of ``OUT/NAME`` is made.

    Examples
    --------
    >>> partial_path(Path("out/small")).as_posix()
    'out/.small.partial'
    """
    return final.with_name(f".{final.name}.partial")


def old_path(final: Path) -> Path:
    """``OUT/.NAME.old``: the previous complete run during a swap."""
    return final.with_name(f".{final.name}.old")


def _rename(src: Path, dst: Path) -> None:
    try:
        os.replace(src, dst)
    except OSError as err:
        msg = f"{dst}: cannot rename {src.name} to it ({reason(err)})"
        raise OutputError(msg) from err


def _remove_tree(path: Path) -> None:
    try:
        shutil.rmtree(path)
    except FileNotFoundError:
        pass
    except OSError as err:
        msg = f"{path}: cannot remove the folder ({reason(err)})"
        raise OutputError(msg) from err


def _link_tree(src: Path, dst: Path, skip: frozenset[str]) -> None:
    """Hard-link (else copy) every regular file of ``src`` into ``dst``, the same layout."""
    ensure_dir(dst)
    for p in sorted(src.rglob("*")):
        rel = p.relative_to(src)
        if rel.as_posix() in skip or (p.name.startswith(".") and p.name.endswith(".tmp")):
            continue
        q = dst / rel
        if p.is_dir():
            ensure_dir(q)
        elif p.is_file():
            try:
                os.link(p, q)
            except OSError:
                try:
                    shutil.copy2(p, q)
                except OSError as err:
                    msg = f"{q}: cannot copy {p} to it ({reason(err)})"
                    raise OutputError(msg) from err


def recover(final: Path) -> None:
    """Finish a swap a crash interrupted (both ``OUT/NAME`` and the old copy are there: the old
    one is removed) or undo it (only the old copy: it is ``OUT/NAME`` again)."""
    old = old_path(final)
    if not old.is_dir():
        return
    if final.exists():
        _remove_tree(old)
    else:
        _rename(old, final)


def prepare(final: Path, *, resume: bool, skip: frozenset[str] = frozenset()) -> Path:
    """The folder to make ``final``'s run in (see the module docstring).

    Parameters
    ----------
    final : Path
        ``OUT/NAME``.
    resume : bool
        Continue an interrupted (or failed) partial folder, else start from the complete
        run's files; False: an empty folder.
    skip : frozenset of str
        Paths relative to ``final`` not to take from the complete run (e.g. ``error.txt``).

    Raises
    ------
    OutputError
        ``OUT/NAME`` is not a folder, or a folder cannot be made, removed or renamed.
    """
    if final.exists() and not final.is_dir():
        msg = f"{final}: a file of that name is in the way (expected the traverse's folder)"
        raise OutputError(msg)
    recover(final)
    part = partial_path(final)
    if resume and part.is_dir():
        return part
    _remove_tree(part)
    if resume and final.is_dir():
        _link_tree(final, part, skip)
    else:
        ensure_dir(part)
    return part


def commit(part: Path, final: Path) -> None:
    """Make the complete run in ``part`` ``final``; the previous one, if any, is removed."""
    old = old_path(final)
    _remove_tree(old)
    if final.exists():
        _rename(final, old)
    _rename(part, final)
    _remove_tree(old)
