"""Several traverses, each in its own output folder and process, and the summary table.

:func:`run_batch` checks every input first (what ``rovertrack validate`` rejects without
decoding a file, :func:`~rovertrack.pipeline.checks.check_traverse`, and an output folder that
cannot be written are bad input: a :class:`~rovertrack.errors.RovertrackError` before any work),
runs :func:`~rovertrack.pipeline.traverse_run.run_traverse` for each (``jobs > 1``: in parallel,
spawned processes), and writes ``OUT/summary.csv`` and ``OUT/summary.json``: one row per
traverse, merged with the rows of the traverses earlier runs left in ``OUT`` (a row of the same
name is replaced). A traverse whose run fails is recorded (status ``"failed"``, its error in the
summary and in ``OUT/NAME/error.txt``, with the traceback when it is not a rovertrack error; a
previous complete run in ``OUT/NAME`` is kept, the failed one stays in ``OUT/.NAME.partial``)
and the others go on.

:func:`default_traverse` is the embedded default: the demo simulation, generated once into a
cache folder and reused while its configuration is unchanged.
"""

from __future__ import annotations

import concurrent.futures
import csv
import io
import json
import multiprocessing
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rovertrack.cluster import DEFAULT_CONNECT_TIMEOUT_S
from rovertrack.errors import ConfigError, DatasetError, OutputError, RovertrackError
from rovertrack.fileio import atomic_write_text, ensure_dir
from rovertrack.pipeline.checks import check_traverse
from rovertrack.pipeline.outdir import partial_path
from rovertrack.pipeline.traverse_run import (
    ERROR_NAME,
    METRICS_NAME,
    TraverseOutcome,
    run_traverse,
)
from rovertrack.progress import Progress, progress_mode
from rovertrack.provenance import provenance
from rovertrack.tracking.params import TrackerParams

__all__ = [
    "EXIT_OK",
    "EXIT_PROBLEMS",
    "SUMMARY_COLUMNS",
    "BatchOutcome",
    "default_traverse",
    "format_summary",
    "run_batch",
    "traverse_names",
]

EXIT_OK, EXIT_PROBLEMS = 0, 1
SUMMARY_COLUMNS = (
    "traverse", "status", "frames", "tracked", "fallback", "lost", "missing_image",
    "median_err_px", "p95_err_px", "final_err_px", "handoff_err_px", "target_err_m",
    "runtime_s", "problems",
)  # fmt: skip


@dataclass(frozen=True)
class BatchOutcome:
    """The outcomes in input order, the summary files and the exit code (0 ok, 1 problems)."""

    outcomes: list[TraverseOutcome]
    summary_csv: Path
    summary_json: Path

    @property
    def exit_code(self) -> int:
        """0 when every traverse is ``"ok"``, else 1 (completed with problems)."""
        return EXIT_OK if all(o.status == "ok" for o in self.outcomes) else EXIT_PROBLEMS


def default_traverse(
    cache_dir: str | Path,
    *,
    preset: str = "demo",
    say: Callable[[str], None] | None = None,
    on_stop: Callable[[str], None] | None = None,
) -> Path:
    """The embedded default traverse, simulated into ``cache_dir/PRESET`` the first time.

    A traverse already there that was simulated with the same configuration is reused
    (:func:`rovertrack.sim.scenario.made_with`); otherwise it is simulated again (the demo
    preset takes about 45 s; ``say`` gets a line before, ``on_stop`` (default ``say``) one
    after each stop).
    """
    on_stop = say if on_stop is None else on_stop
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import made_with, simulate

    path = Path(cache_dir) / preset
    cfg = load_config(preset)
    if not made_with(path, cfg):
        if say is not None:
            say(f"simulating the {preset} traverse into {path} (once; it is cached) ...")
        path.parent.mkdir(parents=True, exist_ok=True)
        simulate(cfg, path, overwrite=True, progress=on_stop)
    return path


def traverse_names(traverses: Sequence[Path]) -> list[str]:
    """Unique output-folder names: each traverse folder's name, ``_2``, ``_3`` on repeats.

    Examples
    --------
    >>> traverse_names([Path("a/t"), Path("b/t"), Path("c/u")])
    ['t', 't_2', 'u']
    """
    names: list[str] = []
    for p in traverses:
        base = p.resolve().name or "traverse"
        name, k = base, 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.append(name)
    return names


def _check_output(folder: Path) -> None:
    """``OUT/NAME`` must be a folder (or absent) before any work."""
    if folder.exists() and not folder.is_dir():
        msg = f"{folder}: a file of that name is in the way (expected the traverse's folder)"
        raise OutputError(msg)


@dataclass(frozen=True)
class _Job:
    traverse: Path
    out_dir: Path
    name: str
    method: str
    params: TrackerParams
    joint_sigma_rad: float
    resume: bool
    command: list[str]
    range_source: Any = None  # a RangeSpec for designations without a stereo partner


def _run_job(
    job: _Job, progress: Callable[[str, str, int, int], None] | None = None
) -> TraverseOutcome:
    """One traverse; any failure becomes a ``"failed"`` outcome (the batch goes on).

    Module-level and picklable with its job: the local processes and the dask workers run it.
    """
    try:
        out = run_traverse(
            job.traverse,
            job.out_dir,
            name=job.name,
            method=job.method,
            params=job.params,
            joint_sigma_rad=job.joint_sigma_rad,
            resume=job.resume,
            progress=progress,
            command=job.command,
            check_inputs=False,  # run_batch checked every traverse before any work
            range_source=job.range_source,
        )
    except (RovertrackError, OSError) as err:
        error = f"{type(err).__name__}: {err}"
    except Exception:  # a bug in one traverse must not stop the others
        error = traceback.format_exc()
    else:
        return out
    return _failed(job, error)


def _failed(job: _Job, error: str) -> TraverseOutcome:
    """The ``"failed"`` outcome of ``job``, its error and where its outputs are written to
    ``OUT/NAME/error.txt``."""
    err_path = job.out_dir / ERROR_NAME
    kept = (job.out_dir / METRICS_NAME).is_file()
    part = partial_path(job.out_dir)
    where = (
        f"; the failed run's files are in {part} (--resume continues it)" if part.is_dir() else ""
    )
    note = (
        f"{job.out_dir} still holds the previous complete run, unchanged but for this file{where}"
        if kept
        else f"no complete run of this traverse in {job.out_dir}{where}"
    )
    text = f"{error.rstrip()}\n{note}\n"
    try:
        ensure_dir(job.out_dir)
        atomic_write_text(err_path, text)
    except OutputError as err:  # the summary still says what happened
        text = f"{text}(and {err})\n"
    return TraverseOutcome(job.name, str(job.traverse), str(job.out_dir), "failed", text)


def _summary_row(o: TraverseOutcome) -> dict[str, Any]:
    m = o.metrics or {}
    row: dict[str, Any] = {c: m.get(c) for c in SUMMARY_COLUMNS}
    problems = list(m.get("problems") or [])
    if o.error:  # the exception's line (a traceback's last), then where the outputs are
        lines = o.error.strip().splitlines()
        problems[:0] = lines[-2:] if len(lines) > 1 else lines
    row.update(traverse=o.name, status=o.status, problems="; ".join(problems))
    return row


def _cell(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def format_summary(outcomes: Sequence[TraverseOutcome]) -> str:
    """The summary as an aligned text table (what ``rovertrack run`` prints)."""
    cols = SUMMARY_COLUMNS[:-1]
    rows = [[_cell(_summary_row(o)[c]) for c in cols] for o in outcomes]
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    for o in outcomes:
        for p in _summary_row(o)["problems"].split("; ") if _summary_row(o)["problems"] else []:
            lines.append(f"{o.name}: {p}")
    return "\n".join(lines)


def run_batch(
    traverses: Sequence[str | Path],
    out_dir: str | Path,
    *,
    jobs: int = 1,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    resume: bool = False,
    quiet: bool = False,
    progress: bool = False,
    command: list[str] | None = None,
    names: Sequence[str] | None = None,
    range_source: Any = None,
    scheduler: str | None = None,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> BatchOutcome:
    """Run every traverse into ``out_dir/NAME`` and write the summary; see the module docstring.

    Parameters
    ----------
    traverses : sequence of path
        Traverse folders; names from :func:`traverse_names`.
    jobs : int
        Processes to run traverses in (1: in this process).
    quiet : bool
        No progress on stderr at all.
    progress : bool
        A progress bar on stderr even when it is not a terminal (:mod:`rovertrack.progress`;
        by default a bar on a terminal, one line per traverse elsewhere).
    names : sequence of str, optional
        Output-folder names, one per traverse (default :func:`traverse_names`).
    scheduler : str, optional
        Address of a dask scheduler (``tcp://host:8786``): each traverse runs as a task on its
        workers, which write into ``out_dir`` (a filesystem they share, at the same path;
        :mod:`~rovertrack.pipeline.on_dask` checks it before any work). Excludes ``jobs > 1``.
    connect_timeout_s : float
        Seconds to reach the scheduler (:func:`rovertrack.cluster.connect_scheduler`) and to
        wait for a first worker.
    method, params, joint_sigma_rad, resume, command, range_source
        As :func:`~rovertrack.pipeline.traverse_run.run_traverse`.

    Raises
    ------
    DatasetError
        Before any work, for an input that is not a readable traverse with a designation, or
        that ``rovertrack validate`` rejects without decoding a file (its message).
    OutputError
        Before any work, for an ``out_dir`` that cannot be written, an ``OUT/NAME`` that is a
        file, an ``out_dir`` or traverse the dask workers cannot see.
    ConfigError
        Before any work, for a scheduler that cannot be reached, has no workers, or whose
        workers cannot run rovertrack; ``jobs > 1`` with a scheduler.
    """
    paths = [Path(t) for t in traverses]
    if not paths:
        msg = "traverses: expected at least one traverse folder, got none"
        raise DatasetError(msg)
    if scheduler is not None and jobs > 1:
        msg = f"jobs: {jobs} local processes and a dask scheduler exclude each other"
        raise ConfigError(msg)
    for p in paths:
        check_traverse(p)
    out = Path(out_dir)
    params = TrackerParams() if params is None else params
    cmd = list(provenance(command)["command"])
    if names is not None and (len(names) != len(paths) or len(set(names)) != len(names)):
        msg = f"names: expected {len(paths)} distinct names, got {list(names)}"
        raise DatasetError(msg)
    names = traverse_names(paths) if names is None else list(names)
    ensure_dir(out, probe=True)  # a read-only or misplaced OUT fails here, before any work
    for n in names:
        _check_output(out / n)
    if scheduler is not None:  # the workers' folders differ: absolute paths, the same for all
        paths, out = [p.resolve() for p in paths], out.resolve()
    todo = [
        _Job(p, out / n, n, method, params, joint_sigma_rad, resume, cmd, range_source)
        for p, n in zip(paths, names, strict=True)
    ]
    client = None
    if scheduler is not None:
        from rovertrack.cluster import connect_scheduler
        from rovertrack.pipeline.on_dask import check_workers

        client = connect_scheduler(scheduler, connect_timeout_s, local="--jobs")
    try:
        if client is not None:
            check_workers(client, out, paths, timeout_s=connect_timeout_s)
        mode = progress_mode(quiet=quiet, force=progress)
        with Progress(len(todo), "run", "traverse", mode=mode) as bar:
            bar.start()
            outcomes = _run_all(todo, jobs, client, bar)
            for o in outcomes:
                if resume and o.work.note and o.work.note != "no earlier run":
                    bar.message(f"{o.name}: {o.work.note}")
    finally:
        if client is not None:
            client.close()
    return _write_summary(outcomes, out, cmd, bar.message)


def _run_all(todo: list[_Job], jobs: int, client: Any, bar: Progress) -> list[TraverseOutcome]:
    """Every job's outcome, in input order: in this process, in ``jobs`` spawned processes, or
    as tasks of the dask ``client``; ``bar`` steps as each traverse finishes."""
    outcomes: list[TraverseOutcome | None] = [None] * len(todo)

    def finished(i: int, o: TraverseOutcome) -> None:
        outcomes[i] = o
        bar.step(f"{o.name}: {o.status}")

    if client is not None:
        from rovertrack.pipeline.on_dask import run_on_dask

        def lost(i: int, error: str) -> None:  # the task itself failed: a worker died
            finished(i, _failed(todo[i], error))

        run_on_dask(client, _run_job, todo, finished, lost, key_prefix="rovertrack-run")
    elif jobs > 1 and len(todo) > 1:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(min(jobs, len(todo)), mp_context=ctx) as ex:
            futures = {ex.submit(_run_job, j): i for i, j in enumerate(todo)}
            for fut in concurrent.futures.as_completed(futures):
                finished(futures[fut], fut.result())
    else:

        def images(name: str, stage: str, done: int, total: int) -> None:
            bar.note(f"{name}: {stage} {done}/{total}")

        for i, j in enumerate(todo):
            finished(i, _run_job(j, images if bar.mode == "bar" else None))
    return [o for o in outcomes if o is not None]


def _earlier_rows(json_path: Path, out: Path) -> tuple[list[dict[str, Any]], str]:
    """The rows an earlier run's ``summary.json`` holds, of traverses whose folder is still in
    ``out``; and a note when the file is there but cannot be read (its rows are lost)."""
    try:
        doc = json.loads(json_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return [], ""
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return [], f"{json_path}: unreadable ({err}); rewritten with this run's traverses only"
    rows = doc.get("traverses") if isinstance(doc, dict) else None
    if not isinstance(rows, list):
        return [], f"{json_path}: no traverses list; rewritten with this run's traverses only"
    return [
        r
        for r in rows
        if isinstance(r, dict)
        and isinstance(r.get("traverse"), str)
        and (out / str(r.get("folder") or r["traverse"])).is_dir()
    ], ""


def _write_summary(
    outcomes: list[TraverseOutcome],
    out: Path,
    cmd: list[str],
    say: Callable[[str], None] | None = None,
) -> BatchOutcome:
    """Write ``summary.csv`` / ``summary.json``: the earlier rows of ``out``, each replaced by
    this run's row of the same name, then this run's new names."""
    csv_path, json_path = out / "summary.csv", out / "summary.json"
    fresh = {
        o.name: {
            **_summary_row(o),
            "folder": Path(o.out_dir).name,
            "path": o.traverse,
            "error": o.error,
            "note": o.work.note,
        }
        for o in outcomes
    }
    earlier, note = _earlier_rows(json_path, out)
    if note and say is not None:
        say(note)
    merged = [fresh.pop(r["traverse"], r) for r in earlier]
    merged += list(fresh.values())
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SUMMARY_COLUMNS)
    for r in merged:
        writer.writerow([_cell(r.get(c)) for c in SUMMARY_COLUMNS])
    atomic_write_text(csv_path, buf.getvalue())
    doc = {"traverses": merged, "provenance": provenance(cmd)}
    atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
    return BatchOutcome(outcomes, csv_path, json_path)
