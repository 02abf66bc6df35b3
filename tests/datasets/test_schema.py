"""Tests of rovertrack.datasets.schema: the JSON Schema, safe YAML, paths, the cell grammar."""

from __future__ import annotations

import math
import os
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from rovertrack.datasets.schema import (
    COLUMNS,
    RowParser,
    designation_entries,
    key_path,
    load_yaml,
    manifest_schema,
    path_problem,
    resolve_inside,
    schema_errors,
)
from rovertrack.errors import DatasetError

GOOD_ROW = {c: "" for c in COLUMNS} | {
    "time_ns": "5",
    "frame": "0",
    "stop": "0",
    "stage": "approach",
    "camera": "mast_left",
    "image": "images/a.png",
    "est_x_m": "1.0",
    "est_y_m": "2.0",
    "est_z_m": "0.0",
    "est_qw": "0.7071",
    "est_qx": "0",
    "est_qy": "0",
    "est_qz": "0.7071",
}


def test_schema_is_a_valid_draft_2020_12_schema() -> None:
    jsonschema.Draft202012Validator.check_schema(manifest_schema())


def test_schema_errors_lists_every_problem_with_its_key() -> None:
    manifest = {
        "format": "other",
        "version": 3,  # 1 and 2 are the versions
        "name": "",
        "rover": {"frames": {"rover": {"parent": None}}, "cameras": {"c": {"model": 3}}},
        "designation": {"frame": -1, "camera": "c", "pixel": [1.0]},
        "extra": 1,
    }
    found = schema_errors(manifest)
    errors = dict(found)
    top = [m for k, m in found if k == ""]
    assert "format" in errors
    assert "version" in errors
    assert "name" in errors
    assert "rover.cameras.c.model" in errors
    assert "rover.cameras.c" in errors  # 'bits' is missing
    assert "designation.frame" in errors
    assert "designation.pixel" in errors
    assert any("'extra' was unexpected" in m for m in top)
    assert any("'captures' is a required property" in m for m in top)


def test_schema_bounds_numbers_and_key_types() -> None:
    rover = {"frames": {"rover": {"parent": None}}, "cameras": {1: {"model": "m", "bits": 8}}}
    manifest = {"format": "rovertrack-traverse", "version": 1, "name": "n", "captures": "c.csv"}
    errors = schema_errors(
        {**manifest, "rover": rover, "target": {"position_world_m": [10**400, 0, 0]}}
    )
    keys = [k for k, _ in errors]
    assert "rover.cameras" in keys  # a key that is not a string
    assert "target.position_world_m[0]" in keys


def test_key_path() -> None:
    assert key_path(["rover", "cameras", "x", "model"]) == "rover.cameras.x.model"
    assert key_path(["designation", "pixel", 1]) == "designation.pixel[1]"
    assert key_path([]) == ""


def test_yaml_is_loaded_safely() -> None:
    with pytest.raises(DatasetError, match=r"m\.yaml: line 1, column 1: invalid YAML"):
        load_yaml("!!python/object/apply:os.system ['true']\n", "m.yaml")
    with pytest.raises(DatasetError, match=r"m\.yaml: line 2, column 1: invalid YAML.*'a'.*twice"):
        load_yaml("a: 1\na: 2\n", "m.yaml")
    with pytest.raises(DatasetError, match=r"m\.yaml: line 2"):
        load_yaml("a: [1,\n: b\n", "m.yaml")
    assert load_yaml("a: {b: [1, 2.5, .nan]}\n", "m.yaml")["a"]["b"][:2] == [1, 2.5]


def test_paths_stay_inside(tmp_path: Path) -> None:
    root = tmp_path / "t"
    (root / "images").mkdir(parents=True)
    (root / "images" / "a.png").write_bytes(b"x")
    assert path_problem(root, "images/a.png") == (root / "images" / "a.png").resolve()
    assert path_problem(root, "images/./b.png") == (root / "images" / "b.png").resolve()
    for bad, why in [
        ("/etc/passwd", "not an absolute one"),
        ("../x.png", "'..' is not allowed"),
        ("images/../../x.png", "'..' is not allowed"),
        ("images\\a.png", "backslash"),
        ("C:/x.png", "not an absolute one"),
        ("", "expected a relative path"),
        (3, "expected a relative path"),
    ]:
        problem = path_problem(root, bad)
        assert isinstance(problem, str)
        assert why in problem
    outside = tmp_path / "secret.png"
    outside.write_bytes(b"x")
    os.symlink(outside, root / "images" / "link.png")
    assert "outside the traverse folder" in str(path_problem(root, "images/link.png"))
    os.symlink(root / "images" / "a.png", root / "images" / "inner.png")
    assert isinstance(path_problem(root, "images/inner.png"), Path)  # a link inside is fine
    with pytest.raises(DatasetError, match=r"^here: '\.\./x': '\.\.' is not allowed"):
        resolve_inside(root, "../x", "here")


def _parse(cells: dict[str, str], root: Path) -> tuple[object, list[tuple[str, str]]]:
    problems: list[tuple[str, str]] = []
    row = RowParser(cells, "captures.csv: line 2", lambda w, m: problems.append((w, m)), root)
    return row.capture(0, None), problems


def test_row_parser_reads_a_good_row(tmp_path: Path) -> None:
    cap, problems = _parse(GOOD_ROW, tmp_path)
    assert problems == []
    assert cap is not None
    T = cap.T_world_from_rover_est  # type: ignore[attr-defined]
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 0.0])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-4)  # 90 deg about z
    assert math.isnan(cap.pan_measured_rad)  # type: ignore[attr-defined]
    assert cap.T_world_from_rover_true is None  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("column", "value", "expected"),
    [
        ("time_ns", "1.5", "expected an integer"),
        ("frame", "-1", "expected an integer >= 0"),
        ("stage", "driving", "expected one of panorama, approach, handoff, base_placement"),
        ("image", "", "expected a relative path"),
        ("image", "../a.png", "'..' is not allowed"),
        ("est_qw", "2", "expected a unit quaternion"),
        ("est_x_m", "", "missing: expected a number"),
        ("est_x_m", "inf", "expected a finite number"),
        ("pan_measured_rad", "abc", "expected a number or an empty cell"),
        ("est_cov", "1 2 3", "expected 36 finite numbers"),
        ("est_cov", " ".join(str(x) for x in np.diag([1.0] * 5 + [-1.0]).ravel()), "semi-def"),
        ("est_cov", " ".join(str(x) for x in np.triu(np.eye(6) + 0.1).ravel()), "symmetric"),
        ("target_visibility", "hidden", "expected one of visible, occluded, outside"),
        ("target_visibility", "visible", "'visible' needs the true target pixel"),
        ("target_u", "3", "give both target_u and target_v"),
        ("true_qw", "1", "give all of true_x_m, true_y_m, true_z_m, true_qw"),
        ("depth", "/abs.tif", "not an absolute one"),
    ],
)
def test_row_parser_names_the_bad_column(
    tmp_path: Path, column: str, value: str, expected: str
) -> None:
    cap, problems = _parse(GOOD_ROW | {column: value}, tmp_path)
    assert cap is None
    assert any(expected in m for _, m in problems), problems
    assert all(w.startswith("captures.csv: line 2") for w, _ in problems)
    assert any(column in w or column[:5] + "*" in w for w, _ in problems), problems


def test_row_parser_reports_every_bad_cell(tmp_path: Path) -> None:
    _, problems = _parse(GOOD_ROW | {"time_ns": "x", "stage": "y", "est_qz": "z"}, tmp_path)
    where = {w for w, _ in problems}
    assert {"captures.csv: line 2: time_ns", "captures.csv: line 2: stage"} <= where
    assert "captures.csv: line 2: est_qz" in where


def test_the_documented_example_manifest_is_valid() -> None:
    doc = Path(__file__).resolve().parents[2] / "docs" / "dataset-format.md"
    if not doc.is_file():
        pytest.skip("docs/dataset-format.md is not there")
    text = doc.read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```yaml\n")[1:]]
    # the whole-manifest example under "An example" (other blocks are fragments)
    block = next(b for b in blocks if b.startswith("format: rovertrack-traverse"))
    manifest = load_yaml(block, "docs example")
    assert schema_errors(manifest) == []
    from rovertrack.calib.rig import Rig
    from rovertrack.sim.rover import default_rig

    models = default_rig().cameras
    rover = dict(manifest["rover"])
    rover["cameras"] = {n: {"model": e["model"]} for n, e in rover["cameras"].items()}
    rig = Rig.from_dict(rover, load_model=lambda name, _: models[name])
    assert rig.mast_cameras == ("mast_left",)
    assert rig.body_cameras == ("hazcam_front_left",)
    T = rig.T_from_camera("hazcam_front_left")
    np.testing.assert_allclose(T, default_rig().T_from_camera("hazcam_front_left"), atol=1e-4)


# ------------------------------------------------------------------------------ designations
_MANIFEST = {"format": "rovertrack-traverse", "name": "n", "captures": "c.csv"}
_TARGETS = [
    {"id": "rock_a", "frame": 0, "camera": "mast_left", "pixel": [31.5, 22.0]},
    {"id": "rock_b", "frame": 0, "camera": "mast_left", "pixel": [10.0, 12.0]},
    {"id": "rock_c", "frame": 1, "camera": "mast_right", "pixel": [31.5, 22.0]},
]


def _entries(des: object, version: int = 2) -> tuple[list[str], list[tuple[str, str]]]:
    problems: list[tuple[str, str]] = []
    manifest = {**_MANIFEST, "version": version, "designation": des}
    keys = [k for k, _ in designation_entries(manifest, lambda w, m: problems.append((w, m)))]
    return keys, problems


def _schema_keys(des: object, version: int = 2) -> dict[str, str]:
    found = schema_errors({**_MANIFEST, "version": version, "designation": des})
    return {k: m for k, m in found if k.startswith("designation")}


def test_designation_may_be_one_target_a_list_or_none() -> None:
    one = {"frame": 0, "camera": "mast_left", "pixel": [1.0, 2.0]}
    for version in (1, 2):
        assert _schema_keys(one, version) == {}
        assert _schema_keys(None, version) == {}
        assert _entries(one, version) == (["designation"], [])
    assert _schema_keys({**one, "id": "rock_a"}) == {}  # a lone target may be named
    assert _schema_keys(_TARGETS) == {}
    assert _entries(_TARGETS) == (["designation[0]", "designation[1]", "designation[2]"], [])
    assert _entries(None) == ([], [])


def test_a_target_list_is_schema_checked_per_entry() -> None:
    no_id = {k: v for k, v in _TARGETS[1].items() if k != "id"}
    bad = [{**_TARGETS[0], "id": "rock a"}, no_id, None, {**_TARGETS[2], "pixel": [1.0]}]
    errors = _schema_keys(bad)
    assert "does not match" in errors["designation[0].id"]
    assert errors["designation[1]"] == "'id' is a required property"
    assert "not of type 'object'" in errors["designation[2]"]
    assert "too short" in errors["designation[3].pixel"]
    assert _schema_keys([]) == {"designation": "[] should be non-empty"}
    assert "'object', 'array', 'null'" in _schema_keys("rock")["designation"]


def test_a_target_list_in_a_version_1_manifest_is_refused() -> None:
    keys, problems = _entries(_TARGETS, version=1)
    assert keys == []
    assert problems == [
        (
            "traverse.yaml: designation",
            "a list of targets needs version: 2 (version 1 holds one designation mapping)",
        )
    ]


def test_repeated_ids_and_repeated_targets_are_refused_by_key() -> None:
    same_id = [_TARGETS[0], {**_TARGETS[1], "id": "rock_a"}]
    keys, problems = _entries(same_id)
    assert keys == ["designation[0]"]
    assert problems == [
        ("traverse.yaml: designation[1].id", "'rock_a' is already designation[0]'s id")
    ]
    same_pixel = [_TARGETS[0], _TARGETS[2], {**_TARGETS[0], "id": "rock_d"}]
    keys, problems = _entries(same_pixel)
    assert keys == ["designation[0]", "designation[1]"]  # the same pixel in another camera is fine
    assert problems == [
        (
            "traverse.yaml: designation[2].pixel",
            "[31.5, 22.0] at frame 0 of mast_left is already designated as designation[0]",
        )
    ]


def _with_targets(tmp_path: Path, targets: object, version: int = 2) -> Path:
    import yaml

    from tests.datasets import write_small_traverse

    root = write_small_traverse(tmp_path / "t")
    manifest = yaml.safe_load((root / "traverse.yaml").read_text())
    manifest["version"], manifest["designation"] = version, targets
    (root / "traverse.yaml").write_text(yaml.safe_dump(manifest, sort_keys=False))
    return root


def test_a_traverse_reads_its_target_list(tmp_path: Path) -> None:
    from rovertrack.datasets import open_traverse

    t = open_traverse(_with_targets(tmp_path, _TARGETS))
    assert [d.id for d in t.designations] == ["rock_a", "rock_b", "rock_c"]
    assert [d.key for d in t.designations] == ["designation[0]", "designation[1]", "designation[2]"]
    assert t.designation is t.designations[0]
    assert t.designations[2].camera == "mast_right" and t.designations[2].frame == 1
    np.testing.assert_array_equal(t.designations[1].pixel, [10.0, 12.0])
    single = open_traverse(_with_targets(tmp_path / "one", _TARGETS[0] | {"id": "x"}, 1))
    assert [d.id for d in single.designations] == ["x"]
    assert single.designations == (single.designation,)


def test_a_traverse_names_the_bad_target(tmp_path: Path) -> None:
    from rovertrack.datasets import open_traverse, validate_traverse

    with pytest.raises(DatasetError, match=r"traverse.yaml: designation: a list of targets needs"):
        open_traverse(_with_targets(tmp_path / "v1", _TARGETS, version=1))
    missing = [_TARGETS[0], {**_TARGETS[1], "frame": 7}]
    with pytest.raises(DatasetError, match=r"designation\[1\]: no capture of camera mast_left at"):
        open_traverse(_with_targets(tmp_path / "f", missing))
    cam = [_TARGETS[0], {**_TARGETS[1], "camera": "nocam"}]
    with pytest.raises(DatasetError, match=r"designation\[1\].camera: no camera 'nocam'"):
        open_traverse(_with_targets(tmp_path / "c", cam))
    outside = [_TARGETS[0], _TARGETS[1], {**_TARGETS[2], "pixel": [200.0, 10.0]}]
    report = validate_traverse(_with_targets(tmp_path / "o", outside))
    where = [p.where for p in report.problems]
    assert where == ["traverse.yaml: designation[2].pixel"], report.problems
    assert "outside the 64x48 image of mast_right at frame 1" in report.problems[0].message
