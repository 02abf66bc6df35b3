"""``rovertrack track``: exit codes, outputs and parameter errors (rovertrack/cli/tracking.py)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from rovertrack.cli import main as cli_main
from rovertrack.cli.main import cli
from rovertrack.results.tracks import read_results

FAST = ["--preset", "small", "--set", "scenario.target_range_m=3", "--set",
        "scenario.base_placement_moves=1"]  # fmt: skip
SMALL = ["--set", "lk_template_half_px=[4,5,6]", "--set", "lk_levels=1"]


def test_track_is_registered() -> None:
    assert "track" in cli_main._COMMANDS


@pytest.fixture(scope="module")
def traverse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("track") / "trav"
    res = CliRunner().invoke(cli, ["simulate", str(out), *FAST, "-q"])
    assert res.exit_code == 0, res.output
    return out


def test_track_writes_results(traverse: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["track", str(traverse), "-o", str(out), *SMALL])
    assert res.exit_code == 0, res.output
    assert re.search(r"mast_left: \d+ images: \d+ tracked, \d+ fallback, \d+ lost", res.output)
    assert res.output.strip().splitlines()[-1] == str(out / "results.csv")
    results = read_results(out)
    assert results[0].reason == "designated" and {r.method for r in results} == {"rovertrack"}
    assert {p.name for p in out.iterdir()} == {"results.csv", "params.json", "provenance.json"}
    # params.json is a parameter file for the next run.
    again = CliRunner().invoke(
        cli, ["track", str(traverse), "-o", str(tmp_path / "b"), "--params",
              str(out / "params.json"), "-q"],
    )  # fmt: skip
    assert again.exit_code == 0, again.output
    assert (tmp_path / "b" / "results.csv").read_text().count("\n") == len(results) + 1


def test_bad_params_file_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text("lk_levels: 0\n")
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o"),
                                   "--params", str(bad)])  # fmt: skip
    assert res.exit_code == 2
    assert "p.yaml: lk_levels: expected an integer in [1, 6], got 0" in res.output
    bad.write_text("ncc_levle: 1\n")
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o"),
                                   "--params", str(bad)])  # fmt: skip
    assert res.exit_code == 2 and "unknown key 'ncc_levle'" in res.output
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o"),
                                   "--set", "n_sigma=-3"])  # fmt: skip
    assert res.exit_code == 2 and "--set: n_sigma: expected" in res.output
    assert not (tmp_path / "o").exists()


def test_unknown_method_and_list(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o"),
                                   "--method", "nosuch"])  # fmt: skip
    assert res.exit_code == 2 and "unknown tracking method 'nosuch'" in res.output
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o"),
                                   "--list-methods"])  # fmt: skip
    assert res.exit_code == 0 and res.output.startswith("rovertrack: ")


def test_list_methods_needs_no_traverse() -> None:
    res = CliRunner().invoke(cli, ["track", "--list-methods"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("rovertrack: ") and "\ncsrt: " in res.output
    res = CliRunner().invoke(cli, ["track"])
    assert res.exit_code == 2 and "Missing argument 'TRAVERSE'" in res.output


def test_not_a_traverse_is_named(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["track", str(tmp_path), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and "traverse.yaml: missing" in res.output


def test_designation_that_cannot_be_located_exits_1(traverse: Path, tmp_path: Path) -> None:
    t = tmp_path / "t"
    shutil.copytree(traverse, t)
    manifest = t / "traverse.yaml"
    text = manifest.read_text()
    pixel = re.search(r"designation:\n  frame: 0\n  camera: mast_left\n  pixel: \[.*\]", text)
    assert pixel is not None
    manifest.write_text(text.replace(pixel.group(0), pixel.group(0).split("  pixel:")[0]
                                     + "  pixel: [1.0, 1.0]"))  # fmt: skip
    res = CliRunner().invoke(cli, ["track", str(t), "-o", str(tmp_path / "o"), "-q"])
    assert res.exit_code == 1, res.output
    assert "designation_failed:" in res.output
    assert all(r.status == "lost" for r in read_results(tmp_path / "o"))
