"""rovertrack.registration imports Open3D only inside the functions that need it."""

from __future__ import annotations


def test_import_is_cheap() -> None:
    """`import rovertrack.registration` does not import Open3D."""
    import subprocess
    import sys

    code = "import sys, rovertrack.registration; print('open3d' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
