"""The navigation section of the run report (rovertrack.navigation.report)."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.evaluation.report import write_report
from rovertrack.navigation.report import navigation_section


def test_report_includes_navigation_when_present(nav_path: Path, tmp_path: Path) -> None:
    from rovertrack.pipeline import run_batch

    run = tmp_path / "run"
    run_batch([nav_path], run, quiet=True)
    (folder,) = [p for p in run.iterdir() if p.is_dir()]
    before = write_report(run).read_text()
    assert "<h3>navigation</h3>" not in before
    res = CliRunner().invoke(cli, ["navigate", str(nav_path), "-o", str(folder), "-q"])
    assert res.exit_code == 0, res.output
    text = write_report(run).read_text()
    assert "<h3>navigation</h3>" in text
    assert text.count('alt="navigation map, stop') == 3


def test_unreadable_navigation_json_is_said(tmp_path: Path) -> None:
    (tmp_path / "navigation.json").write_text("{not json")
    html = navigation_section(tmp_path)
    assert html is not None and "navigation outputs unreadable: navigation.json" in html
    (tmp_path / "navigation.json").write_text(json.dumps({"stops": [{"stop": 0}]}))
    html = navigation_section(tmp_path)
    assert html is not None and "<td>0</td>" in html
