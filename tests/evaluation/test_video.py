"""Tests of rovertrack.evaluation.video: an H.264 file with one frame per image."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

from rovertrack.errors import DatasetError
from rovertrack.evaluation.video import compose_frame, write_video
from rovertrack.results.frames import read_frames


def test_video_is_h264_with_one_frame_per_row(small_run: Path, tmp_path: Path) -> None:
    rows = read_frames(small_run / "small")
    res = write_video(small_run, tmp_path / "v.mp4", fps=5.0, pane_px=256)
    assert res.frames == len(rows) == 8 and (res.width, res.height) == (512, 320)
    with av.open(str(res.path)) as f:
        stream = f.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        frames = list(f.decode(stream))
    assert len(frames) == len(rows)
    assert (frames[0].width, frames[0].height) == (512, 320)
    assert not list(tmp_path.glob(".*"))  # the temporary file is gone


def test_composed_frame_puts_mast_left_and_body_right() -> None:
    mast = np.full((100, 100, 3), 200, np.uint8)
    body = np.full((50, 100, 3), 90, np.uint8)
    row = {"frame": 3, "camera": "hazcam_front_left", "stage": "handoff", "status": "tracked",
           "reason": ""}  # fmt: skip
    f = compose_frame(row, "t", mast, body, pane_px=128)
    assert f.shape == (64 + 128, 256, 3)
    assert f[64 + 64, 64, 0] == 100  # the other side's pane is dimmed
    assert f[64 + 64, 128 + 64, 0] == 90  # the current one is not
    none = compose_frame(row, "t", None, body, pane_px=128)
    assert none[64 + 64, 64].max() < 255


def test_bad_requests(small_run: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not in"):
        write_video(small_run, tmp_path / "v.mp4", traverses=["nope"])
    with pytest.raises(DatasetError, match="pane_px"):
        write_video(small_run, tmp_path / "v.mp4", pane_px=100)
    with pytest.raises(DatasetError, match="expected a rovertrack run output"):
        write_video(tmp_path, tmp_path / "v.mp4")
