"""JPL's mrcal as an independent reference implementation, through the system python3.

Debian's ``python3-mrcal`` is installed for ``/usr/bin/python3``, not for the project's virtual
environment, so the reference runs in a subprocess: we write the model as a ``.cahvor`` text
file (mrcal reads CAHV, CAHVOR and ``CAHVORE3,<linearity> = general``), send the points as
``.npy`` bytes on stdin and read the pixels back the same way.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

SYSTEM_PYTHON = "/usr/bin/python3"

_SCRIPT = r"""
import io, sys
import numpy as np
import mrcal
m = mrcal.cameramodel(sys.argv[1])
pts = np.load(io.BytesIO(sys.stdin.buffer.read()))
op = sys.argv[2]
if op == "project":
    out = mrcal.project(mrcal.transform_point_rt(m.extrinsics_rt_fromref(), pts), *m.intrinsics())
else:
    v_cam = mrcal.unproject(pts, *m.intrinsics(), normalize=True)
    out = mrcal.rotate_point_r(m.extrinsics_rt_toref()[:3], v_cam)
buf = io.BytesIO(); np.save(buf, np.asarray(out, dtype=np.float64))
sys.stdout.buffer.write(buf.getvalue())
"""


def mrcal_available() -> bool:
    """True when the system python3 can import mrcal."""
    if shutil.which(SYSTEM_PYTHON) is None:
        return False
    res = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import mrcal"], capture_output=True, timeout=60, check=False
    )
    return res.returncode == 0


def _run(model_text: str, arr: NDArray[np.float64], op: str) -> NDArray[np.float64]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.cahvor"
        path.write_text(model_text)
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(arr, dtype=np.float64))
        res = subprocess.run(
            [SYSTEM_PYTHON, "-c", _SCRIPT, str(path), op],
            input=buf.getvalue(),
            capture_output=True,
            timeout=120,
            check=False,
        )
    if res.returncode != 0:
        msg = f"mrcal failed: {res.stderr.decode(errors='replace')[-2000:]}"
        raise RuntimeError(msg)
    return np.asarray(np.load(io.BytesIO(res.stdout)), dtype=np.float64)


def mrcal_project(model_text: str, points_ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """Project (N, 3) points given in the model's reference frame with mrcal: (N, 2) pixels."""
    return _run(model_text, points_ref, "project")


def mrcal_unproject(model_text: str, pixels: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit ray directions (N, 3), in the reference frame, of (N, 2) pixels, by mrcal."""
    return _run(model_text, pixels, "unproject")


def cahvor_text(
    c: NDArray[np.float64],
    a: NDArray[np.float64],
    h: NDArray[np.float64],
    v: NDArray[np.float64],
    o: NDArray[np.float64] | None = None,
    r: NDArray[np.float64] | None = None,
    e: NDArray[np.float64] | None = None,
    *,
    linearity: float | None = None,
    width: int = 1024,
    height: int = 1024,
) -> str:
    """A ``.cahvor`` text as mrcal reads it (written here, independently of rovertrack)."""
    if e is not None:
        head = f"Model = CAHVORE3,{linearity!r} = general"
    elif o is not None:
        head = "Model = CAHVOR = perspective, distortion"
    else:
        head = "Model = CAHV = perspective, linear"
    lines = [head, f"Dimensions = {width} {height}"]
    for key, vec in (("C", c), ("A", a), ("H", h), ("V", v), ("O", o), ("R", r), ("E", e)):
        if vec is not None:
            lines.append(f"{key} = " + " ".join(repr(float(x)) for x in vec))
    return "\n".join(lines) + "\n"
