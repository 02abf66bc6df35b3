"""TrackResult: invariants and the flat CSV row (rovertrack/tracking/result.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rovertrack.errors import ShapeError
from rovertrack.tracking.result import RESULT_COLUMNS, TIMING_STAGES, TrackResult


def random_result(rng: np.random.Generator, status: str = "tracked") -> TrackResult:
    lost = status == "lost"
    return TrackResult.create(
        frame=int(rng.integers(0, 1000)),
        camera="mast_left",
        method="rovertrack",
        status=status,  # type: ignore[arg-type]
        reason="reacquired+reanchored" if not lost else "ncc_below_threshold",
        pixel=None if lost else rng.uniform(0, 1024, 2),
        warp=None if lost else rng.normal(size=(2, 3)),
        predicted_pixel=rng.uniform(0, 1024, 2),
        search_half_size=(float(rng.uniform(8, 400)), float(rng.uniform(8, 400))),
        ncc_score=float(rng.uniform(-1, 1)),
        lk_zncc=math.nan if lost else float(rng.uniform(-1, 1)),
        point_world=None if lost else rng.normal(size=3),
        check_3d_m=math.nan if lost else float(rng.uniform(0, 1)),
        timings_ms={s: float(rng.uniform(0, 10)) for s in TIMING_STAGES[: rng.integers(1, 6)]},
    )


def same(a: TrackResult, b: TrackResult) -> bool:
    ra, rb = a.to_row(), b.to_row()
    return all(
        (ra[c] == rb[c]) or (isinstance(ra[c], float) and math.isnan(ra[c]) and math.isnan(rb[c]))
        for c in RESULT_COLUMNS
    )


def test_row_round_trip_is_exact_in_a_seeded_loop() -> None:
    rng = np.random.default_rng(0)
    for i in range(50):
        r = random_result(rng, ("tracked", "fallback", "lost")[i % 3])
        row = r.to_row()
        assert list(row) == list(RESULT_COLUMNS)
        # As CSV cells: repr floats, empty for NaN.
        cells = {
            k: ("" if isinstance(v, float) and math.isnan(v) else repr(v) if isinstance(v, float)
                else str(v))
            for k, v in row.items()
        }  # fmt: skip
        back = TrackResult.from_row(cells)
        assert same(back, r)
        assert dict(back.timings_ms) == dict(r.timings_ms)
        assert same(TrackResult.from_row(row), r)


def test_create_fills_what_is_not_given() -> None:
    r = TrackResult.create(frame=2, camera="c", method="m", status="lost", reason="not_visible")
    assert not r.ok and r.reasons == ("not_visible",)
    assert np.all(np.isnan(r.pixel)) and r.warp.shape == (2, 3) and np.all(np.isnan(r.warp))
    assert r.point_world.shape == (3,) and math.isnan(r.check_3d_m)
    assert dict(r.timings_ms) == {}
    t = TrackResult.create(frame=2, camera="c", method="m", status="tracked", pixel=[1.0, 2.0])
    assert t.ok and t.reasons == () and t.pixel.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="read-only"):
        t.pixel[0] = 5.0
    with pytest.raises(TypeError):
        t.timings_ms["total"] = 1.0  # type: ignore[index]


def test_invariants() -> None:
    with pytest.raises(
        ValueError, match="status: expected one of tracked, fallback, lost, missing_image"
    ):
        TrackResult.create(frame=0, camera="c", method="m", status="ok")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="a 'lost' result has no pixel"):
        TrackResult.create(frame=0, camera="c", method="m", status="lost", pixel=[1.0, 2.0])
    with pytest.raises(ValueError, match="needs a finite pixel"):
        TrackResult.create(frame=0, camera="c", method="m", status="fallback")
    with pytest.raises(ShapeError, match=r"warp: expected shape \(2, 3\)"):
        TrackResult.create(
            frame=0, camera="c", method="m", status="tracked", pixel=[1, 2], warp=np.eye(2)
        )


def test_from_row_names_the_row_and_column() -> None:
    row = TrackResult.create(
        frame=1, camera="c", method="m", status="tracked", pixel=[1, 2]
    ).to_row()
    bad = {**row, "ncc_score": "high"}
    with pytest.raises(ShapeError, match="line 7: column ncc_score: expected a number, got 'high'"):
        TrackResult.from_row(bad, "line 7")
    with pytest.raises(ShapeError, match="line 7: missing column"):
        TrackResult.from_row({k: v for k, v in row.items() if k != "lk_zncc"}, "line 7")
    with pytest.raises(ShapeError, match="column frame: expected an integer"):
        TrackResult.from_row({**row, "frame": "1.5"}, "line 7")
    with pytest.raises(ValueError, match="line 7: status"):
        TrackResult.from_row({**row, "status": "great"}, "line 7")


def test_unknown_timing_stages_are_not_written() -> None:
    r = TrackResult.create(
        frame=0, camera="c", method="m", status="tracked", pixel=[0, 0],
        timings_ms={"total": 2.0, "other": 1.0},
    )  # fmt: skip
    row = r.to_row()
    assert row["time_total_ms"] == 2.0 and "time_other_ms" not in row
    assert math.isnan(row["time_lk_ms"])
