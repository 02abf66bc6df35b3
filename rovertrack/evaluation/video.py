"""The overlay video of a run: H.264 MP4, mast and body views side by side.

:func:`write_video` reads the saved ``frames.csv`` rows and overlay PNGs of each traverse of a
run (never re-runs tracking) and writes one video frame per row: the left pane shows the latest
mast-camera overlay, the right pane the latest body-camera overlay (the pane of the row's own
camera framed in its status colour, the other dimmed), under a header with the traverse, frame,
camera and status. Frames go to ffmpeg through ``imageio_ffmpeg.write_frames`` (libx264,
yuv420p, ``+faststart``: it plays in browsers; OpenCV's VideoWriter gives no H.264 here). Sizes
are multiples of 16. The file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import DatasetError
from rovertrack.evaluation.overlays import STATUS_COLOURS
from rovertrack.evaluation.report import run_folders
from rovertrack.fileio import atomic_output
from rovertrack.results.frames import read_frames

__all__ = ["VideoSummary", "compose_frame", "write_video"]

_HEADER_PX = 64


@dataclass(frozen=True)
class VideoSummary:
    """What :func:`write_video` wrote: the path, frames, size (px) and duration (s)."""

    path: Path
    frames: int
    width: int
    height: int
    seconds: float


def _fit(image: NDArray[np.uint8], pane: int) -> NDArray[np.uint8]:
    """``image`` scaled into a ``pane x pane`` black square, centred."""
    import cv2

    h, w = image.shape[:2]
    s = pane / max(h, w)
    nw, nh = max(1, round(w * s)), max(1, round(h * s))
    small = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
    out = np.zeros((pane, pane, 3), dtype=np.uint8)
    y, x = (pane - nh) // 2, (pane - nw) // 2
    out[y : y + nh, x : x + nw] = small
    return out


def _text(
    img: NDArray[np.uint8], text: str, org: tuple[int, int], colour: Any, size: float
) -> None:
    import cv2

    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, size, colour, 1, cv2.LINE_AA)


def compose_frame(
    row: dict[str, Any],
    traverse: str,
    mast: NDArray[np.uint8] | None,
    body: NDArray[np.uint8] | None,
    *,
    pane_px: int = 512,
) -> NDArray[np.uint8]:
    """One video frame (BGR, ``(64 + pane_px, 2 * pane_px, 3)``) for a ``frames.csv`` row.

    ``mast`` / ``body`` are the latest overlays of each side (None: none yet).
    """
    is_mast = str(row["camera"]).startswith("mast")
    colour = STATUS_COLOURS.get(str(row["status"]), (255, 255, 255))
    frame = np.zeros((_HEADER_PX + pane_px, 2 * pane_px, 3), dtype=np.uint8)
    for k, (img, label, current) in enumerate(
        ((mast, "mast camera", is_mast), (body, "body camera", not is_mast))
    ):
        x0 = k * pane_px
        if img is None:
            pane = np.zeros((pane_px, pane_px, 3), dtype=np.uint8)
            _text(pane, f"no {label} image yet", (20, pane_px // 2), (200, 200, 200), 0.7)
        else:
            pane = _fit(img, pane_px)
            if not current:
                pane = (pane.astype(np.float32) * 0.5).astype(np.uint8)
        if current:
            pane[:4], pane[-4:], pane[:, :4], pane[:, -4:] = colour, colour, colour, colour
        frame[_HEADER_PX:, x0 : x0 + pane_px] = pane
    head = f"{traverse}   frame {row['frame']}   {row['camera']}   {row['stage']}"
    _text(frame, head, (10, 26), (255, 255, 255), 0.7)
    status = str(row["status"]) + (f": {row['reason']}" if row["reason"] else "")
    _text(frame, status[: 2 * pane_px // 10], (10, 54), colour, 0.6)
    return frame


def _overlay(folder: Path, row: dict[str, Any], pane_px: int) -> NDArray[np.uint8]:
    from rovertrack.datasets.images import read_picture

    img = read_picture(folder / str(row["overlay"]))
    if img is not None:
        return np.asarray(img, dtype=np.uint8)
    blank = np.zeros((pane_px, pane_px, 3), dtype=np.uint8)
    _text(blank, f"overlay missing: {row['overlay']}", (10, pane_px // 2), (60, 60, 255), 0.5)
    return blank


def write_video(
    run_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    traverses: Sequence[str] | None = None,
    fps: float = 4.0,
    pane_px: int = 512,
) -> VideoSummary:
    """Write the overlay video of a run (see the module docstring).

    Parameters
    ----------
    run_dir : path
        A ``rovertrack run`` output or one traverse's folder
        (:func:`~rovertrack.evaluation.report.run_folders`).
    out : path
        The ``.mp4`` to write.
    traverses : sequence of str, optional
        Names of the traverses to include, in the run's order (default: all).
    fps : float
        Video frames (images) per second.
    pane_px : int
        Size of each view; a multiple of 16.

    Raises
    ------
    DatasetError
        No run outputs, an unknown traverse name, no rows, or a bad ``pane_px``.
    """
    import imageio_ffmpeg  # type: ignore[import-untyped]

    if pane_px < 64 or pane_px % 16:
        msg = f"pane_px: expected a multiple of 16 of at least 64, got {pane_px}"
        raise DatasetError(msg)
    folders = run_folders(run_dir)
    if traverses is not None:
        known = [n for n, _ in folders]
        unknown = [t for t in traverses if t not in known]
        if unknown:
            msg = f"traverse: {', '.join(unknown)} not in {run_dir} (it has {', '.join(known)})"
            raise DatasetError(msg)
        folders = [(n, f) for n, f in folders if n in traverses]
    plan = [(n, f, read_frames(f)) for n, f in folders if (f / "frames.csv").is_file()]
    total = sum(len(rows) for _, _, rows in plan)
    if total == 0:
        msg = f"{run_dir}: no frames.csv rows to make a video of"
        raise DatasetError(msg)
    target = Path(out)
    size = (2 * pane_px, _HEADER_PX + pane_px)
    # ffmpeg writes a temporary file beside the target, renamed when complete; an OS error
    # (a read-only folder, a full disk) is an OutputError naming the target.
    with atomic_output(target, suffix=".mp4", make_parents=True) as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            size,
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            fps=fps,
            codec="libx264",
            macro_block_size=16,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )
        try:
            writer.send(None)
            for name, folder, rows in plan:
                last: dict[bool, NDArray[np.uint8] | None] = {True: None, False: None}
                for row in rows:
                    is_mast = str(row["camera"]).startswith("mast")
                    last[is_mast] = _overlay(folder, row, pane_px)
                    bgr = compose_frame(row, name, last[True], last[False], pane_px=pane_px)
                    writer.send(np.ascontiguousarray(bgr[:, :, ::-1]).tobytes())
        finally:
            writer.close()
    return VideoSummary(target, total, size[0], size[1], total / fps)
