"""A contact sheet: thumbnails of a traverse's images with the true target marked.

The marker is green where the target is visible, orange where it is occluded; images where it is
outside the field of view carry no marker. Each thumbnail is labelled with its frame, stop, stage
and camera.

Each image is shown through :func:`~rovertrack.evaluation.display.display_stretch` (a percentile
stretch, then a gamma to a mid-grey median), so a dim 12-bit flight product fills the range.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.evaluation.display import display_stretch

__all__ = ["contact_sheet", "display_stretch", "select_captures"]  # the stretch re-exported

_GREEN = (60, 220, 60)  # BGR
_ORANGE = (0, 150, 255)
_WHITE = (255, 255, 255)


def select_captures(captures: Sequence[Any], left_cameras: set[str], max_images: int) -> list[Any]:
    """Left-camera captures, every stage kept, approach frames thinned to fit ``max_images``."""
    left = [c for c in captures if c.camera in left_cameras]
    keep = [c for c in left if c.stage != "approach"]
    approach = [c for c in left if c.stage == "approach"]
    room = max(max_images - len(keep), 0)
    if room and approach:
        idx = np.unique(np.linspace(0, len(approach) - 1, min(room, len(approach))).round())
        keep += [approach[int(i)] for i in idx]
    return sorted(keep, key=lambda c: (c.frame, c.camera))[:max_images]


def _thumb(image: NDArray[Any], size: int) -> NDArray[np.uint8]:
    import cv2

    grey = display_stretch(image)
    h, w = grey.shape
    scale = size / max(h, w)
    small = cv2.resize(grey, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    return np.asarray(cv2.cvtColor(small, cv2.COLOR_GRAY2BGR), dtype=np.uint8)


def contact_sheet(
    traverse: Any,
    *,
    columns: int = 6,
    thumb_px: int = 256,
    max_images: int = 24,
) -> NDArray[np.uint8]:
    """The contact sheet of an open traverse as a BGR image ``(H, W, 3)`` of uint8.

    Parameters
    ----------
    traverse : rovertrack.datasets.Traverse
    columns : int
        Thumbnails per row (at most; fewer images make one shorter row).
    thumb_px : int
        Size of the longer side of a thumbnail, pixels.
    max_images : int
        Most thumbnails: the left image of every stereo pair at every non-approach stage, and
        approach frames evenly thinned.
    """
    import cv2

    lefts = {left for left, _ in traverse.rig.stereo_pairs.values()} or set(traverse.rig.cameras)
    chosen = select_captures(traverse.captures, lefts, max_images)
    cells: list[NDArray[np.uint8]] = []
    for cap in chosen:
        img = traverse.image(cap)
        th = _thumb(img, thumb_px)
        scale = th.shape[1] / img.shape[1]
        if cap.target_pixel_true is not None and cap.target_visibility in ("visible", "occluded"):
            u, v = (np.asarray(cap.target_pixel_true) + 0.5) * scale - 0.5
            colour = _GREEN if cap.target_visibility == "visible" else _ORANGE
            centre = (round(float(u)), round(float(v)))
            cv2.circle(th, centre, max(thumb_px // 24, 4), colour, 2, cv2.LINE_AA)
            cv2.drawMarker(th, centre, colour, cv2.MARKER_CROSS, max(thumb_px // 40, 3), 1)
        label = f"{cap.frame} s{cap.stop} {cap.stage} {cap.camera}"
        cv2.putText(th, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(th, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, _WHITE, 1, cv2.LINE_AA)
        canvas = np.zeros((thumb_px, thumb_px, 3), dtype=np.uint8)
        canvas[: th.shape[0], : th.shape[1]] = th
        cells.append(canvas)
    if not cells:
        return np.zeros((thumb_px, thumb_px, 3), dtype=np.uint8)
    columns = min(columns, len(cells))
    rows = -(-len(cells) // columns)
    gap = 4
    sheet = np.full(
        (rows * (thumb_px + gap) - gap, columns * (thumb_px + gap) - gap, 3), 32, dtype=np.uint8
    )
    for i, cell in enumerate(cells):
        r, c = divmod(i, columns)
        y, x = r * (thumb_px + gap), c * (thumb_px + gap)
        sheet[y : y + thumb_px, x : x + thumb_px] = cell
    return sheet
