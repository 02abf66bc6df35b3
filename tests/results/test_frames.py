"""Tests of rovertrack.results.frames (the frames.csv rows, their round trip and errors)."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rovertrack.errors import DatasetError
from rovertrack.results.frames import (
    FRAME_COLUMNS,
    as_written,
    content_key,
    format_rows,
    frame_row,
    read_frames,
    row_to_result,
)
from rovertrack.tracking.result import TrackResult

REQUIRED = [
    "frame", "time_ns", "stop", "stage", "camera", "u_pred", "v_pred", "u", "v", "status",
    "reason", "score", "u_true", "v_true", "err_px",
]  # fmt: skip


def _result(rng: np.random.Generator, frame: int) -> TrackResult:
    px = rng.uniform(0, 255, 2)
    return TrackResult.create(
        frame=frame,
        camera="mast_left",
        method="rovertrack",
        status="tracked",
        reason="reanchored, twice",  # a comma: CSV quoting
        pixel=px,
        warp=np.hstack([np.eye(2) * 1.1, px[:, None]]),
        predicted_pixel=px + rng.normal(0, 3, 2),
        search_half_size=(24.0, 30.0),
        ncc_pixel=px + 0.5,
        ncc_score=0.9,
        lk_zncc=0.95,
        template_half_px=8.0,
        point_world=rng.normal(size=3),
        check_3d_m=0.01,
        timings_ms={"total": float(rng.uniform(1, 9)), "lk": 1.0},
    )


def _cap(truth: list[float] | None, vis: str | None) -> SimpleNamespace:
    return SimpleNamespace(
        time_ns=123_000_000_000,
        stop=2,
        stage="approach",
        target_pixel_true=None if truth is None else np.array(truth),
        target_visibility=vis,
    )


def test_columns_hold_the_required_ones_first() -> None:
    assert list(FRAME_COLUMNS[: len(REQUIRED)]) == REQUIRED
    assert len(set(FRAME_COLUMNS)) == len(FRAME_COLUMNS)
    assert {"warp_00", "warp_12", "search_half_u", "ncc_u", "template_half_px"} <= set(
        FRAME_COLUMNS
    )


def test_row_error_and_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    for k in range(20):
        res = _result(rng, k)
        truth = res.pixel + rng.normal(0, 1, 2)
        row = frame_row(res, _cap(truth.tolist(), "visible"))
        assert row["err_px"] == pytest.approx(float(np.linalg.norm(res.pixel - truth)), abs=1e-9)
        assert row["score"] == 0.95 and row["u_pred"] == res.predicted_pixel[0]
        rows.append(row)
        assert _same(as_written(row), row)  # floats through repr read back exactly
        back = row_to_result(row)
        np.testing.assert_array_equal(back.warp, res.warp)
        assert back.reason == res.reason and back.timings_ms == res.timings_ms
    (tmp_path / "frames.csv").write_text(format_rows(rows))
    back_rows = read_frames(tmp_path)
    assert len(back_rows) == len(rows) and all(map(_same, back_rows, rows))


def _same(a: dict[str, object], b: dict[str, object]) -> bool:
    """Row equality with NaN equal to NaN (float("nan") objects are never ==)."""

    def eq(x: object, y: object) -> bool:
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            return True
        return x == y

    return a.keys() == b.keys() and all(eq(a[k], b[k]) for k in a)


def test_unknown_truth_gives_empty_cells() -> None:
    res = _result(np.random.default_rng(1), 3)
    for cap in (_cap(None, None), _cap([10.0, 10.0], "occluded")):
        row = frame_row(res, cap)
        assert math.isnan(row["err_px"])
        text = format_rows([row]).splitlines()[1].split(",")
        assert text[FRAME_COLUMNS.index("err_px") + 1] == ""  # +1: the quoted comma in reason


def test_content_key_ignores_timings_only() -> None:
    row = frame_row(_result(np.random.default_rng(2), 1), _cap([1.0, 2.0], "visible"))
    assert content_key({**row, "time_total_ms": 99.0}) == content_key(row)
    assert content_key({**row, "u": row["u"] + 0.01}) != content_key(row)


def test_bad_files_name_file_line_and_column(tmp_path: Path) -> None:
    row = frame_row(_result(np.random.default_rng(3), 1), _cap([1.0, 2.0], "visible"))
    p = tmp_path / "frames.csv"
    p.write_text(format_rows([row, row]).replace(repr(row["u"]), "abc", 1))
    with pytest.raises(DatasetError, match=r"frames.csv: line 2: column u: expected a number"):
        read_frames(p)
    p.write_text("")
    with pytest.raises(DatasetError, match="empty file"):
        read_frames(p)
    p.write_text("frame,u\n1,2\n")
    with pytest.raises(DatasetError, match="line 2: missing column"):
        read_frames(p)
    with pytest.raises(DatasetError, match="cannot read"):
        read_frames(tmp_path / "nothing.csv")
