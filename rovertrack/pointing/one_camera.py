"""One-camera designation of a traverse's capture: the range source chosen, read and applied.

:func:`range_source_for` picks the source of a capture without a stereo partner: the one given
(``--range-m`` / ``--mesh`` / ``--dem``, or the manifest's ``designation.range``), else the
capture's range map (its ``depth`` column) with :data:`DEFAULT_DEPTH_SIGMA_M`, else none.
:func:`designate_one_camera` reads what the source needs (the range map; the mesh or DEM file,
once per file through :mod:`rovertrack.datasets.terrain`) and calls
:mod:`rovertrack.pointing.range_sources`.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

from rovertrack.datasets.schema import RANGE_SOURCES, RangeSpec
from rovertrack.errors import ConfigError
from rovertrack.pointing.designation import Designation3D
from rovertrack.pointing.range_sources import (
    TriangleSurface,
    designate_at_range,
    designate_from_range_map,
    designate_on_surface,
)

if TYPE_CHECKING:
    from rovertrack.datasets import Capture, Traverse

__all__ = [
    "DEFAULT_DEPTH_SIGMA_M",
    "check_range_spec",
    "designate_one_camera",
    "range_source_for",
    "terrain_surface",
]

#: Range sigma of a range map that states none, metres: a stereo range map's few centimetres
#: at the ranges a rover designates (a simulated map is exact; a real one is not).
DEFAULT_DEPTH_SIGMA_M = 0.05


def check_range_spec(spec: RangeSpec, where: str = "range") -> RangeSpec:
    """``spec`` checked (known source, sigma >= 0, a positive stated range, a file).

    Raises
    ------
    ConfigError
        Naming ``where`` and the field.
    """
    if spec.source not in RANGE_SOURCES:
        msg = f"{where}.source: expected one of {list(RANGE_SOURCES)}, got {spec.source!r}"
        raise ConfigError(msg)
    if not (math.isfinite(spec.sigma_m) and spec.sigma_m >= 0):
        msg = f"{where}.sigma_m: expected a number of metres >= 0, got {spec.sigma_m!r}"
        raise ConfigError(msg)
    if spec.source == "stated" and not (math.isfinite(spec.range_m) and spec.range_m > 0):
        msg = f"{where}.range_m: expected a positive number of metres, got {spec.range_m!r}"
        raise ConfigError(msg)
    if spec.source in ("mesh", "dem") and not spec.path:
        msg = f"{where}.path: a {spec.source} source needs its file"
        raise ConfigError(msg)
    return spec


def range_source_for(
    tr: Traverse, cap: Capture, given: RangeSpec | None = None
) -> RangeSpec | None:
    """The range source of a one-camera designation of ``cap``: ``given``, else the
    manifest's ``designation.range`` when ``cap`` is the designated capture, else the range
    map of the capture (sigma :data:`DEFAULT_DEPTH_SIGMA_M`), else None."""
    if given is not None:
        return check_range_spec(given)
    des = tr.designation
    if (
        des is not None
        and des.range is not None
        and (des.frame, des.camera)
        == (
            cap.frame,
            cap.camera,
        )
    ):
        return check_range_spec(des.range, "designation.range")
    if cap.depth is not None:
        return RangeSpec("depth", DEFAULT_DEPTH_SIGMA_M)
    return None


@functools.lru_cache(maxsize=4)
def _surface(path: str, mtime_ns: int, kind: str, sigma_m: float, origin: Any) -> TriangleSurface:
    from rovertrack.datasets.terrain import read_dem, read_mesh
    from rovertrack.pointing.range_sources import dem_surface

    if kind == "mesh":
        V, F = read_mesh(path)
        return TriangleSurface(V, F, sigma_m, kind="mesh", source=path)
    g = read_dem(path)
    return dem_surface(
        g.heights, g.x_east_m, g.y_north_m, sigma_m=sigma_m, origin_enu_m=origin, source=path
    )


def terrain_surface(spec: RangeSpec, root: Path | None = None) -> TriangleSurface:
    """The mesh or DEM of ``spec`` (its path relative to ``root``, the traverse folder, when
    not absolute), read once per file and modification time.

    Raises
    ------
    DatasetError
        The file is missing or unreadable (naming it).
    """
    check_range_spec(spec)
    assert spec.path is not None
    p = Path(spec.path)
    if not p.is_absolute() and root is not None:
        p = root / p
    mtime = p.stat().st_mtime_ns if p.is_file() else -1  # a missing file: the reader says so
    return _surface(str(p), mtime, spec.source, spec.sigma_m, spec.origin_enu_m)


def designate_one_camera(
    tr: Traverse,
    cap: Capture,
    pixel: ArrayLike,
    spec: RangeSpec,
    *,
    sigma_px: float = 0.3,
    pose_cov: ArrayLike | None = None,
) -> Designation3D:
    """Locate ``pixel`` of ``cap`` in 3D from one camera and the range source ``spec``.

    The camera's model in the rover frame (at the capture's joint angles) and the estimated
    pose give the ray; ``pose_cov`` (e.g. ``cap.pose_cov_est``) is added to ``cov_world``.

    Returns
    -------
    Designation3D
        ``method`` is ``spec.source``; a ``depth`` source on a capture without a range map is
        the failure ``"no_range_map"``.

    Raises
    ------
    ConfigError, DatasetError, ShapeError
        A bad spec, an unreadable file, a pixel outside the image.
    """
    from rovertrack.pointing.designation import _as_pixel, _failure

    check_range_spec(spec)
    model = tr.camera_model(cap, "rover")
    T = cap.T_world_from_rover_est
    if spec.source == "stated":
        return designate_at_range(
            model, pixel, spec.range_m, spec.sigma_m, sigma_px=sigma_px,
            T_world_from_rover=T, pose_cov=pose_cov,
        )  # fmt: skip
    if spec.source == "depth":
        depth = tr.depth(cap)
        if depth is None:
            return _failure("no_range_map", _as_pixel(pixel, model), method="depth")
        return designate_from_range_map(
            model, depth, pixel, range_sigma_m=spec.sigma_m, sigma_px=sigma_px,
            T_world_from_rover=T, pose_cov=pose_cov,
        )  # fmt: skip
    surface = terrain_surface(spec, Path(tr.path))
    return designate_on_surface(
        model, pixel, surface, sigma_px=sigma_px, T_world_from_rover=T, pose_cov=pose_cov
    )
