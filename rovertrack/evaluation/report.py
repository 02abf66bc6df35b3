"""``report.html``: one self-contained page of a run, from its saved outputs only.

:func:`write_report` reads what ``rovertrack run`` wrote (``summary.json``, and per traverse
``frames.csv``, ``metrics.json``, ``overlays/``) and never re-runs tracking. Every image is
embedded as a ``data:`` URI, so the single file works offline: matplotlib plots (Agg) of the
answer's offset on the target's true surface per frame (mm, where the traverse has range maps),
of the error per frame and camera and of the fraction of images under ``t`` px against ``t``, a bar
chart of each traverse's handoff and final errors, the metrics and parameter tables, and one
thumbnail per overlay that opens the full overlay in a small inline viewer (a click; Escape or
a click closes it). Overlays are embedded as JPEG (quality 85) to keep the page small.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack.errors import DatasetError
from rovertrack.fileio import atomic_write_text, read_text
from rovertrack.results.frames import FRAMES_NAME, read_frames

__all__ = ["REPORT_NAME", "run_folders", "write_report"]

REPORT_NAME = "report.html"
_CSS = """
body{font-family:sans-serif;margin:1.5em;max-width:1300px;color:#222}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;
font-size:90%;text-align:right}th{background:#eee}td.l,th.l{text-align:left}
.thumbs a{display:inline-block;margin:2px;text-align:center;font-size:75%;color:#333;
text-decoration:none}.thumbs img{display:block;width:160px;border:2px solid #ccc}
#viewer{display:none;position:fixed;inset:0;background:rgba(0,0,0,.85);z-index:9;
text-align:center}#viewer img{max-width:96vw;max-height:94vh;margin-top:2vh}
.bad{color:#b00}
"""
_BLANK = "data:image/gif;base64,R0lGODlhAQABAIAAAAAAAP///yH5BAEAAAAALAAAAAABAAEAAAIBRAA7"
_JS = """
function show(id){var v=document.getElementById('viewer');
v.querySelector('img').src=document.getElementById(id).getAttribute('data-full');
v.style.display='block';return false;}
function hide(){document.getElementById('viewer').style.display='none';}
document.addEventListener('keydown',function(e){if(e.key==='Escape')hide();});
"""


def run_folders(run_dir: str | os.PathLike[str]) -> list[tuple[str, Path]]:
    """The traverse output folders of a run: ``(name, folder)`` in the summary's order.

    ``run_dir`` is a ``rovertrack run`` output (with ``summary.json``) or one traverse's folder
    (with ``frames.csv``).

    Raises
    ------
    DatasetError
        When ``run_dir`` is neither, or its ``summary.json`` cannot be read.
    """
    root = Path(run_dir)
    summary = root / "summary.json"
    if summary.is_file():
        try:
            doc = json.loads(read_text(summary)[1])
            return [(str(t["traverse"]), root / str(t["folder"])) for t in doc["traverses"]]
        except (DatasetError, json.JSONDecodeError, KeyError, TypeError) as err:
            msg = f"{summary}: expected the summary rovertrack run writes: {err}"
            raise DatasetError(msg) from err
    if (root / FRAMES_NAME).is_file():
        return [(root.resolve().name, root)]
    msg = f"{root}: expected a rovertrack run output (summary.json) or a traverse's (frames.csv)"
    raise DatasetError(msg)


def _png_uri(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _jpeg_uri(image: Any, width: int | None = None) -> str:
    import cv2

    if width is not None and image.shape[1] > width:
        h = round(image.shape[0] * width / image.shape[1])
        image = cv2.resize(image, (width, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _figure(w: float = 6.4, h: float = 3.6) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _error_plot(name: str, rows: list[dict[str, Any]]) -> str:
    """Error per frame, one series per camera, marker per status (lost: at the bottom)."""
    fig = _figure()
    ax = fig.add_subplot()
    floor = 1e-2
    for cam in dict.fromkeys(r["camera"] for r in rows):
        mine = [r for r in rows if r["camera"] == cam and r["reason"] != "designated"]
        f = np.array([r["frame"] for r in mine], dtype=np.float64)
        e = np.array([r["err_px"] for r in mine], dtype=np.float64)
        ok = np.isfinite(e)
        line = ax.plot(f[ok], np.maximum(e[ok], floor), "o-", ms=4, label=cam)[0]
        bad = np.array([r["status"] in ("lost", "missing_image") for r in mine], dtype=bool)
        if bad.any():
            ax.plot(f[bad], np.full(int(bad.sum()), floor), "x", color=line.get_color(), ms=7)
    ax.set_yscale("log")
    ax.set_xlabel("frame")
    ax.set_ylabel("error against the truth (px)")
    ax.set_title(f"{name}: error per image (x: lost / missing)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return _png_uri(fig)


def _offset_plot(name: str, rows: list[dict[str, Any]]) -> str | None:
    """The answer's offset on the true surface per frame (mm), one series per camera; None
    when no row has one (no range maps)."""
    mine = [r for r in rows if r["reason"] != "designated"]
    if not any(math.isfinite(float(r.get("surface_offset_mm", math.nan))) for r in mine):
        return None
    fig = _figure()
    ax = fig.add_subplot()
    for cam in dict.fromkeys(r["camera"] for r in mine):
        f = np.array([r["frame"] for r in mine if r["camera"] == cam], dtype=np.float64)
        e = np.array(
            [r.get("surface_offset_mm", math.nan) for r in mine if r["camera"] == cam],
            dtype=np.float64,
        )
        ok = np.isfinite(e)
        ax.plot(f[ok], np.maximum(e[ok], 1e-2), "o-", ms=4, label=cam)
    ax.set_yscale("log")
    ax.set_xlabel("frame")
    ax.set_ylabel("offset on the true surface (mm)")
    ax.set_title(f"{name}: the answer on the target's surface")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return _png_uri(fig)


def _fraction_plot(name: str, rows: list[dict[str, Any]]) -> str:
    """Fraction of the images with a visible target whose answer is within t px."""
    fig = _figure()
    ax = fig.add_subplot()
    t = np.logspace(-2, 2, 200)
    groups = {
        "mast": [r for r in rows if str(r["camera"]).startswith("mast")],
        "body": [r for r in rows if not str(r["camera"]).startswith("mast")],
    }
    for label, group in groups.items():
        vis = [r for r in group if r["visibility"] == "visible" and r["reason"] != "designated"]
        if not vis:
            continue
        e = np.array([r["err_px"] for r in vis], dtype=np.float64)
        e = np.where(np.isfinite(e), e, np.inf)
        frac = (e[None, :] <= t[:, None]).mean(axis=1)
        ax.plot(t, frac, label=f"{label} ({len(vis)} images)")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("t (px)")
    ax.set_ylabel("fraction of images within t")
    ax.set_title(f"{name}: images within t px of the truth")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return _png_uri(fig)


def _handoff_plot(metrics: dict[str, dict[str, Any]]) -> str:
    """Final mast error and handoff error of every traverse."""
    fig = _figure(max(4.0, 1.0 + 0.8 * len(metrics)), 3.4)
    ax = fig.add_subplot()
    names = list(metrics)
    x = np.arange(len(names), dtype=np.float64)
    for k, (key, label) in enumerate(
        (("final_err_px", "final mast image"), ("handoff_err_px", "handoff (first body)"))
    ):
        v = [metrics[n].get(key) for n in names]
        vals = np.array([math.nan if a is None else float(a) for a in v], dtype=np.float64)
        ax.bar(x + (k - 0.5) * 0.38, np.nan_to_num(vals, nan=0.0), 0.38, label=label)
    ax.set_xticks(x, names, rotation=30 if len(names) > 4 else 0)
    ax.set_ylabel("error (px; 0: unknown)")
    ax.set_title("final and handoff errors")
    ax.legend(fontsize="small")
    return _png_uri(fig)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return "-" if not math.isfinite(x) else f"{x:.4g}"
    if isinstance(x, list | tuple):
        return ", ".join(_fmt(v) for v in x)
    return str(x)


def _table(
    rows: list[tuple[str, Any]], head: tuple[str, str] = ("key", "value"), *, left: bool = False
) -> str:
    cls = ' class="l"' if left else ""
    body = "".join(
        f'<tr><td class="l">{html.escape(k)}</td><td{cls}>{html.escape(_fmt(v))}</td></tr>'
        for k, v in rows
    )
    return f'<table><tr><th class="l">{head[0]}</th><th{cls}>{head[1]}</th></tr>{body}</table>'


# Physical units first, the pixels beside them.
_METRIC_KEYS = (
    "frames", "tracked", "fallback", "lost", "missing_image",
    "final_surface_offset_mm", "final_err_px", "median_surface_offset_mm", "median_err_px",
    "p95_surface_offset_mm", "p95_err_px", "max_err_px", "handoff_err_px",
    "target_err_rover_mm", "target_err_m", "runtime_s",
)  # fmt: skip


def _thumbs(name: str, folder: Path, rows: list[dict[str, Any]]) -> str:
    from rovertrack.datasets.images import read_picture

    cells = []
    for i, r in enumerate(rows):
        label = html.escape(f"{r['frame']} {r['camera']} {r['status']}")
        img = read_picture(folder / str(r["overlay"]))
        if img is None:
            cells.append(f'<a class="bad">{label}<br>(no overlay)</a>')
            continue
        ident = f"ov-{html.escape(name)}-{i}"
        cells.append(
            f'<a href="#" onclick="return show(\'{ident}\')">'
            f'<img id="{ident}" src="{_jpeg_uri(img, 160)}" data-full="{_jpeg_uri(img)}" '
            f'alt="overlay {label}">{label}</a>'
        )
    return f'<div class="thumbs">{"".join(cells)}</div>'


def _section(name: str, folder: Path) -> tuple[str, dict[str, Any] | None]:
    title = f"<h2>{html.escape(name)}</h2>"
    err = folder / "error.txt"
    if err.is_file():
        text = html.escape(err.read_text(encoding="utf-8", errors="replace"))
        return f'{title}<p class="bad">this traverse failed:</p><pre>{text}</pre>', None
    try:
        rows = read_frames(folder)
        metrics = json.loads(read_text(folder / "metrics.json")[1])
    except (DatasetError, OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        return f'{title}<p class="bad">no results: {html.escape(str(e))}</p>', None
    parts = [title]
    if metrics.get("problems"):
        items = "".join(f"<li>{html.escape(str(p))}</li>" for p in metrics["problems"])
        parts.append(f'<p class="bad">problems:</p><ul>{items}</ul>')
    parts.append(_table([(k, metrics.get(k)) for k in _METRIC_KEYS], ("metric", "value")))
    offsets = _offset_plot(name, rows)
    if offsets is not None:
        parts.append(f'<img src="{offsets}" alt="surface offset per frame of {name}">')
    parts.append(f'<img src="{_error_plot(name, rows)}" alt="error per frame of {name}">')
    parts.append(f'<img src="{_fraction_plot(name, rows)}" alt="fraction under t of {name}">')
    params = [
        ("method", metrics.get("method")),
        ("joint_sigma_rad", metrics.get("joint_sigma_rad")),
    ]
    params += sorted((metrics.get("params") or {}).items())
    parts.append("<details><summary>parameters</summary>")
    parts.append(_table(params, ("parameter", "value")) + "</details>")
    prov = metrics.get("provenance") or {}
    parts.append("<details><summary>provenance</summary>")
    parts.append(_table(sorted(prov.items()), left=True) + "</details>")
    parts.append("<h3>overlays</h3>" + _thumbs(name, folder, rows))
    from rovertrack.navigation.report import navigation_section

    nav = navigation_section(folder)  # when `rovertrack navigate` wrote into the folder
    if nav is not None:
        parts.append(nav)
    return "".join(parts), metrics


def write_report(
    run_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> Path:
    """Write the run's ``report.html`` (default ``RUN_DIR/report.html``) and return its path.

    Raises
    ------
    DatasetError
        When ``run_dir`` holds no run outputs (see :func:`run_folders`).
    """
    folders = run_folders(run_dir)
    path = Path(run_dir) / REPORT_NAME if out is None else Path(out)
    sections, metrics = [], {}
    for name, folder in folders:
        text, m = _section(name, folder)
        sections.append(text)
        if m is not None:
            metrics[name] = m
    head = ["<h1>rovertrack run report</h1>", f"<p>{html.escape(str(Path(run_dir)))}</p>"]
    rows = [
        (n, f"{m.get('frames')} images, final {_fmt(m.get('final_surface_offset_mm'))} mm on "
            f"the surface ({_fmt(m.get('final_err_px'))} px), median "
            f"{_fmt(m.get('median_surface_offset_mm'))} mm ({_fmt(m.get('median_err_px'))} px), "
            f"handoff {_fmt(m.get('handoff_err_px'))} px, target in the rover frame "
            f"{_fmt(m.get('target_err_rover_mm'))} mm (world {_fmt(m.get('target_err_m'))} m)")
        for n, m in metrics.items()
    ]  # fmt: skip
    failed = [n for n, _ in folders if n not in metrics]
    rows += [(n, "failed") for n in failed]
    head.append(_table(rows, ("traverse", "summary"), left=True))
    if metrics:
        head.append(f'<img src="{_handoff_plot(metrics)}" alt="final and handoff errors">')
    doc = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>rovertrack report</title><style>{_CSS}</style><script>{_JS}</script></head>"
        f"<body>{''.join(head)}{''.join(sections)}"
        f'<div id="viewer" onclick="hide()"><img src="{_BLANK}" alt="overlay"></div>'
        "</body></html>\n"
    )
    atomic_write_text(path, doc)
    return path
