"""The README's Python section runs as written (against a small simulated demo traverse)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MSL = ROOT.parent / "shared" / "data" / "real" / "msl" / "NRB_701383954RAS_F0933408NCAM00200M1.IMG"


def python_section() -> str:
    """The ```python block of the README's "## Python" section."""
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Python\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    assert len(blocks) == 1, "the Python section should hold one python block"
    return str(blocks[0])


def test_the_python_section_reads_as_one_block() -> None:
    code = python_section()
    compile(code, "README.md", "exec")
    for name in ("out/demo/traverse", MSL.name):
        assert name in code  # the paths the test provides below


@pytest.mark.skipif(not MSL.exists(), reason="../shared/data/real is absent")
def test_the_python_section_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import simulate

    # What the README assumes: `make demo`'s traverse (here the small preset, same layout) and
    # the MSL product in the working folder.
    simulate(load_config("small"), tmp_path / "out" / "demo" / "traverse")
    (tmp_path / MSL.name).symlink_to(MSL)
    monkeypatch.chdir(tmp_path)
    scope: dict[str, object] = {"__name__": "readme"}
    exec(compile(python_section(), str(README), "exec"), scope)
    # What the comments promise.
    assert scope["res"].status == "ok"  # type: ignore[attr-defined]
    uv = np.asarray(scope["uv"])
    assert uv.shape == (2, 2) and np.all(np.isfinite(uv))  # both points are in view
    assert np.asarray(scope["J"]).shape == (2, 2, 3)
    dirs = np.asarray(scope["dirs"])
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    assert scope["batch"].exit_code == 0  # type: ignore[attr-defined]
    assert len(scope["rows"]) > 0  # type: ignore[arg-type]
    assert (tmp_path / "out" / "run" / "report.html").is_file()
