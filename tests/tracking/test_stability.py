"""Tracking is continuous in its inputs: rounding-level changes give rounding-level answers.

The case that was not: with two template sizes ending "ok", both are exactly as near their
median (its midpoint), so float rounding chose whose warp and ZNCC were reported
(:func:`rovertrack.tracking.tracker.median_answer`). On the small traverse with OpenCV cameras
that is the last base-placement image (frame 7): a hazcam rotation changed by 2e-16 rad gave
ZNCC 0.954 instead of 0.918 and a warp 0.03 apart, for the same pixel.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from rovertrack.datasets import open_traverse
from rovertrack.errors import ShapeError
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run import track_traverse
from rovertrack.tracking.tracker import median_answer
from tests.support.rosbag_writer import simulate_opencv


def _rotvec(w: np.ndarray) -> np.ndarray:
    """Rodrigues' rotation matrix of the rotation vector ``w`` (rad)."""
    a = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]) / a
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def _rotate_hazcams(src: Path, dst: Path, w: np.ndarray) -> Path:
    """``src`` copied to ``dst`` with every hazcam frame turned by ``w``."""
    shutil.copytree(src, dst)
    doc = yaml.safe_load((src / "traverse.yaml").read_text())
    for name, frame in doc["rover"]["frames"].items():
        if name.startswith("hazcam"):
            T = np.array(frame["T_parent_from_child"], dtype=np.float64)
            T[:3, :3] = T[:3, :3] @ _rotvec(w)
            frame["T_parent_from_child"] = T.tolist()
    (dst / "traverse.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return dst


@pytest.fixture(scope="module")
def opencv_small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_opencv(tmp_path_factory.mktemp("stability") / "small")


def _body(results: list[TrackResult]) -> list[TrackResult]:
    return [r for r in results if r.camera.startswith("hazcam")]


def test_median_answer_two_sizes_pick_the_largest_whatever_the_rounding() -> None:
    rng = np.random.default_rng(0)
    base = np.array([[90.3675, 110.6422], [90.3852, 110.6444]])
    for _ in range(200):
        pixels = base + rng.uniform(-1e-12, 1e-12, base.shape)
        i, med = median_answer(pixels)
        assert i == 1
        np.testing.assert_allclose(med, pixels.mean(axis=0), atol=1e-12)


def test_median_answer_ground_truth() -> None:
    # The middle answer in both coordinates is the median and is chosen, whatever its size.
    i, med = median_answer([[10.0, 5.0], [10.2, 5.1], [11.0, 4.0]])
    assert i == 1 and med.tolist() == [10.2, 5.0]
    assert median_answer([[3.0, 4.0]])[0] == 0
    # Four answers: the one clearly nearest to the per-coordinate median wins.
    i, med = median_answer([[0.0, 0.0], [1.0, 1.0], [1.1, 1.1], [5.0, 5.0]])
    assert med.tolist() == [1.05, 1.05] and i == 2


@pytest.mark.parametrize(
    "pixels", [np.zeros((0, 2)), np.zeros((3,)), np.zeros((2, 3)), [[1.0, np.nan]]]
)
def test_median_answer_bad_input(pixels: object) -> None:
    with pytest.raises(ShapeError, match=r"pixels: expected a non-empty \(n, 2\) array"):
        median_answer(pixels)  # type: ignore[arg-type]


def test_rounding_level_change_of_a_camera_changes_nothing(
    opencv_small: Path, tmp_path: Path
) -> None:
    """A 1e-12 rad turn of the hazcams moves the tracked pixels by < 1e-6 px and changes the
    scores and warps by < 1e-6 (it moved the reported ZNCC by 0.036 at frame 7 before)."""
    ref = _body(track_traverse(open_traverse(opencv_small)))
    turned = _rotate_hazcams(opencv_small, tmp_path / "turned", np.array([1.0, 0.7, -0.3]) * 1e-12)
    got = _body(track_traverse(open_traverse(turned)))
    assert len(ref) == len(got) == 3
    # The case that used to break: two sizes "ok", combined by the median.
    assert "low_ncc_verified" in ref[-1].reason
    for a, b in zip(ref, got, strict=True):
        assert (a.frame, a.status, a.reason) == (b.frame, b.status, b.reason)
        for k in ("pixel", "warp", "ncc_score", "lk_zncc"):  # px; scores; NaN where none
            x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-6, err_msg=f"frame {a.frame} {k}")
