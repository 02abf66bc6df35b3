"""import rosbag: bad bags and maps are refused naming the bag, topic, message or key, and
nothing is written; with skip_bad the bad messages are left out and the frames listed.

Uses a tiny simulated traverse (64x48 px, 4 frames) written to ROS 2 bags.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse
from rovertrack.datasets.importers.rosbag import RosbagImport, import_rosbag
from rovertrack.errors import DatasetError
from tests.support.rosbag_writer import (
    Event,
    bag_map,
    simulate_opencv,
    traverse_events,
    typestore,
    write_bag,
)

TINY = (
    "rover.mast_width_px=64", "rover.mast_height_px=48", "rover.haz_width_px=64",
    "rover.haz_height_px=48", "scenario.target_range_m=2.0", "scenario.base_placement_moves=1",
    "scenario.panorama_offset_px=[4.0, 2.0]",
)  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_opencv(tmp_path_factory.mktemp("rosbag_bad") / "tiny", TINY)


@pytest.fixture(scope="module")
def events(tiny: Path) -> list[Event]:
    return traverse_events(tiny, "ros2")


def _import(
    tiny: Path, events: list[Event], tmp: Path, *, skip_bad: bool = False,
    edit_map: Callable[[dict[str, Any]], None] | None = None,
) -> RosbagImport:  # fmt: skip
    bag = write_bag(events, tmp / "bag", "ros2")
    doc = bag_map(tiny)
    if edit_map is not None:
        edit_map(doc)
    (tmp / "map.yaml").write_text(yaml.safe_dump(doc))
    return import_rosbag(tmp / "out", [bag], bag_map=tmp / "map.yaml", skip_bad=skip_bad)


def _nothing_written(tmp: Path) -> None:
    assert not (tmp / "out").exists()
    assert [p.name for p in tmp.iterdir() if p.name.startswith(".")] == []


def _images(events: list[Event], topic: str) -> list[int]:
    return [i for i, e in enumerate(events) if e.topic == topic]


def _replace(events: list[Event], i: int, **changes: Any) -> list[Event]:
    out = list(events)
    out[i] = dataclasses.replace(events[i], msg=dataclasses.replace(events[i].msg, **changes))
    return out


def test_good_bag_imports(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    result = _import(tiny, events, tmp_path)
    ref = open_traverse(tiny)
    assert (result.n_frames, result.n_captures) == (len({c.frame for c in ref.captures}), 8)
    assert [c.stage for c in open_traverse(result.path).captures] == [c.stage for c in ref.captures]


def test_missing_pose_topic_is_refused_even_with_skip_bad(
    tiny: Path, events: list[Event], tmp_path: Path
) -> None:
    bad = [e for e in events if e.topic != "/odom"]
    for skip in (False, True):
        with pytest.raises(DatasetError, match=r"^bag: topic /odom \(pose, from .*map\.yaml\): "
                           r"not in the bags \(topics: "):  # fmt: skip
            _import(tiny, bad, tmp_path / str(skip), skip_bad=skip)
        _nothing_written(tmp_path / str(skip))


def test_missing_camera_topic(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    bad = [e for e in events if e.topic != "/hazcam_front_right/image_raw"]
    with pytest.raises(DatasetError, match=r"topic /hazcam_front_right/image_raw "
                       r"\(hazcam_front_right images, from .*\): not in the bags"):  # fmt: skip
        _import(tiny, bad, tmp_path / "a")
    _nothing_written(tmp_path / "a")
    result = _import(tiny, bad, tmp_path / "b", skip_bad=True)
    tr = open_traverse(result.path)
    assert "hazcam_front_right" not in tr.rig.cameras and "hazcam_front" not in tr.rig.stereo_pairs
    assert result.affected == ("every frame: no camera hazcam_front_right (its topics are "
                               "missing or bad)",)  # fmt: skip


def test_out_of_order_stamp(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    topic = "/hazcam_front_left/image_raw"
    i = _images(events, topic)[1]
    early = events[_images(events, topic)[0]].msg.header
    bad = _replace(events, i, header=dataclasses.replace(
        early, stamp=dataclasses.replace(early.stamp, sec=early.stamp.sec - 1)))  # fmt: skip
    with pytest.raises(DatasetError, match=r"^bag: topic /hazcam_front_left/image_raw: message "
                       r"1: header stamp 61\.000000000 s is before the previous one's "
                       r"\(62\.000000000 s\): out-of-order stamps$"):  # fmt: skip
        _import(tiny, bad, tmp_path / "a")
    _nothing_written(tmp_path / "a")
    result = _import(tiny, bad, tmp_path / "b", skip_bad=True)
    assert len(result.skipped) == 1 and "out-of-order" in result.skipped[0]
    assert len(result.affected) == 1
    assert result.affected[0].startswith("frame 3: no hazcam_front_left image (bag: topic /haz")
    tr = open_traverse(result.path)
    assert [c.camera for c in tr.captures if c.frame == 3] == ["hazcam_front_right"]


def test_unknown_encoding(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    i = _images(events, "/mast_right/image_raw")[1]
    bad = _replace(events, i, encoding="yuv422")
    with pytest.raises(DatasetError, match=r"^bag: topic /mast_right/image_raw: message 1: "
                       r"encoding 'yuv422': expected mono8, mono16"):  # fmt: skip
        _import(tiny, bad, tmp_path / "a")
    _nothing_written(tmp_path / "a")
    result = _import(tiny, bad, tmp_path / "b", skip_bad=True)
    assert result.affected[0].startswith("frame 1: no mast_right image")


def test_image_of_the_wrong_size(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    i = _images(events, "/hazcam_front_left/image_raw")[0]
    msg = events[i].msg
    rows = np.asarray(msg.data).reshape(msg.height, msg.step)[:40]
    bad = _replace(events, i, height=40, data=np.ascontiguousarray(rows).reshape(-1))
    with pytest.raises(DatasetError, match=r"^bag: topic /hazcam_front_left/image_raw: "
                       r"message 0: image 64x40 px, its CameraInfo says 64x48$"):  # fmt: skip
        _import(tiny, bad, tmp_path / "a")
    _nothing_written(tmp_path / "a")
    result = _import(tiny, bad, tmp_path / "b", skip_bad=True)
    frame = next(c.frame for c in open_traverse(tiny).captures if c.camera.startswith("haz"))
    assert result.affected[0].startswith(f"frame {frame}: no hazcam_front_left image")


def test_data_shorter_than_the_header_says(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    i = _images(events, "/mast_left/image_raw")[0]
    bad = _replace(events, i, data=np.asarray(events[i].msg.data)[:-10])
    with pytest.raises(DatasetError, match=r"message 0: mono16 64x48, step 128: expected 48 rows"):
        _import(tiny, bad, tmp_path)


def test_wrong_joint_axis(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["mast"]["tilt"]["axis"] = [0.0, 0.0, 1.0]

    with pytest.raises(DatasetError, match=r"transforms\[1\] \(mast_pan_link -> mast_tilt_link\)"
                       r": disagrees with joint mast_tilt_joint = .* about axis \[0\.0, 0\.0, "
                       r"1\.0\]"):  # fmt: skip
        _import(tiny, events, tmp_path, edit_map=edit)
    _nothing_written(tmp_path)


def test_world_frame_mismatch(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["world_frame"] = "map"

    with pytest.raises(DatasetError, match=r"^bag: topic /odom: message 0: header.frame_id "
                       r"'odom': expected the world 'map'$"):  # fmt: skip
        _import(tiny, events, tmp_path, edit_map=edit)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(camera=1), r"map\.yaml: camera: unknown key \(known: arm_base, "),
        (lambda d: d.pop("mast"), r"map\.yaml: mast: missing key$"),
        (
            lambda d: d.update(stages={0: "parking"}),
            r"map\.yaml: stages\.0: expected one of panorama, approach, handoff, base_placement, "
            r"got 'parking'",
        ),
        (
            lambda d: d["cameras"]["mast_left"].update(bits=17),
            r"map\.yaml: cameras\.mast_left\.bits: expected an integer 1\.\.16, got 17",
        ),
        (
            lambda d: d.update(stereo_pairs={"mast": ["mast_left", "nav"]}),
            r"map\.yaml: stereo_pairs\.mast: expected \[left, right\] of ",
        ),
        (
            lambda d: d["mast"]["pan"].update(axis=[0, 0]),
            r"map\.yaml: mast\.pan\.axis: expected 3 finite numbers, got \[0, 0\]",
        ),
        (
            lambda d: d["pairing"].update(tolerance_s=-1),
            r"map\.yaml: pairing\.tolerance_s: expected a finite number >= 0, got -1",
        ),
    ],
)
def test_bad_map(tiny: Path, events: list[Event], tmp_path: Path, edit: Any, message: str) -> None:
    with pytest.raises(DatasetError, match=message):
        _import(tiny, events, tmp_path, edit_map=edit)
    _nothing_written(tmp_path)


def test_not_a_bag(tiny: Path, tmp_path: Path) -> None:
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(bag_map(tiny)))
    (tmp_path / "x.bag").write_text("not a bag\n")
    with pytest.raises(DatasetError, match=r"x\.bag: cannot be read as ROS bags"):
        import_rosbag(tmp_path / "out", [tmp_path / "x.bag"], bag_map=tmp_path / "map.yaml")
    _nothing_written(tmp_path)


def test_cli_bad_input_exits_2(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    bag = write_bag([e for e in events if e.topic != "/joint_states"], tmp_path / "bag", "ros2")
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(bag_map(tiny)))
    res = CliRunner().invoke(cli, ["import", "rosbag", str(tmp_path / "out"), str(bag),
                                   "--map", str(tmp_path / "map.yaml")])  # fmt: skip
    assert res.exit_code == 2
    assert res.output.startswith("error: bag: topic /joint_states (mast joints, from ")
    assert res.output.count("\n") == 1
    _nothing_written(tmp_path)


def test_stops_from_a_topic_and_stages_from_the_map(
    tiny: Path, events: list[Event], tmp_path: Path
) -> None:
    ts = typestore("ros2")
    ref = open_traverse(tiny)
    stop_events = []
    for stop in sorted({c.stop for c in ref.captures}):
        t = max(0, min(c.time_ns for c in ref.captures if c.stop == stop) - 1_000_000_000)
        msg = ts.types["std_msgs/msg/UInt32"](data=100 + 2 * stop)
        stop_events.append(Event("/stop", "std_msgs/msg/UInt32", t, msg))
    del ts

    def edit(doc: dict[str, Any]) -> None:
        doc["stops"] = {"topic": "/stop"}
        doc["stages"] = {0: "panorama", 1: "approach", 2: "handoff"}  # 3: still handoff

    with pytest.raises(DatasetError, match=r"topic /stop: no stop index at or before frame 0"):
        _import(tiny, events + stop_events[1:], tmp_path / "a", edit_map=edit)
    result = _import(tiny, sorted(events + stop_events, key=lambda e: e.t_ns), tmp_path / "b",
                     edit_map=edit)  # fmt: skip
    got = open_traverse(result.path).captures
    assert [c.stop for c in got] == [c.stop for c in ref.captures]
    want = {0: "panorama", 1: "approach", 2: "handoff", 3: "handoff"}
    assert [c.stage for c in got] == [want[c.frame] for c in ref.captures]


def test_a_changed_camera_info_gives_per_capture_models(
    tiny: Path, events: list[Event], tmp_path: Path
) -> None:
    i = _images(events, "/hazcam_front_left/camera_info")[1]
    k = np.array(events[i].msg.k, dtype=float)
    k[0] *= 1.01  # the focal length changes (a refocus, a new calibration)
    result = _import(tiny, _replace(events, i, k=k), tmp_path)
    tr = open_traverse(result.path)
    with_model = [(c.frame, c.camera) for c in tr.captures if c.model is not None]
    assert with_model == [(3, "hazcam_front_left")]
    cap = next(c for c in tr.captures if c.model is not None)
    model: Any = tr.camera_model(cap)
    assert model.fx == pytest.approx(k[0], rel=1e-15) and model.frame == "rover"
    first: Any = tr.rig.cameras["hazcam_front_left"]
    assert first.fx == pytest.approx(k[0] / 1.01, rel=1e-15)


def test_two_bags_read_together(tiny: Path, events: list[Event], tmp_path: Path) -> None:
    images = [e for e in events if "image_raw" in e.topic or "camera_info" in e.topic]
    rest = [e for e in events if e not in images]
    bags = [write_bag(images, tmp_path / "cams", "ros2"), write_bag(rest, tmp_path / "nav", "ros2")]
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(bag_map(tiny)))
    result = import_rosbag(tmp_path / "out", bags, bag_map=tmp_path / "map.yaml")
    one = _import(tiny, events, tmp_path / "one")
    a, b = open_traverse(result.path), open_traverse(one.path)
    assert [(c.frame, c.camera, c.stop, c.stage) for c in a.captures] == [
        (c.frame, c.camera, c.stop, c.stage) for c in b.captures
    ]


def test_cli_skip_bad_lists_what_it_left_out(
    tiny: Path, events: list[Event], tmp_path: Path
) -> None:
    bad = _replace(events, _images(events, "/mast_right/image_raw")[1], encoding="yuv422")
    bag = write_bag(bad, tmp_path / "bag", "ros2")
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(bag_map(tiny)))
    res = CliRunner().invoke(cli, ["import", "rosbag", str(tmp_path / "out"), str(bag),
                                   "--map", str(tmp_path / "map.yaml"), "--skip-bad"])  # fmt: skip
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0] == f"wrote {tmp_path / 'out'}: 4 frames, 7 images from 1 bag"
    assert lines[1].startswith("skipped: bag: topic /mast_right/image_raw: message 1: encoding")
    assert lines[2].startswith("affected: frame 1: no mast_right image (bag: topic /mast_right")
