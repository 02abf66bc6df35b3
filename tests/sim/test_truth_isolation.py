"""Nothing but the metrics reads range maps or truth: a traverse whose truth is poisoned and whose
range maps are gone tracks exactly as the original, while its metrics change."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import yaml
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.sim.config import load_config
from rovertrack.sim.scenario import simulate

#: frames.csv columns that come from the truth (the metrics) or the clock.
TRUTH_COLUMNS = {"u_true", "v_true", "err_px", "surface_offset_mm", "visibility"}


def _poison(src: Path, dst: Path) -> None:
    """A copy of a traverse with every truth field moved and the range maps deleted."""
    shutil.copytree(src, dst)
    shutil.rmtree(dst / "depth")
    with (dst / "captures.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["depth"] = ""
        for k, delta in (("true_x_m", 3.0), ("true_y_m", -2.0), ("true_z_m", 0.1)):
            r[k] = repr(float(r[k]) + delta)
        for k in ("true_pan_rad", "true_tilt_rad"):
            if r[k]:
                r[k] = repr(float(r[k]) + 0.2)
        for k in ("target_u", "target_v"):
            if r[k]:
                r[k] = repr(float(r[k]) + 9.0)
    with (dst / "captures.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    doc = yaml.safe_load((dst / "traverse.yaml").read_text())
    doc["target"]["position_world_m"] = [v + 0.5 for v in doc["target"]["position_world_m"]]
    (dst / "traverse.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))


def _frames(out: Path, name: str) -> list[dict[str, str]]:
    with (out / name / "frames.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_tracking_never_reads_truth_or_range_maps(tmp_path: Path) -> None:
    original = simulate(load_config("small", seed=3), tmp_path / "t" / "x").path
    poisoned = tmp_path / "p" / "x"
    _poison(original, poisoned)
    runs = []
    for src, out in ((original, tmp_path / "run_a"), (poisoned, tmp_path / "run_b")):
        res = CliRunner().invoke(cli, ["run", str(src), "-o", str(out)])
        assert res.exit_code in (0, 1), res.output
        runs.append(_frames(out, "x"))
    a, b = runs
    assert len(a) == len(b) > 0
    changed_metrics = False
    for ra, rb in zip(a, b, strict=True):
        for col in ra:
            if col in TRUTH_COLUMNS:
                changed_metrics |= ra[col] != rb[col]
            elif not col.startswith("time_"):
                assert ra[col] == rb[col], (col, ra["frame"], ra["camera"], ra[col], rb[col])
    assert changed_metrics  # the poison reached the metrics: the test can fail
