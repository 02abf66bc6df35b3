"""Tests of rovertrack.pipeline.checks: validate's checks before a run and as images are read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.datasets.images import read_depth, read_image, write_depth, write_image
from rovertrack.errors import DatasetError
from rovertrack.pipeline.checks import check_traverse, open_checked
from tests.pipeline.conftest import copy_traverse


def test_checked_traverse_reads_what_traverse_reads(small_traverse: Path) -> None:
    with open_traverse(small_traverse) as plain, open_checked(small_traverse) as checked:
        for i in (0, 3, len(plain.captures) - 1):
            assert np.array_equal(plain.image(i), checked.image(i))
            assert plain.image(i).dtype == checked.image(i).dtype == np.float32
            assert np.array_equal(
                plain.image(i, normalize=False), checked.image(i, normalize=False)
            )
            a, b = plain.depth(i), checked.depth(i)
            assert a is not None and b is not None and np.array_equal(a, b, equal_nan=True)
        assert checked.problems == []
    check_traverse(small_traverse)  # a good traverse passes


def test_files_that_validate_rejects_are_recorded_once_with_its_message(
    small_traverse: Path, tmp_path: Path
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "t")
    png = tr / "images/mast_left/000002.png"
    img = read_image(png).copy()
    img[5, 5] = 65535
    write_image(png, img)
    tif = tr / "depth/mast_left/000002.tif"
    d = read_depth(tif).copy()
    d[0, :3] = -1.0
    write_depth(tif, d)
    expected = sorted(str(p) for p in validate_traverse(tr).problems)
    assert len(expected) == 2
    with open_checked(tr) as t:
        cap = t.capture(2, "mast_left")
        for _ in range(2):  # read twice, recorded once
            t.image(cap)
            t.depth(cap)
        assert sorted(t.problems) == expected


def test_check_traverse_refuses_with_validates_message(
    small_traverse: Path, tmp_path: Path
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "t")
    text = (tr / "traverse.yaml").read_text()
    (tr / "traverse.yaml").write_text(
        text.replace("mast_left.cahvor, bits: 12}", "mast_left.cahvor, bits: 99}")
    )
    problems = validate_traverse(tr).problems
    with pytest.raises(DatasetError) as err:
        check_traverse(tr)
    assert str(err.value).startswith(f"{tr}: {problems[0]}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"traverse\.yaml: missing"):
        check_traverse(tmp_path / "empty")


def test_a_traverse_without_a_designation_is_refused(small_traverse: Path, tmp_path: Path) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "t")
    lines = (tr / "traverse.yaml").read_text().splitlines(keepends=True)
    i = lines.index("designation:\n")
    (tr / "traverse.yaml").write_text("".join(lines[:i] + lines[i + 4 :]))
    assert validate_traverse(tr).ok
    with pytest.raises(DatasetError, match="designation: the traverse has none to track"):
        check_traverse(tr)


def test_targets_past_the_first_are_listed_as_problems_not_dropped(
    small_traverse: Path, tmp_path: Path
) -> None:
    tr = copy_traverse(small_traverse, tmp_path / "t")
    lines = (tr / "traverse.yaml").read_text().splitlines(keepends=True)
    i = lines.index("designation:\n")
    frame, camera, pixel = (ln.strip() for ln in lines[i + 1 : i + 4])
    u, v = (float(x) for x in pixel.split("[", 1)[1].rstrip("]").split(","))
    targets = [
        f"- {{id: rock, {frame}, {camera}, pixel: [{u}, {v}]}}\n",
        f"- {{id: soil, {frame}, {camera}, pixel: [{u + 9.0}, {v + 7.0}]}}\n",
    ]
    text = "".join([*lines[:i], "designation:\n", *targets, *lines[i + 4 :]])
    (tr / "traverse.yaml").write_text(text.replace("version: 1", "version: 2"))
    check_traverse(tr)  # a valid traverse
    with open_checked(tr) as t:
        assert t.problems == [
            "traverse.yaml: designation: 2 targets; run tracks only the first ('rock'), not 'soil'"
        ]
