"""Tests of rovertrack.pipeline.state (what --resume keeps)."""

from __future__ import annotations

from pathlib import Path

from rovertrack.pipeline.state import (
    INPUTS_NAME,
    STATE_NAME,
    RunState,
    changed_inputs,
    clean_temporaries,
    input_fingerprints,
    inputs_digest,
    save_inputs,
)

KEY = {"traverse": "/t", "params": {"sizes": (6, 8)}, "version": "0"}


def test_state_round_trip_and_key_check(tmp_path: Path) -> None:
    s, note = RunState.load(tmp_path, KEY)
    assert note == "no earlier run" and s.tracking == {"done": False}
    s.tracking = {"done": True, "sha256": "ab", "rows": 3}
    s.overlays["overlays/1.png"] = "k1"
    s.save(tmp_path)
    back, note = RunState.load(tmp_path, KEY)  # tuples compare as the JSON lists they become
    assert note == "" and back.tracking == s.tracking and back.overlays == s.overlays
    other, note = RunState.load(tmp_path, {**KEY, "version": "1"})
    assert "other inputs or parameters" in note and other.overlays == {}
    (tmp_path / STATE_NAME).write_text("{not json")
    fresh, note = RunState.load(tmp_path, KEY)
    assert "unreadable" in note and fresh.tracking == {"done": False}


def test_unchanged_state_is_not_rewritten(tmp_path: Path) -> None:
    s = RunState(KEY)
    s.save(tmp_path)
    t0 = (tmp_path / STATE_NAME).stat().st_mtime_ns
    s.save(tmp_path)
    assert (tmp_path / STATE_NAME).stat().st_mtime_ns == t0


def test_clean_temporaries_touches_only_atomic_leftovers(tmp_path: Path) -> None:
    (tmp_path / "overlays").mkdir()
    leftovers = [tmp_path / ".frames.csv.abc123.tmp", tmp_path / "overlays" / ".x.png.q.tmp"]
    keep = [tmp_path / "frames.csv", tmp_path / "notes.tmp", tmp_path / "overlays" / "x.png"]
    for p in leftovers + keep:
        p.write_text("x")
    assert clean_temporaries(tmp_path) == 2
    assert all(p.exists() for p in keep) and not any(p.exists() for p in leftovers)
    assert clean_temporaries(tmp_path / "nothing") == 0


def test_input_fingerprints_see_edits_and_name_them(small_traverse: Path, tmp_path: Path) -> None:
    import os

    from rovertrack.datasets import open_traverse
    from tests.pipeline.conftest import copy_traverse

    tr = copy_traverse(small_traverse, tmp_path / "t")
    with open_traverse(tr) as t:
        a = input_fingerprints(t)
    files = a["files"]
    assert files["captures.csv"].startswith("sha256:") and "cameras/mast_left.cahvor" in files
    assert (
        files["images/mast_left/000003.png"][0]
        == (tr / "images/mast_left/000003.png").stat().st_size
    )
    assert changed_inputs(a, a) == []
    png = tr / "images/mast_left/000003.png"
    st = png.stat()
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched: size and mtime key
    (tr / "depth/mast_left/000001.tif").unlink()
    with open_traverse(tr) as t:
        b = input_fingerprints(t)
    # In the table's order.
    assert changed_inputs(a, b) == ["depth/mast_left/000001.tif", "images/mast_left/000003.png"]
    assert b["files"]["depth/mast_left/000001.tif"] is None
    assert inputs_digest(a) != inputs_digest(b)
    # The state names them when its key's digest no longer fits.
    key = {**KEY, "inputs": inputs_digest(a)}
    save_inputs(tmp_path, a)
    RunState(key).save(tmp_path)
    _, note = RunState.load(tmp_path, {**KEY, "inputs": inputs_digest(b)}, b)
    assert note == (
        "the traverse changed since the earlier run (depth/mast_left/000001.tif, "
        "images/mast_left/000003.png); starting over"
    )
    (tmp_path / INPUTS_NAME).unlink()  # no record of the earlier inputs: still says so
    _, note = RunState.load(tmp_path, {**KEY, "inputs": inputs_digest(b)}, b)
    assert note == (
        "the traverse changed since the earlier run (its inputs.json is missing or unreadable); "
        "starting over"
    )
