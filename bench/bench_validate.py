"""Benchmark: ``validate_traverse`` on long tables (200 000 rows), time and peak memory.

A ``small`` traverse is simulated once; its rows are repeated with increasing ``time_ns`` and
``frame`` into longer ``captures.csv`` tables. Rows that repeat share the image and range-map
files (validate decodes each distinct file once); the ``distinct`` case gives every row its
own files (hard links, so each is decoded: that case is bound by decoding, ~ms per file).
Each case runs in a fresh process (started from this small one: Linux carries a parent's
peak into a child's ``ru_maxrss``); the table gives wall and CPU time and the peak resident
memory (``resource.getrusage``) of that process.

Usage::

    .venv/bin/python bench/bench_validate.py [--rows 20000,200000] [--distinct 2000]
        [--output docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import _sections

SECTION = "validate"
NOTES = """\
Before the table was streamed (issue 26): 200 000 rows 14 min 55 s and 1.69 GB, 20 000 rows
101 s; 2 000 rows 19 s here. A profile of those 2 000 rows: decoding each row's image and
range map (55 %, though 10 files were named), moving the rig's camera model to every row's
joint angles (20 %), resolving every path with one `lstat` per component (16 %), the checked
quaternion conversion, and the whole table held at once (bytes, str, a UCS-4 StringIO, then
every Capture). Now each row is parsed and checked as it is read and only the cross-row state
is kept; each folder is resolved once; each distinct file is decoded once. The CPU column is
the comparable figure on this shared machine (the wall time includes waiting for a core).
With one file per row, validate is bound by decoding (~3.6 ms per row here for a 256x256 PNG
and a TIFF): 200 000 distinct rows would take ~12 min of CPU; the structural
checks (`validate_traverse(quick=True)`, what `run` checks first) skip decoding."""
SMALL = ["scenario.step_m=1.0", "scenario.target_range_m=3.0", "scenario.base_placement_moves=1"]
_CHILD = """
import json, resource, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from rovertrack.datasets.validate import validate_traverse
r = validate_traverse(sys.argv[1])
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"wall": wall, "cpu": cpu, "rss": rss, "ok": r.ok, "n": r.n_captures,
                  "problems": len(r.problems)}))
"""


def make_long(src: Path, dst: Path, n_rows: int, *, distinct: bool = False) -> None:
    """``dst``: ``src`` with its table repeated to ``n_rows`` rows (later times and frames)."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("captures.csv"))
    with open(src / "captures.csv", newline="") as f:
        head, *body = list(csv.reader(f))
    ti, fi = head.index("time_ns"), head.index("frame")
    files = [head.index("image"), head.index("depth")]
    t_span = max(int(r[ti]) for r in body) + 10**9
    f_span = max(int(r[fi]) for r in body) + 1
    with open(dst / "captures.csv", "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(head)
        for k in range(n_rows):
            rep, row = divmod(k, len(body))
            r = list(body[row])
            r[ti], r[fi] = str(int(r[ti]) + rep * t_span), str(int(r[fi]) + rep * f_span)
            if distinct and rep > 0:
                for col in files:
                    if r[col]:
                        p = Path(r[col])
                        r[col] = str(p.with_name(f"{p.stem}_{rep}{p.suffix}"))
                        os.link(dst / body[row][col], dst / r[col])
            out.writerow(r)


def measure(path: Path) -> dict[str, float]:
    res = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True
    )
    out: dict[str, float] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", default="20000,200000", help="Comma-separated table lengths.")
    parser.add_argument("--distinct", type=int, default=2000, help="Rows with their own files.")
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    lines = [
        f"`validate_traverse` of long tables built from a `small` traverse (10 rows, 256x256 px "
        f"12-bit PNG images and float32 TIFF range maps); each case in a fresh process. Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f} at start.",
        "",
        "| rows | files | wall, s | CPU, s | CPU per row, ms | peak RSS, MB | result |",
        "|---:|---|---:|---:|---:|---:|---|",
    ]
    cases = [(int(n), False) for n in args.rows.split(",") if n]
    if args.distinct > 0:
        cases.append((args.distinct, True))
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "small"
        # In its own process: this one stays small, as a child's ru_maxrss starts from it.
        sim = (
            "import sys; from rovertrack.sim.config import load_config; "
            "from rovertrack.sim.scenario import simulate; "
            f"simulate(load_config('small', seed=5, overrides={SMALL!r}), sys.argv[1])"
        )
        subprocess.run([sys.executable, "-c", sim, str(base)], check=True)
        for n, distinct in cases:
            case = Path(tmp) / f"t{n}{'d' if distinct else ''}"
            make_long(base, case, n, distinct=distinct)
            r = measure(case)
            shutil.rmtree(case)
            files = "one per row" if distinct else "10 images, 10 range maps, shared"
            result = "ok" if r["ok"] else f"{r['problems']} problems"
            lines.append(
                f"| {n} | {files} | {r['wall']:.1f} | {r['cpu']:.1f} | "
                f"{1e3 * r['cpu'] / n:.3f} | {r['rss'] / 2**20:.0f} | {result} |"
            )
            print(lines[-1], file=sys.stderr)
    lines += ["", NOTES]
    command = ".venv/bin/python bench/bench_validate.py --output docs/benchmarks.md"
    _sections.publish(
        "\n".join(lines), args.output, SECTION, title="validate: long tables", command=command
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
