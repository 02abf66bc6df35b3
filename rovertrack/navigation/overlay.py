"""A picture of one stop's navigation: the map, the rover, every arc, the chosen and the driven.

Forward (map x) is up, right (map y) is right. Traversable cells shade from red-orange (poor)
to green (good), obstacles are red, unknown cells grey; the rover's footprint is a white circle
at the origin; refused arcs are dark red, the other candidates thin white, the chosen arc
thick cyan, the arc driven (through the next stop) thick magenta; the goal is a yellow cross.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rovertrack.navigation.arcs import arc_poses
from rovertrack.navigation.grid import OBSTACLE, UNKNOWN
from rovertrack.navigation.run import StopNavigation

__all__ = ["navigation_overlay"]

_GREY = (110, 110, 110)
_RED = (0, 0, 200)
_CHOSEN = (255, 255, 0)  # BGR cyan
_DRIVEN = (255, 0, 255)
_REFUSED = (0, 0, 110)


def navigation_overlay(nav: StopNavigation, *, px_per_cell: int = 8) -> NDArray[np.uint8]:
    """The stop's map as a BGR image ``(H, W, 3)`` of uint8 (see the module docstring).

    A stop without a map gets a grey picture saying why.
    """
    import cv2

    if px_per_cell < 2:
        msg = f"px_per_cell: expected an integer >= 2, got {px_per_cell}"
        raise ValueError(msg)
    if nav.grid is None:
        img = np.full((200, 400, 3), 60, np.uint8)
        text = f"stop {nav.stop}: {nav.status} {nav.reason}"
        cv2.putText(img, text, (8, 100), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        return img
    g = nav.grid
    p = g.params
    nx, ny = p.shape
    good = np.nan_to_num(g.goodness, nan=0.0)
    cells = np.zeros((nx, ny, 3), np.uint8)
    cells[..., 0] = 0
    cells[..., 1] = np.round(80 + 175 * good).astype(np.uint8)
    cells[..., 2] = np.round(230 * (1.0 - good)).astype(np.uint8)
    cells[g.state == OBSTACLE] = _RED
    cells[g.state == UNKNOWN] = _GREY
    # Row 0 of the picture is the far edge (largest x); column 0 is the left edge (smallest y).
    img = np.ascontiguousarray(
        np.repeat(np.repeat(cells[::-1], px_per_cell, axis=0), px_per_cell, axis=1)
    )
    s = px_per_cell / p.cell_m

    def to_px(xy: NDArray[np.float64]) -> NDArray[np.int32]:
        u = (xy[..., 1] - p.y_range_m[0]) * s
        v = (p.x_range_m[1] - xy[..., 0]) * s
        return np.round(np.stack([u, v], -1)).astype(np.int32)

    origin = to_px(np.zeros(2))
    radius = round(p.footprint_radius_m * s)
    cv2.circle(img, (int(origin[0]), int(origin[1])), radius, (255, 255, 255), 1, cv2.LINE_AA)
    c = nav.choice
    if c is not None:
        order = np.argsort(c.refused == "")  # refused first, under the others
        for i in order:
            t = np.linspace(0.0, c.lengths_m[i], 24)
            q = to_px(arc_poses(c.curvatures[i], t)[:, :2])
            colour = _REFUSED if c.refused[i] else (230, 230, 230)
            cv2.polylines(img, [q.reshape(-1, 1, 2)], False, colour, 1, cv2.LINE_AA)
        if c.ok:
            t = np.linspace(0.0, c.length_m, 48)
            q = to_px(arc_poses(c.curvature, t)[:, :2])
            cv2.polylines(img, [q.reshape(-1, 1, 2)], False, _CHOSEN, 3, cv2.LINE_AA)
    if math.isfinite(nav.driven_length_m) and nav.driven_length_m > 0:
        t = np.linspace(0.0, nav.driven_length_m, 48)
        q = to_px(arc_poses(nav.driven_curvature, t)[:, :2])
        cv2.polylines(img, [q.reshape(-1, 1, 2)], False, _DRIVEN, 2, cv2.LINE_AA)
    gx = to_px(
        np.clip(nav.goal_xy, [p.x_range_m[0], p.y_range_m[0]], [p.x_range_m[1], p.y_range_m[1]])
    )
    cv2.drawMarker(img, (int(gx[0]), int(gx[1])), (0, 255, 255), cv2.MARKER_CROSS, 14, 2)
    band = np.full((36, img.shape[1], 3), 30, np.uint8)
    chosen = (
        f"chosen k={c.curvature:+.2f}/m L={c.length_m:.1f}m"
        if c is not None and c.ok
        else f"{nav.status} {nav.reason}"
    )
    driven = (
        f"driven k={nav.driven_curvature:+.2f}/m L={nav.driven_length_m:.1f}m"
        if math.isfinite(nav.driven_length_m)
        else "last stop"
    )
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(
        band,
        f"stop {nav.stop} ({nav.stage})  {chosen}",
        (6, 14),
        font,
        0.4,
        _CHOSEN,
        1,
        cv2.LINE_AA,
    )
    cv2.putText(
        band, f"{driven}  unknown {g.n_unknown} cells", (6, 30), font, 0.4, _DRIVEN, 1, cv2.LINE_AA
    )
    out: NDArray[np.uint8] = np.concatenate([band, img], axis=0)
    return out
