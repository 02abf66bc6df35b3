"""Tests of rovertrack.pipeline.state (what --resume keeps)."""

from __future__ import annotations

from pathlib import Path

from rovertrack.pipeline.state import STATE_NAME, RunState, clean_temporaries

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
