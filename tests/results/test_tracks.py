"""Tests of rovertrack.results.tracks (``results.csv`` with params.json and provenance.json)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rovertrack.errors import DatasetError
from rovertrack.results.tracks import read_results, write_results
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult

PARAMS = TrackerParams(lk_levels=1, ncc_level=0)


def _results() -> list[TrackResult]:
    """A designation, tracked answers with a comma in the reason, a fallback and a lost one."""
    rng = np.random.default_rng(5)
    out = [
        TrackResult.create(
            frame=0, camera="mast_left", method="rovertrack", status="tracked",
            reason="designated", pixel=(100.25, 80.5),
            warp=np.hstack([np.eye(2), [[100.25], [80.5]]]), check_3d_m=0.0,
        )
    ]  # fmt: skip
    for frame in (1, 2):
        px = rng.uniform(0, 255, 2)
        out.append(
            TrackResult.create(
                frame=frame, camera="mast_left", method="rovertrack", status="tracked",
                reason="reanchored, twice", pixel=px,
                warp=np.hstack([np.eye(2) * 1.1, px[:, None]]), predicted_pixel=px + 0.3,
                search_half_size=(24.0, 30.0), ncc_pixel=px + 0.5, ncc_score=0.9,
                lk_zncc=0.95, template_half_px=8.0, point_world=rng.normal(size=3),
                check_3d_m=0.01, timings_ms={"total": float(rng.uniform(1, 9)), "lk": 1.0},
            )
        )  # fmt: skip
    out.append(
        TrackResult.create(
            frame=3, camera="hazcam_front_left", method="rovertrack", status="fallback",
            reason="handoff_image+ncc_below_threshold", pixel=(10.0, 20.0),
        )
    )  # fmt: skip
    out.append(
        TrackResult.create(
            frame=4, camera="mast_left", method="rovertrack", status="lost", reason="not_visible"
        )
    )
    return out


def test_results_are_written_and_read_back(tmp_path: Path) -> None:
    results = _results()
    path = write_results(results, tmp_path / "out", params=PARAMS,
                         provenance={"traverse": "clear"})  # fmt: skip
    assert path == tmp_path / "out" / "results.csv"
    back = read_results(tmp_path / "out")
    assert len(back) == len(results)
    for a, b in zip(results, back, strict=True):
        ra, rb = a.to_row(), b.to_row()
        for k, v in ra.items():
            assert rb[k] == v or (isinstance(v, float) and math.isnan(v) and math.isnan(rb[k]))
    assert back[1].reason == "reanchored, twice" and np.all(np.isnan(back[4].pixel))
    params = json.loads((tmp_path / "out" / "params.json").read_text())
    assert TrackerParams.from_mapping(params) == PARAMS
    prov = json.loads((tmp_path / "out" / "provenance.json").read_text())
    assert prov["traverse"] == "clear" and prov["methods"] == ["rovertrack"] and prov["version"]


def test_bad_results_file_names_the_line(tmp_path: Path) -> None:
    path = write_results(_results()[:3], tmp_path)
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace(",tracked,", ",great,", 1)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"results\.csv: line 3: status"):
        read_results(path)
    with pytest.raises(DatasetError, match="cannot read"):
        read_results(tmp_path / "missing.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(DatasetError, match=r"empty\.csv: empty file, expected a header"):
        read_results(tmp_path / "empty.csv")
