"""Cut a simulated traverse down: drop cameras (a mast partner, the whole mast), move the
designation, drop the range maps. For the one-camera and mastless tests."""

from __future__ import annotations

import csv
import io
import shutil
from pathlib import Path
from typing import Any

import yaml


def cut_traverse(
    src: Path,
    dst: Path,
    *,
    drop: tuple[str, ...] = (),
    no_mast: bool = False,
    designation: dict[str, Any] | None = None,
    drop_depth: bool = False,
) -> Path:
    """A copy of the traverse ``src`` at ``dst`` without the cameras ``drop`` (their frames,
    pairs and rows); ``no_mast`` also drops the pan/tilt frames (``rover.mast: null``);
    ``designation`` replaces the manifest's; ``drop_depth`` empties the ``depth`` column."""
    shutil.copytree(src, dst)
    man = yaml.safe_load((dst / "traverse.yaml").read_text())
    rover = man["rover"]
    gone = set(drop) | ({"pan", "tilt"} if no_mast else set())
    rover["frames"] = {k: v for k, v in rover["frames"].items() if k not in gone}
    rover["cameras"] = {k: v for k, v in rover["cameras"].items() if k not in gone}
    rover["stereo_pairs"] = {
        k: v for k, v in rover.get("stereo_pairs", {}).items() if not set(v) & gone
    }
    if no_mast:
        rover["mast"] = None
    if designation is not None:
        man["designation"] = designation
    (dst / "traverse.yaml").write_text(yaml.safe_dump(man, sort_keys=False))
    rows = list(csv.DictReader(io.StringIO((dst / "captures.csv").read_text())))
    keep = [r for r in rows if r["camera"] not in gone]
    if drop_depth:
        for r in keep:
            r["depth"] = ""
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(keep)
    (dst / "captures.csv").write_text(out.getvalue())
    return dst
