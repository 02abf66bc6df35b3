"""One traverse end to end: tracking (streamed to ``frames.csv``), overlays, ``metrics.json``.

:func:`run_traverse` drives :func:`rovertrack.tracking.iter_track_traverse` (designation ->
approach tracking in the mast camera -> handoff -> base-placement tracking in the body cameras)
and, as each image finishes:

* appends its row (:mod:`rovertrack.results.frames`) and rewrites ``frames.csv`` atomically,
  so the file always holds the complete rows of the images done so far (never a partial line);
  ``state.json`` says when the last one is in (:mod:`rovertrack.pipeline.state`);
* draws its overlay (``overlays/FRAME_CAMERA.png``, :func:`rovertrack.evaluation.overlays.
  draw_overlay`), drawn from the row as read back from the file, so a resumed run draws the
  same picture.

Each row carries the answer's offset on the target's true surface where the traverse has range
maps (``surface_offset_mm``). Then ``metrics.json``
(:func:`rovertrack.evaluation.metrics.traverse_metrics`, plus
``traverse``, ``runtime_s`` (the tracking stage's seconds, overlays excluded), ``params`` and
``provenance``). With ``resume=True`` finished work is kept (see :mod:`rovertrack.pipeline.state`
for the granularity). Every file is written atomically, into ``OUT/.NAME.partial``, which
becomes ``OUT/NAME`` when complete (:mod:`rovertrack.pipeline.outdir`); images are checked as
they are read (:mod:`rovertrack.pipeline.checks`, problems into ``metrics.json``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rovertrack import __version__
from rovertrack.errors import DatasetError
from rovertrack.fileio import atomic_write_text, ensure_dir
from rovertrack.pipeline.outdir import commit, prepare
from rovertrack.pipeline.state import (
    RunState,
    clean_temporaries,
    input_fingerprints,
    inputs_digest,
    save_inputs,
    sha256_file,
    sha256_text,
)
from rovertrack.provenance import provenance
from rovertrack.results.frames import (
    FRAMES_NAME,
    as_written,
    content_key,
    format_rows,
    frame_row,
    read_frames,
)
from rovertrack.tracking.params import TrackerParams

__all__ = ["ERROR_NAME", "METRICS_NAME", "Progress", "TraverseOutcome", "Work", "run_traverse"]

METRICS_NAME = "metrics.json"
ERROR_NAME = "error.txt"  # in OUT/NAME, only after a failed run (pipeline.batch writes it)
#: ``progress(traverse_name, stage, done, total)``; stage is "tracking" or "overlays".
Progress = Callable[[str, str, int, int], None]


@dataclass
class Work:
    """What a call did, to tell a resumed run from a fresh one."""

    tracked_images: int = 0  # results computed (0 when the tracking stage was kept)
    overlays_drawn: int = 0
    overlays_kept: int = 0
    metrics_written: bool = False
    temporaries_removed: int = 0
    note: str = ""  # why a resumed run started over, if it did


@dataclass
class TraverseOutcome:
    """The result of one traverse's run (picklable: it crosses process boundaries).

    ``status``: ``"ok"``; ``"problems"`` (the run completed but ``metrics["problems"]`` is not
    empty: missing images, a failed designation); ``"failed"`` (``error`` says why; outputs
    may be incomplete).
    """

    name: str
    traverse: str
    out_dir: str
    status: str
    error: str = ""
    metrics: dict[str, Any] | None = None
    work: Work = field(default_factory=Work)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        return asdict(self)


def _expected_images(tr: Any) -> int:
    """How many results the tracking stage will give (for the progress line)."""
    des = tr.designation
    if des is None:
        return 0
    body = {left for left, _ in tr.rig.stereo_pairs.values() if left in tr.rig.body_cameras}
    return 1 + sum(
        1
        for c in tr.captures
        if c.frame > des.frame and (c.camera == des.camera or c.camera in body)
    )


def _image_or_none(tr: Any, row: dict[str, Any]) -> tuple[Any, tuple[int, int]]:
    cap = tr.capture(int(row["frame"]), str(row["camera"]))
    w, h = tr.rig.cameras[cap.camera].image_size
    try:
        return tr.image(cap), (int(h), int(w))
    except DatasetError:
        return None, (int(h), int(w))


class _Overlays:
    """Draws (or keeps) the overlay of each row."""

    def __init__(self, tr: Any, out: Path, state: RunState, resume: bool, work: Work) -> None:
        self.tr, self.out, self.state, self.resume, self.work = tr, out, state, resume, work
        ensure_dir(out / "overlays")

    def __call__(self, row: dict[str, Any]) -> None:
        from rovertrack.datasets.images import write_picture
        from rovertrack.evaluation.overlays import draw_overlay

        name, key = str(row["overlay"]), content_key(row)
        path = self.out / name
        saved = self.state.overlays.get(name, "")
        # Kept only when drawn from the same row and its bytes are those written (a truncated
        # or damaged PNG is drawn again).
        if self.resume and saved.startswith(f"{key}:") and saved == f"{key}:{sha256_file(path)}":
            self.work.overlays_kept += 1
            return
        image, shape = _image_or_none(self.tr, row)
        write_picture(path, draw_overlay(image, row, shape=shape))
        self.state.overlays[name] = f"{key}:{sha256_file(path)}"
        self.state.save(self.out)
        self.work.overlays_drawn += 1

    def prune(self, names: set[str]) -> None:
        """Remove overlays of rows that are not in this run (an earlier, different run)."""
        for p in (self.out / "overlays").glob("*.png"):
            if f"overlays/{p.name}" not in names:
                p.unlink()
        self.state.overlays = {k: v for k, v in self.state.overlays.items() if k in names}


def _track(
    tr: Any,
    out: Path,
    state: RunState,
    *,
    name: str,
    method: str,
    params: TrackerParams,
    joint_sigma_rad: float,
    overlay: _Overlays,
    progress: Progress | None,
    work: Work,
    range_source: Any = None,
) -> list[dict[str, Any]]:
    """The tracking stage, streaming ``frames.csv`` and the overlays."""
    from rovertrack.evaluation.metrics import image_surface_offset_mm
    from rovertrack.tracking import iter_track_traverse

    state.tracking = {"done": False}
    state.save(out)
    total = _expected_images(tr)
    rows: list[dict[str, Any]] = []
    seconds = 0.0
    t0 = time.perf_counter()
    for res in iter_track_traverse(
        tr, method=method, params=params, joint_sigma_rad=joint_sigma_rad,
        range_source=range_source,
    ):  # fmt: skip
        cap = tr.capture(res.frame, res.camera)
        offset = image_surface_offset_mm(tr, cap, res.pixel)
        row = as_written(frame_row(res, cap, surface_offset_mm=offset))
        rows.append(row)
        atomic_write_text(out / FRAMES_NAME, format_rows(rows))
        work.tracked_images += 1
        seconds += time.perf_counter() - t0
        overlay(row)
        if progress is not None:
            progress(name, "tracking", len(rows), max(total, len(rows)))
        t0 = time.perf_counter()
    text = format_rows(rows)
    atomic_write_text(out / FRAMES_NAME, text)
    state.tracking = {
        "done": True,
        "rows": len(rows),
        "sha256": sha256_text(text),
        "seconds": seconds,
        # validate's per-file checks of the images read (pipeline.checks.CheckedTraverse)
        "input_problems": list(getattr(tr, "problems", [])),
    }
    state.save(out)
    return rows


def run_traverse(
    traverse: str | Path,
    out_dir: str | Path,
    *,
    name: str | None = None,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    resume: bool = False,
    progress: Progress | None = None,
    command: list[str] | None = None,
    check_inputs: bool = True,
    range_source: Any = None,
) -> TraverseOutcome:
    """Run one traverse end to end into ``out_dir``; see the module docstring.

    Parameters
    ----------
    traverse : path
        A traverse folder (``docs/dataset-format.md``).
    out_dir : path
        Its output folder: ``frames.csv``, ``metrics.json``, ``overlays/``, ``state.json``.
    name : str, optional
        Its name in progress lines and summaries (default: the traverse folder's name).
    method, params, joint_sigma_rad
        As :func:`rovertrack.tracking.iter_track_traverse`.
    resume : bool
        Keep the work an earlier run with the same inputs finished.
    progress : callable, optional
        Called after each image (see :data:`Progress`).
    command : list of str, optional
        The command line for the provenance (default ``sys.argv``).
    check_inputs : bool
        Refuse the traverse first when ``rovertrack validate`` rejects it without decoding
        a file (:func:`~rovertrack.pipeline.checks.check_traverse`; the batch runner checks
        every traverse before any work and passes False).
    range_source : RangeSpec, optional
        The designation's range source without a stereo partner (as
        :func:`rovertrack.tracking.iter_track_traverse`); what the run could not check goes
        to ``metrics.json`` ``checks_skipped`` (:func:`rovertrack.tracking.run.checks_skipped`).

    Returns
    -------
    TraverseOutcome
        Status ``"ok"`` or ``"problems"``; this function raises rather than returning
        ``"failed"`` (the batch runner catches).

    Raises
    ------
    DatasetError
        An unreadable traverse, one without a designation, one validate rejects.
    OutputError
        ``out_dir`` or its partial folder cannot be made or swapped in.
    """
    from rovertrack.evaluation.metrics import capture_poses, traverse_metrics
    from rovertrack.pipeline.checks import check_traverse, open_checked
    from rovertrack.tracking.run import checks_skipped

    src, final = Path(traverse), Path(out_dir)
    name = name or src.resolve().name
    params = TrackerParams() if params is None else params
    if check_inputs:
        check_traverse(src)
    out = prepare(final, resume=resume, skip=frozenset({ERROR_NAME}))  # OUT/.NAME.partial
    work = Work()
    with open_checked(src) as tr:
        inputs = input_fingerprints(tr)
        key = {
            "traverse": str(src.resolve()),
            "inputs": inputs_digest(inputs),
            "method": method,
            "params": params.to_dict(),
            "joint_sigma_rad": joint_sigma_rad,
            "version": __version__,
        }
        if range_source is not None:
            key["range_source"] = range_source.to_dict()
        if resume:
            work.temporaries_removed = clean_temporaries(out)
            state, work.note = RunState.load(out, key, inputs)
        else:
            state = RunState(key)
        save_inputs(out, inputs)
        overlay = _Overlays(tr, out, state, resume, work)
        frames_path = out / FRAMES_NAME
        rows: list[dict[str, Any]] | None = None
        if resume and state.tracking.get("done"):
            try:
                text = frames_path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError):
                text = None
            if text is not None and sha256_text(text) == state.tracking.get("sha256"):
                rows = read_frames(frames_path)
                for i, row in enumerate(rows, start=1):
                    overlay(row)
                    if progress is not None:
                        progress(name, "overlays", i, len(rows))
        if rows is None:
            rows = _track(
                tr,
                out,
                state,
                name=name,
                method=method,
                params=params,
                joint_sigma_rad=joint_sigma_rad,
                overlay=overlay,
                progress=progress,
                work=work,
                range_source=range_source,
            )
        overlay.prune({str(r["overlay"]) for r in rows})
        state.save(out)
        sha = str(state.tracking["sha256"])
        metrics_path = out / METRICS_NAME
        metrics: dict[str, Any] | None = None
        if resume and state.metrics.get("frames_sha256") == sha and metrics_path.is_file():
            try:
                metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                metrics = None
        if metrics is None:
            metrics = {
                "traverse": name,
                "traverse_path": str(src),
                **traverse_metrics(rows, target_world=tr.target_world, poses=capture_poses(tr)),
                "runtime_s": float(state.tracking.get("seconds", math.nan)),
                "method": method,
                "joint_sigma_rad": joint_sigma_rad,
                "params": params.to_dict(),
                "checks_skipped": checks_skipped(tr, range_source),
                "provenance": provenance(command),
            }
            seen = list(state.tracking.get("input_problems") or [])
            metrics["problems"] = [*seen, *metrics.get("problems", [])]
            atomic_write_text(metrics_path, json.dumps(metrics, indent=2) + "\n")
            state.metrics = {"frames_sha256": sha}
            state.save(out)
            work.metrics_written = True
    commit(out, final)  # OUT/.NAME.partial -> OUT/NAME
    status = "problems" if metrics.get("problems") else "ok"
    return TraverseOutcome(name, str(src), str(final), status, "", metrics, work)
