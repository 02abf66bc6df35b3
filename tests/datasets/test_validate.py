"""Tests of rovertrack.datasets.validate: every problem is found, named, and reported at once."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rovertrack.datasets import Problem, ValidationReport, validate_traverse
from rovertrack.datasets.images import write_depth, write_image
from tests.datasets import HEIGHT, WIDTH, write_small_traverse


@pytest.fixture(scope="module")
def source() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield write_small_traverse(Path(tmp) / "t")


@pytest.fixture
def traverse(source: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(source, tmp_path / "t"))


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def _set_cell(path: Path, line: int, column: str, value: str) -> None:
    """Set one cell of captures.csv (line numbers as in messages: the header is line 1)."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _text(report: ValidationReport) -> str:
    return report.format()


def test_a_good_traverse_is_ok(traverse: Path) -> None:
    report = validate_traverse(traverse)
    assert report.ok, report.format()
    assert report.problems == []
    assert (report.n_captures, report.n_frames) == (9, 3)
    assert report.cameras == ("mast_left", "mast_right", "hazcam_front_left")
    assert report.format() == (
        f"{traverse}: ok (9 captures, 3 frames, cameras mast_left, mast_right, hazcam_front_left)"
    )
    d = report.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["ok"] is True


def test_corrupted_image_is_named(traverse: Path) -> None:
    img = traverse / "images" / "mast_right" / "000001.png"
    data = bytearray(img.read_bytes())
    data[len(data) // 2 :] = b"\x00" * (len(data) - len(data) // 2)
    img.write_bytes(bytes(data))
    report = validate_traverse(traverse)
    assert not report.ok
    assert len(report.problems) == 1, _text(report)
    p = report.problems[0]
    assert p.where == "captures.csv: line 6 (frame 1, mast_right): image"
    assert "images/mast_right/000001.png: cannot be decoded" in p.message


def test_deleted_image_is_named(traverse: Path) -> None:
    (traverse / "images" / "hazcam_front_left" / "000002.png").unlink()
    report = validate_traverse(traverse)
    assert [str(p) for p in report.problems] == [
        "captures.csv: line 10 (frame 2, hazcam_front_left): image: "
        "images/hazcam_front_left/000002.png: no such file"
    ]


@pytest.mark.parametrize(
    ("old", "new", "where", "message"),
    [
        ("format: rovertrack-traverse", "format: other", "traverse.yaml: format", "was expected"),
        ("name: small", "nam: small", "traverse.yaml", "'name' is a required property"),
        ("bits: 12", "bits: twelve", "traverse.yaml: rover.cameras.mast_left.bits", "not of type"),
        ("pixel: [31.5, 22.0]", "pixel: [31.5]", "traverse.yaml: designation.pixel", "too short"),
        ("pan_joint: pan", "pan_joint: swivel", "traverse.yaml", "mast.pan_joint 'swivel' is not"),
        (
            "cameras/mast_right.cahvor",
            "cameras/gone.cahvor",
            "rover.cameras.mast_right.model",
            "gone",
        ),
        ("pixel: [31.5, 22.0]", "pixel: [64.0, 22.0]", "designation.pixel", "outside the 64x48"),
        ("position_world_m: [6.0", "position_world_m: [.inf", "target.position_world_m", ""),
    ],
)
def test_broken_manifest_key_is_named(
    traverse: Path, old: str, new: str, where: str, message: str
) -> None:
    _edit(traverse / "traverse.yaml", old, new)
    report = validate_traverse(traverse)
    assert not report.ok
    assert any(where in p.where and message in p.message for p in report.problems), _text(report)


@pytest.mark.parametrize(
    ("line", "column", "value", "message"),
    [
        (2, "est_qw", "0.5", "expected a unit quaternion"),
        (3, "est_x_m", "nan", "expected a finite number"),
        (4, "est_cov", " ".join(["0"] * 35 + ["-1"]), "positive semi-definite"),
        (5, "target_visibility", "maybe", "expected one of visible, occluded, outside"),
        (6, "stage", "cruise", "expected one of panorama"),
        (7, "camera", "mast_middle", "no camera 'mast_middle'"),
        (8, "time_ns", "12.5", "expected an integer"),
        (9, "depth", "../outside.tif", "'..' is not allowed"),
        (10, "image", "images/none.png", "images/none.png: no such file"),
    ],
)
def test_bad_cell_is_named(
    traverse: Path, line: int, column: str, value: str, message: str
) -> None:
    _set_cell(traverse / "captures.csv", line, column, value)
    report = validate_traverse(traverse)
    assert any(
        p.where.startswith(f"captures.csv: line {line}") and message in p.message
        for p in report.problems
    ), _text(report)


def test_every_problem_is_reported_at_once(traverse: Path) -> None:
    (traverse / "images" / "mast_left" / "000000.png").unlink()
    (traverse / "images" / "mast_left" / "000001.png").write_bytes(b"junk")
    _edit(traverse / "traverse.yaml", "description: test traverse", "description: [")
    _set_cell(traverse / "captures.csv", 4, "stage", "flying")
    _set_cell(traverse / "captures.csv", 10, "time_ns", "5")
    report = validate_traverse(traverse)  # the manifest does not parse: no file checks
    assert report.problems[0].where == "traverse.yaml"
    _edit(traverse / "traverse.yaml", "description: [", "description: fixed")
    report = validate_traverse(traverse)
    text = _text(report)
    assert "line 2 (frame 0, mast_left): image: images/mast_left/000000.png: no such file" in text
    assert (
        "line 5 (frame 1, mast_left): image: images/mast_left/000001.png: cannot be decoded" in text
    )
    assert "captures.csv: line 4: stage: expected one of" in text
    assert (
        "line 10 (frame 2, hazcam_front_left): time_ns: times of camera hazcam_front_left" in text
    )
    assert "frame 2 share one time" in text
    assert len(report.problems) == 5, text


def test_image_size_and_bits(traverse: Path) -> None:
    write_image(traverse / "images/mast_left/000001.png", np.zeros((HEIGHT, WIDTH + 2), np.uint16))
    write_image(
        traverse / "images/mast_right/000001.png", np.full((HEIGHT, WIDTH), 5000, np.uint16)
    )
    write_image(traverse / "images/mast_right/000002.png", np.zeros((HEIGHT, WIDTH), np.uint8))
    text = _text(validate_traverse(traverse))
    assert "line 5 (frame 1, mast_left): image: images/mast_left/000001.png is 66x48 px" in text
    assert "the camera model is 64x48" in text
    assert "line 6 (frame 1, mast_right): image: images/mast_right/000001.png has values " in text
    assert "outside 0..4095 (rover.cameras.mast_right.bits = 12)" in text
    assert (
        "images/mast_right/000002.png is uint8, too small for rover.cameras.mast_right.bits" in text
    )


def test_depth_checks(traverse: Path) -> None:
    write_depth(traverse / "depth/mast_left/000000.tif", np.full((HEIGHT, WIDTH), -1.0))
    write_depth(traverse / "depth/mast_left/000001.tif", np.zeros((4, 4)))
    write_image(traverse / "depth/mast_left/000002.tif", np.zeros((HEIGHT, WIDTH), np.uint16))
    text = _text(validate_traverse(traverse))
    assert "line 2 (frame 0, mast_left): depth: depth/mast_left/000000.tif: 3072 ranges are" in text
    assert "line 5 (frame 1, mast_left): depth: depth/mast_left/000001.tif is 4x4 px" in text
    assert "depth/mast_left/000002.tif: expected a single-channel float32 range map" in text


def test_order_and_pairs(traverse: Path) -> None:
    csv = traverse / "captures.csv"
    _set_cell(csv, 5, "time_ns", "17")  # frame 1 mast_left at frame 0's time
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([*lines, lines[2]]) + "\n")  # frame 0 mast_right again
    text = _text(validate_traverse(traverse))
    assert "line 5 (frame 1, mast_left): time_ns: times of camera mast_left must increase" in text
    assert "time_ns: the images of frame 1 share one time: 1000000017 here, 17 on line 5" in text
    assert "captures.csv: line 11: frame 0, camera mast_right repeats line 3" in text


def test_target_pixel_against_visibility(traverse: Path) -> None:
    csv = traverse / "captures.csv"
    _set_cell(csv, 2, "target_u", "70.0")
    _set_cell(csv, 3, "target_visibility", "outside")
    report = validate_traverse(traverse)
    text = _text(report)
    assert "line 2 (frame 0, mast_left): target_visibility: 'visible' but the target pixel" in text
    assert "line 3 (frame 0, mast_right): target_visibility: 'outside' but the target pixel" in text
    assert len(report.problems) == 2


def test_mast_camera_without_angles(traverse: Path) -> None:
    csv = traverse / "captures.csv"
    for column in ("tilt_measured_rad", "tilt_commanded_rad"):
        _set_cell(csv, 3, column, "")
    report = validate_traverse(traverse)
    assert [str(p) for p in report.problems] == [
        "captures.csv: line 3 (frame 0, mast_right): no tilt angle: tilt_measured_rad and "
        "tilt_commanded_rad are both empty"
    ]


def test_symlink_out_of_the_folder(traverse: Path, tmp_path: Path) -> None:
    target = tmp_path / "elsewhere.png"
    shutil.copy(traverse / "images/mast_left/000000.png", target)
    (traverse / "images/mast_left/000000.png").unlink()
    os.symlink(target, traverse / "images/mast_left/000000.png")
    report = validate_traverse(traverse)
    assert len(report.problems) == 1
    assert report.problems[0].where == "captures.csv: line 2: image"
    assert "resolves outside the traverse folder" in report.problems[0].message


def test_broken_camera_model_still_checks_images(traverse: Path) -> None:
    (traverse / "cameras/mast_left.cahvor").write_text("Model = CAHVOR\nC = 1 2\n")
    (traverse / "images/mast_right/000000.png").write_bytes(b"")
    text = _text(validate_traverse(traverse))
    assert "traverse.yaml: rover.cameras.mast_left.model: cameras/mast_left.cahvor" in text
    assert "line 3 (frame 0, mast_right): image: images/mast_right/000000.png: empty file" in text


def test_not_a_traverse(tmp_path: Path) -> None:
    report = validate_traverse(tmp_path / "none")
    assert [str(p) for p in report.problems] == [
        f"{tmp_path / 'none'}: not a traverse folder (no such directory)"
    ]
    report = validate_traverse(tmp_path)
    assert report.problems[0].where == "traverse.yaml"
    assert "missing" in report.problems[0].message


def test_problem_format() -> None:
    assert str(Problem("a.csv: line 3", "bad")) == "a.csv: line 3: bad"
    assert str(Problem("", "bad")) == "bad"
    r = ValidationReport(Path("t"), [Problem("x", "y"), Problem("z", "w")])
    assert not r.ok
    assert r.format() == "x: y\nz: w"


# ------------------------------------------------------------------------------ long tables
def _repeat_rows(path: Path, times: int) -> int:
    """Repeat captures.csv's rows ``times`` times with later times and frames (images shared)."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    ti, fi = header.index("time_ns"), header.index("frame")
    body = [row.split(",") for row in lines[1:] if row]
    t_span = max(int(r[ti]) for r in body) + 1
    f_span = max(int(r[fi]) for r in body) + 1
    out = [lines[0]]
    for k in range(times):
        for r in body:
            r2 = list(r)
            r2[ti], r2[fi] = str(int(r[ti]) + k * t_span), str(int(r[fi]) + k * f_span)
            out.append(",".join(r2))
    path.write_text("\n".join(out) + "\n")
    return len(out) - 1


def test_a_long_table_streams_with_progress(traverse: Path) -> None:
    n = _repeat_rows(traverse / "captures.csv", 300)  # 2700 rows naming 9 images
    seen: list[tuple[int, float]] = []
    report = validate_traverse(traverse, progress=lambda rows, f: seen.append((rows, f)))
    assert report.ok, report.format()[:500]
    assert (report.n_captures, report.n_frames) == (n, 3 * 300)
    fractions = [f for _, f in seen]
    assert len(seen) >= 3 and fractions == sorted(fractions) and fractions[-1] == 1.0
    assert seen[-1][0] == n and all(0 < f <= 1 for f in fractions)


def test_a_shared_bad_image_is_named_on_every_row(traverse: Path) -> None:
    _repeat_rows(traverse / "captures.csv", 3)
    write_image(traverse / "images/mast_left/000000.png", np.zeros((5, 7), np.uint16))
    report = validate_traverse(traverse)
    bad = [p for p in report.problems if p.where.endswith(": image")]
    # Decoded once, reported on each of the 3 rows of mast_left naming it.
    assert len(bad) == 3, report.format()
    assert all("is 7x5 px, the camera model is" in p.message for p in bad)
    assert len({p.where for p in bad}) == 3


def test_problems_keep_their_order_when_streamed(traverse: Path) -> None:
    csv_path = traverse / "captures.csv"
    _repeat_rows(csv_path, 2)
    _set_cell(csv_path, 15, "stage", "nonsense")  # a bad cell, late in the table
    _set_cell(csv_path, 12, "time_ns", "-5")  # times of a camera decrease
    (traverse / "images/mast_right/000000.png").unlink()  # a file problem, early in the table
    report = validate_traverse(traverse)
    kinds = [
        "cell" if "stage" in p.where else "time" if "time_ns" in p.where else "file"
        for p in report.problems
    ]
    # The table's problems, then the files', then the ordering checks (as before streaming).
    assert kinds == sorted(kinds, key=["cell", "file", "time"].index), report.format()
    assert set(kinds) == {"cell", "file", "time"}


def test_the_resolver_agrees_with_path_problem(tmp_path: Path) -> None:
    from rovertrack.datasets.schema import PathResolver, path_problem

    root = tmp_path / "trav"
    (root / "images/a").mkdir(parents=True)
    (root / "images/a/x.png").write_text("x")
    (root / "link_in").symlink_to(root / "images")
    (root / "link_out").symlink_to(tmp_path)
    (root / "loop").symlink_to(root / "loop")
    (root / "images/a/out.png").symlink_to(tmp_path / "elsewhere.png")
    (root / "images/a/in.png").symlink_to(root / "images/a/x.png")
    resolve = PathResolver(root)
    cases = [
        "images/a/x.png", "images//a/./x.png", "link_in/a/x.png", "link_out/trav/images/a/x.png",
        "link_out/x", "loop", "loop/x", "images/a/out.png", "images/a/in.png", "no/dir/f.png",
        "./images", "images/", "", "  ", "/abs", "C:x", "a\\b", "a\x00b", "../x", "a/../b", ".",
        "images/a/x.png/",
    ]  # fmt: skip
    for rel in cases * 2:  # the second time from the resolver's folder cache
        assert resolve(rel) == path_problem(root, rel), rel
    assert resolve(None) == path_problem(root, None)


def test_cli_progress_goes_to_stderr(traverse: Path) -> None:
    from click.testing import CliRunner

    from rovertrack.cli.main import cli

    _repeat_rows(traverse / "captures.csv", 200)
    res = CliRunner().invoke(cli, ["validate", str(traverse), "--progress"])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith(f"{traverse}: ok (1800 captures")
    assert "rows checked (100 %)" in res.stderr
    quiet = CliRunner().invoke(cli, ["validate", str(traverse), "--no-progress"])
    assert quiet.exit_code == 0 and "rows checked" not in quiet.stderr
