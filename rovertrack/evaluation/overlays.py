"""One overlay per image: what the tracker was told, what it found, and the truth.

:func:`draw_overlay` draws on the image (shown through
:func:`~rovertrack.evaluation.display.display_stretch`, the contact sheet's: a percentile
stretch and a gamma to a mid-grey median, so a dim 12-bit product is not black), from one
``frames.csv`` row
(:mod:`rovertrack.results.frames`):

* yellow: the predicted pixel (a cross), the search window around it (the tracker's
  ``search_half_size``) and, when the row carries the prediction covariance (columns
  ``pred_cov_uu``, ``pred_cov_uv``, ``pred_cov_vv``, px^2), its 95 % ellipse;
* magenta: the coarse NCC peak;
* cyan (tracked), orange (fallback): the final warped template outline, the square
  ``[-h, h]^2`` (``h = template_half_px``) through the 2x3 warp, and the answer (a small circle);
* green: the true target pixel, when known;
* text: frame, camera, stage and stop; status and reason; error against the truth and score.

An image that could not be read gets a dark grey placeholder of the camera's size with the
reason (it names the file). Images smaller than 512 px are drawn enlarged by an integer factor
so that the text stays legible; coordinates are mapped as ``(u + 0.5) * s - 0.5``.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.evaluation.display import display_stretch

__all__ = ["STATUS_COLOURS", "draw_overlay"]

_YELLOW, _MAGENTA, _GREEN = (0, 220, 255), (255, 0, 255), (60, 220, 60)  # BGR
_CYAN, _ORANGE, _RED, _WHITE = (255, 220, 0), (0, 150, 255), (60, 60, 255), (255, 255, 255)
#: Colour (BGR) of each status in overlays and videos.
STATUS_COLOURS: dict[str, tuple[int, int, int]] = {
    "tracked": _CYAN,
    "fallback": _ORANGE,
    "lost": _RED,
    "missing_image": _RED,
}
_SHIFT = 4  # cv2 drawing with sub-pixel coordinates: 4 fractional bits
_N95 = math.sqrt(-2.0 * math.log(0.05))  # Mahalanobis radius of the 95 % ellipse in 2D


def _fixed(uv: NDArray[np.float64], s: int) -> tuple[int, int]:
    p = ((uv + 0.5) * s - 0.5) * (1 << _SHIFT)
    return (round(float(p[0])), round(float(p[1])))


def _f(row: Mapping[str, Any], key: str) -> float:
    try:
        return float(row.get(key, math.nan))
    except (TypeError, ValueError):
        return math.nan


def _pair(row: Mapping[str, Any], a: str, b: str) -> NDArray[np.float64]:
    return np.array([_f(row, a), _f(row, b)], dtype=np.float64)


def draw_overlay(
    image: NDArray[Any] | None,
    row: Mapping[str, Any],
    *,
    shape: tuple[int, int] | None = None,
    min_size_px: int = 512,
) -> NDArray[np.uint8]:
    """The overlay of one ``frames.csv`` row as a BGR image ``(H, W, 3)`` of uint8.

    Parameters
    ----------
    image : (h, w) ndarray or None
        The image the row answers (float in [0, 1] or integers); None when it could not be
        read (the row's status is then ``missing_image``).
    row : mapping
        Typed ``frames.csv`` row (:func:`rovertrack.results.frames.read_frames`).
    shape : (h, w), optional
        Size of the placeholder when ``image`` is None (default 512x512).
    min_size_px : int
        Images whose longer side is shorter are enlarged by ``min_size_px // side``.
    """
    import cv2

    if image is None:
        h, w = shape if shape is not None else (512, 512)
        grey = np.full((h, w), 40, dtype=np.uint8)
    else:
        grey = display_stretch(image)
        h, w = grey.shape
    s = max(1, min_size_px // max(h, w))
    if s > 1:
        grey = np.asarray(
            cv2.resize(grey, (w * s, h * s), interpolation=cv2.INTER_NEAREST), dtype=np.uint8
        )
    canvas: NDArray[np.uint8] = np.ascontiguousarray(
        cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), dtype=np.uint8
    )
    status = str(row.get("status", ""))
    colour = STATUS_COLOURS.get(status, _WHITE)
    aa, lw = cv2.LINE_AA, max(2, round(max(canvas.shape[:2]) / 512))
    arm = 6 * s * (1 << _SHIFT)

    pred = _pair(row, "u_pred", "v_pred")
    if np.all(np.isfinite(pred)):
        half = _pair(row, "search_half_u", "search_half_v")
        if np.all(np.isfinite(half)):
            cv2.rectangle(
                canvas, _fixed(pred - half, s), _fixed(pred + half, s), _YELLOW, lw, aa, _SHIFT
            )
        cov = np.array(
            [
                [_f(row, "pred_cov_uu"), _f(row, "pred_cov_uv")],
                [_f(row, "pred_cov_uv"), _f(row, "pred_cov_vv")],
            ]
        )
        if np.all(np.isfinite(cov)):
            evals, evecs = np.linalg.eigh(cov)
            axes = _N95 * np.sqrt(np.maximum(evals, 0.0)) * s * (1 << _SHIFT)
            angle = math.degrees(math.atan2(evecs[1, 1], evecs[0, 1]))
            size = (round(float(axes[1])), round(float(axes[0])))
            cv2.ellipse(canvas, _fixed(pred, s), size, angle, 0, 360, _YELLOW, lw, aa, _SHIFT)
        c = _fixed(pred, s)
        cv2.line(canvas, (c[0] - arm, c[1]), (c[0] + arm, c[1]), _YELLOW, lw, aa, _SHIFT)
        cv2.line(canvas, (c[0], c[1] - arm), (c[0], c[1] + arm), _YELLOW, lw, aa, _SHIFT)

    ncc = _pair(row, "ncc_u", "ncc_v")
    if np.all(np.isfinite(ncc)):
        cv2.drawMarker(
            canvas,
            tuple(round(float(x)) for x in (ncc + 0.5) * s - 0.5),
            _MAGENTA,
            cv2.MARKER_TILTED_CROSS,
            10 * s,
            lw,
            aa,
        )

    warp = np.array([_f(row, f"warp_{i}{j}") for i in range(2) for j in range(3)]).reshape(2, 3)
    half_t = _f(row, "template_half_px")
    if np.all(np.isfinite(warp)) and math.isfinite(half_t) and status in ("tracked", "fallback"):
        square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * half_t
        corners = square @ warp[:, :2].T + warp[:, 2]
        pts = np.array([_fixed(p, s) for p in corners], dtype=np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [pts], True, colour, lw, aa, _SHIFT)

    truth = _pair(row, "u_true", "v_true")
    if np.all(np.isfinite(truth)):
        cv2.circle(canvas, _fixed(truth, s), 9 * s * (1 << _SHIFT), _GREEN, lw, aa, _SHIFT)
    answer = _pair(row, "u", "v")
    if np.all(np.isfinite(answer)):
        cv2.circle(canvas, _fixed(answer, s), 3 * s * (1 << _SHIFT), colour, -1, aa, _SHIFT)

    _caption(canvas, row, colour)
    return canvas


def _caption(
    canvas: NDArray[np.uint8], row: Mapping[str, Any], colour: tuple[int, int, int]
) -> None:
    """Frame, camera, status, reason and error as text at the top-left, on a dark band."""
    import cv2

    err, score = _f(row, "err_px"), _f(row, "score")
    line1 = (
        f"frame {row.get('frame', '?')}  {row.get('camera', '?')}  {row.get('stage', '')} "
        f"stop {row.get('stop', '?')}"
    )
    line2 = f"{row.get('status', '?')}" + (f": {row['reason']}" if row.get("reason") else "")
    line3 = "error " + (f"{err:.2f} px" if math.isfinite(err) else "-")
    line3 += "   score " + (f"{score:.3f}" if math.isfinite(score) else "-")
    height, width = canvas.shape[:2]
    scale = max(0.4, width / 1400.0)
    chars = max(20, int(width / (11.0 * scale)))
    lines = [(line1, _WHITE)]
    lines += [(t, colour) for t in textwrap.wrap(line2, chars)[:4]]
    lines += [(line3, _WHITE)]
    step = round(24 * scale) + 4
    band = step * len(lines) + 8
    canvas[:band] = (canvas[:band].astype(np.float32) * 0.35).astype(np.uint8)
    for i, (text, col) in enumerate(lines):
        org = (8, 8 + step * (i + 1) - 6)
        cv2.putText(canvas, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, col, 1, cv2.LINE_AA)
    legend = "yellow: prediction, window  magenta: NCC peak  outline: template  green: truth"
    y = height - 8
    canvas[y - step + 2 :] = (canvas[y - step + 2 :].astype(np.float32) * 0.35).astype(np.uint8)
    cv2.putText(
        canvas, legend, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale * 0.7, _WHITE, 1, cv2.LINE_AA
    )
