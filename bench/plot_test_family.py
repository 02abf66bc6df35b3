"""The README's picture: error against range over the approach, on a test family, per method.

Reads the ``results.json`` that bench/bench_test_family.py writes and draws two panels: the
error in pixels and the answer's offset on the target's true surface in millimetres, against
the true range from the mast camera to the target, for every mast image of the approach after
the designation. Each method gets its median and its 5-95 % band across the family's images
in each range bin (about one image per traverse per bin); a lost image counts as off the chart.

Usage::

    .venv/bin/python bench/plot_test_family.py out/bench/test_family/t1/results.json \\
        docs/test_family_error_vs_range.png
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["binned", "plot"]

COLOURS = {"rovertrack": "tab:blue", "csrt": "tab:orange", "ncc_magnify": "tab:green"}
#: Where lost images (and answers beyond it) sit on each panel's log axis.
CEILING = {"err_px": 1000.0, "offset_mm": 1000.0}


def binned(
    points: list[tuple[float, float]], edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bin centres, median, 5th and 95th percentile of ``(range, value)`` points per bin
    (NaN where a bin has fewer than 3 points); a NaN value is an image without an answer and
    counts as infinite."""
    r = np.array([p[0] for p in points], dtype=np.float64).reshape(-1)
    v = np.array([p[1] for p in points], dtype=np.float64).reshape(-1)
    v = np.where(np.isfinite(v), v, np.inf)
    centres = 0.5 * (edges[:-1] + edges[1:])
    med, lo, hi = (np.full(centres.size, np.nan) for _ in range(3))
    for i in range(centres.size):
        sel = v[(r >= edges[i]) & (r < edges[i + 1])]
        if sel.size >= 3:
            lo[i], med[i], hi[i] = np.percentile(sel, [5, 50, 95], method="nearest")
    return centres, med, lo, hi


def _points(jobs: list[dict[str, Any]], method: str, key: str) -> list[tuple[float, float]]:
    pts = []
    for j in jobs:
        if j["method"] != method:
            continue
        for r in j["rows"]:
            mast = r["camera"].startswith("mast") and r["stage"] in ("approach", "handoff")
            if not mast or r["reason"] == "designated" or r["visibility"] != "visible":
                continue
            value = math.nan if r["status"] == "lost" else float(r[key])
            pts.append((float(r["range_m"]), value))
    return pts


def plot(doc: dict[str, Any], dest: Path) -> None:
    """Draw the picture of a bench ``results.json`` document into ``dest`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rovertrack.fileio import atomic_write_bytes

    jobs, methods = doc["family"], doc["methods"]
    ranges = [p[0] for m in methods for p in _points(jobs, m, "err_px")]
    if not ranges:
        msg = f"{doc.get('label')}: no mast approach images to draw"
        raise ValueError(msg)
    edges = np.arange(math.floor(min(ranges) * 2) / 2, max(ranges) + 0.5, 0.5)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    panels = (("err_px", "error (px)"), ("offset_mm", "offset on the true surface (mm)"))
    for ax, (key, ylabel) in zip(axes, panels, strict=True):
        top = CEILING[key]
        for m in methods:
            c, med, lo, hi = binned(_points(jobs, m, key), edges)
            ok = np.isfinite(med)
            colour = COLOURS.get(m)
            ax.plot(c[ok], np.minimum(med[ok], top), "-o", ms=3, color=colour, label=m)
            ax.fill_between(
                c[ok], np.minimum(lo[ok], top), np.minimum(hi[ok], top), color=colour, alpha=0.2
            )
        ax.set_yscale("log")
        ax.set_ylim(0.03 if key == "err_px" else 0.1, top * 1.2)
        ax.set_xlabel("range from the mast camera to the target (m)")
        ax.set_ylabel(ylabel)
        ax.invert_xaxis()  # the rover comes closer from left to right
        ax.grid(True, which="both", alpha=0.3)
    n = len({j["traverse"] for j in jobs})
    note = "" if doc.get("headline") and n >= 20 else " (NOT a headline figure)"
    axes[0].legend(loc="upper left")
    fig.suptitle(
        f"Test family {doc.get('label')}: {n} traverses at {doc.get('size')} px{note}; "
        "median and 5-95 % band per 0.5 m, lost images at the top",
        fontsize=10,
    )
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(dest, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: plot_test_family.py RESULTS_JSON OUT_PNG", file=sys.stderr)
        return 2
    doc = json.loads(Path(args[0]).read_text(encoding="utf-8"))
    plot(doc, Path(args[1]))
    print(f"wrote {args[1]}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
