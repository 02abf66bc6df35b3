"""The benchmarks' test protocol: test families are deterministic, never tuning traverses, and
two offsets never share a seed; the test-family bench's figures and picture bins."""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"


@pytest.fixture(scope="module")
def bench() -> Any:
    """bench/ on the import path (its modules import each other by bare name)."""
    sys.path.insert(0, str(BENCH))
    try:
        yield {
            n: importlib.import_module(n)
            for n in ("_traverses", "bench_test_family", "plot_test_family")
        }
    finally:
        sys.path.remove(str(BENCH))


def _tuning_seeds(tv: Any) -> set[int]:
    seeds = set()
    for name in tv.TUNING:
        seeds.add(tv.config(name).seed)
    return seeds


def test_family_is_deterministic(bench: Any) -> None:
    tv = bench["_traverses"]
    assert tv.test_family(1, 20) == tv.test_family(1, 20)
    assert tv.test_family(1, 3) == ["t1-00", "t1-01", "t1-02"]
    a, b = tv.config("t1-07"), tv.config("t1-07")
    assert a == b
    assert a.seed == tv.test_seed(1, 7) == 101007
    # The field preset's draws for that seed, every camera at 1024 px.
    from rovertrack.sim.config import load_config

    want = load_config(tv.TEST_PRESET, seed=101007)
    assert a.render == want.render and a.scenario == want.scenario
    assert a.rover.mast_width_px == a.rover.haz_height_px == 1024


def test_family_seeds_are_disjoint_from_tuning_and_between_offsets(bench: Any) -> None:
    tv = bench["_traverses"]
    tuning = _tuning_seeds(tv)
    assert 0 in tuning and 25 in tuning  # the demo's seed and the last of MORE
    families = [{tv.test_seed(k, i) for i in range(1000)} for k in range(4)]
    for k, fam in enumerate(families):
        assert len(fam) == 1000
        assert not fam & tuning
        for other in families[k + 1 :]:
            assert not fam & other
    names = {n for k in range(3) for n in tv.test_family(k, 20)}
    assert not names & set(tv.TUNING)


def test_family_size_is_in_the_name_and_the_config(bench: Any) -> None:
    tv = bench["_traverses"]
    (name,) = tv.test_family(0, 1, size=512)
    assert name == "t0-00-512px"
    cfg = tv.config(name)
    assert cfg.seed == tv.test_seed(0, 0) and cfg.name == name
    assert (cfg.rover.mast_width_px, cfg.rover.haz_width_px) == (512, 512)
    # Same scene as the 1024 px traverse of that seed.
    assert cfg.render == tv.config("t0-00").render


def test_tuning_traverses_keep_their_configuration(bench: Any) -> None:
    tv = bench["_traverses"]
    assert set(tv.TUNING) == {*tv.SEEDS, *tv.ROBUSTNESS, *tv.LATER, *tv.MORE}
    assert tv.config("seed12").seed == 12 and tv.config("sun02").seed == 2
    assert tv.config("seed03", noise_draw=2).name == "seed03-noise2"


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda tv: tv.test_family(-1), "offset"),
        (lambda tv: tv.test_family(1, 0), "size"),
        (lambda tv: tv.test_family(1, 1001), "size"),
        (lambda tv: tv.test_family(1, 3, size=10), "image size"),
        (lambda tv: tv.test_seed(1, 1000), "index"),
        (lambda tv: tv.config("seed99"), "unknown bench traverse 'seed99'"),
    ],
)
def test_bad_family_arguments_are_named(bench: Any, call: Any, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        call(bench["_traverses"])


def test_every_drawn_family_is_recorded_in_the_docs(bench: Any) -> None:
    tv = bench["_traverses"]
    text = (ROOT / "docs" / "test-families.md").read_text(encoding="utf-8")
    for k in tv.TEST_FAMILIES:
        assert f"| {k} |" in text, f"offset {k} is not recorded in docs/test-families.md"
    assert tv.newest_offset() == max(tv.TEST_FAMILIES)


def _row(frame: int, camera: str, status: str, err: float, **kw: Any) -> dict[str, Any]:
    row = {
        "frame": frame,
        "camera": camera,
        "stop": frame,
        "stage": "approach" if camera.startswith("mast") else "base_placement",
        "status": status,
        "reason": kw.pop("reason", ""),
        "err_px": err,
        "visibility": "visible",
        "offset_mm": err,
        "range_m": 10.0 - frame,
    }
    row |= {s: 1.0 for s in ("predict", "pyramid", "ncc", "lk", "relief", "stereo_inputs")}
    return row | {"check_3d": 2.0, "total": 10.0 + frame} | kw


def test_figures_against_hand_counts(bench: Any) -> None:
    tf = bench["bench_test_family"]
    rows = [
        _row(0, "mast_left", "tracked", 0.0, reason="designated"),
        _row(1, "mast_left", "tracked", 0.5),
        _row(2, "mast_left", "tracked", 7.0),  # unflagged
        _row(3, "mast_left", "lost", math.nan, reason="ambiguous"),
        _row(4, "mast_left", "tracked", 0.8),  # re-acquired
        _row(5, "haz_front_left", "fallback", 2.0, reason="step_limit"),
        _row(6, "haz_front_left", "tracked", 0.4),
    ]
    metrics = {
        "final_err_px": 0.8,
        "final_surface_offset_mm": 0.6,
        "target_err_rover_mm": 3.0,
        "target_err_m": 0.1,
    }
    job = {"traverse": "t9-00", "method": "rovertrack", "metrics": metrics, "rows": rows}
    lost = dict(job, traverse="t9-01", metrics=dict(metrics, final_err_px=None))
    f = tf.figures([job, lost])
    assert f["unflagged"] == 2 and f["unflagged_traverses"] == 2
    assert f["final_px"][0] == math.inf  # the median of 0.8 and "no answer"
    assert f["final_under_1"] == 1
    assert f["body_tracked"] == pytest.approx(0.5) and f["body_visible"] == 4
    assert f["losses"] == 2 and f["reacquired"] == 2
    assert f["mast_px"][0] == pytest.approx(0.8)  # 0.5, 0.8, 7 on each; lost left out
    assert f["lost"].startswith("2 (ambiguous 2")
    assert f["time_total"][0] == pytest.approx(13.5)  # frames 1-6, the designation left out
    assert f["time_stages"]["check_3d"] == 2.0


def test_binned_counts_a_lost_image_as_infinite(bench: Any) -> None:
    pt = bench["plot_test_family"]
    edges = np.array([0.0, 1.0, 2.0])
    pts = [(0.5, 1.0), (0.6, 2.0), (0.7, math.nan), (1.5, 1.0)]
    c, med, lo, hi = pt.binned(pts, edges)
    assert list(c) == [0.5, 1.5]
    assert med[0] == 2.0 and hi[0] == math.inf and lo[0] == 1.0
    assert math.isnan(med[1])  # fewer than 3 images in the bin


def test_plot_writes_a_png(bench: Any, tmp_path: Path) -> None:
    pt = bench["plot_test_family"]
    rows = [_row(k, "mast_left", "tracked", 0.1 * k + 0.1) for k in range(1, 9)]
    jobs = [
        {"traverse": f"t9-{i:02d}", "method": m, "rows": rows}
        for i in range(3)
        for m in ("rovertrack", "csrt")
    ]
    doc = {"label": "t9", "headline": False, "size": 512, "methods": ["rovertrack", "csrt"]}
    pt.plot(doc | {"family": jobs}, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no mast approach images"):
        pt.plot(doc | {"family": []}, tmp_path / "q.png")


def test_tables_from_results_json(bench: Any, tmp_path: Path) -> None:
    tf = bench["bench_test_family"]
    metrics = {
        "final_err_px": 0.8,
        "final_surface_offset_mm": 0.6,
        "target_err_rover_mm": 3.0,
        "target_err_m": 0.1,
    }
    scene = {"seed": 900000, "designation": "pebble", "sun_elevation_deg": 30.0, "haze": 0.1}
    rows = [_row(k, "mast_left", "tracked", 0.5, overlay="none.png") for k in range(1, 5)]
    ok = {"traverse": "t9-00", "method": "rovertrack", "metrics": metrics, "rows": rows}
    failed = dict(ok, traverse="t9-01", status="failed", error="RuntimeError: boom", rows=[])
    failed["metrics"] = dict.fromkeys(metrics)
    family = [dict(j, scene=scene) for j in (ok, failed)]
    doc = {
        "label": "t9-512px",
        "headline": False,
        "n": 2,
        "size": 512,
        "methods": ["rovertrack"],
        "seconds": 1.0,
        "load": [1.0, 2.0],
        "command": ".venv/bin/python bench/bench_test_family.py --n 2",
        "family": family,
        "tuning": [dict(ok, traverse="demo", scene=scene)],
    }
    results = tmp_path / "results.json"
    results.write_text(__import__("json").dumps(doc), encoding="utf-8")
    out = tmp_path / "benchmarks.md"
    assert tf.main(["--from-results", str(results), "--output", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "<!-- bench:test_family begin -->" in text and "--n 2`" in text
    assert "**not a headline figure**" in text
    assert "| figure | test family | tuning (demo + 10) | goal |" in text
    assert "| runs that raised (counted as no answer) | 1 (t9-01: RuntimeError: boom) | 0 |" in text
    assert "inf / inf (1 of 2 < 1 px)" in text  # the failed run has no last answer
    bad = tmp_path / "bad.json"
    bad.write_text("{", encoding="utf-8")
    with pytest.raises(SystemExit) as err:
        tf.main(["--from-results", str(bad)])
    assert err.value.code == 2
