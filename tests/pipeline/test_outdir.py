"""Tests of rovertrack.pipeline.outdir: write beside and swap, and a swap a crash interrupted."""

from __future__ import annotations

from pathlib import Path

import pytest

from rovertrack.errors import OutputError
from rovertrack.fileio import atomic_write_text
from rovertrack.pipeline.outdir import commit, old_path, partial_path, prepare, recover


def _tree(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): p.read_text() for p in folder.rglob("*") if p.is_file()
    }


def test_a_run_is_made_beside_and_swapped_in(tmp_path: Path) -> None:
    final = tmp_path / "t"
    part = prepare(final, resume=False)
    assert part == tmp_path / ".t.partial" and part.is_dir() and not final.exists()
    atomic_write_text(part / "a.txt", "one")
    commit(part, final)
    assert _tree(final) == {"a.txt": "one"} and not part.exists()
    # A rerun starts empty beside the complete run, which stays until the new one is complete.
    part = prepare(final, resume=False)
    assert _tree(part) == {} and _tree(final) == {"a.txt": "one"}
    atomic_write_text(part / "b.txt", "two")
    commit(part, final)
    assert _tree(final) == {"b.txt": "two"} and not old_path(final).exists()


def test_resume_links_the_complete_run_without_touching_it(tmp_path: Path) -> None:
    final = tmp_path / "t"
    (final / "sub").mkdir(parents=True)
    (final / "sub" / "x.txt").write_text("x")
    (final / "error.txt").write_text("an old failure")
    part = prepare(final, resume=True, skip=frozenset({"error.txt"}))
    assert _tree(part) == {"sub/x.txt": "x"}
    atomic_write_text(part / "sub" / "x.txt", "new")  # replaced, not written in place
    assert (final / "sub" / "x.txt").read_text() == "x"
    # An interrupted partial folder is continued as it is.
    assert prepare(final, resume=True) == part and _tree(part) == {"sub/x.txt": "new"}
    assert _tree(prepare(final, resume=False)) == {}


def test_recover_finishes_or_undoes_an_interrupted_swap(tmp_path: Path) -> None:
    final, old = tmp_path / "t", old_path(tmp_path / "t")
    old.mkdir()
    (old / "a.txt").write_text("previous")
    recover(final)  # crashed after moving the complete run aside: it comes back
    assert _tree(final) == {"a.txt": "previous"} and not old.exists()
    old.mkdir()
    recover(final)  # crashed after the new one was in: the old copy goes
    assert not old.exists() and _tree(final) == {"a.txt": "previous"}
    recover(tmp_path / "nothing")
    assert partial_path(final).name == ".t.partial"


def test_a_file_in_the_way_is_an_output_error(tmp_path: Path) -> None:
    (tmp_path / "t").write_text("not a folder")
    with pytest.raises(OutputError, match=r"t: a file of that name is in the way"):
        prepare(tmp_path / "t", resume=False)
