"""Readers of terrain files for one-camera designation: meshes (PLY/OBJ) and DEMs (GeoTIFF).

* :func:`read_mesh`: a triangle mesh through Open3D (``sim`` extra), vertices in metres.
* :func:`read_dem`: a GeoTIFF height grid through ``tifffile`` (already installed with
  scikit-image): the first band, its ``ModelPixelScale`` + ``ModelTiepoint`` (or an axis-aligned
  ``ModelTransformation``) and ``GDAL_NODATA``. Only projected grids in metres are accepted;
  a geographic (degree) DEM is refused with the command that fixes it.

Both return plain arrays; :mod:`rovertrack.pointing.range_sources` makes the surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import DatasetError

__all__ = ["DemGrid", "read_dem", "read_mesh"]


def read_mesh(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices ``(V, 3)`` (metres) and triangles ``(F, 3)`` of a PLY or OBJ mesh.

    Raises
    ------
    DatasetError
        Naming the file: missing, another suffix, unreadable or without triangles.
    """
    p = Path(path)
    if p.suffix.lower() not in (".ply", ".obj"):
        msg = f"{p}: expected a .ply or .obj terrain mesh"
        raise DatasetError(msg)
    if not p.is_file():
        msg = f"{p}: no such mesh file"
        raise DatasetError(msg)
    try:
        import open3d as o3d
    except ImportError as err:
        msg = f"{p}: reading a mesh needs open3d (pip install 'rovertrack[sim]'): {err}"
        raise DatasetError(msg) from err
    mesh = o3d.io.read_triangle_mesh(p)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.triangles, dtype=np.int64)
    if len(F) == 0 or len(V) < 3:
        msg = f"{p}: no triangles read (an unreadable file, or a point cloud)"
        raise DatasetError(msg)
    if not np.all(np.isfinite(V)):
        msg = f"{p}: vertices with non-finite coordinates"
        raise DatasetError(msg)
    return V, F


@dataclass(frozen=True)
class DemGrid:
    """A DEM's heights and the map coordinates of its pixel centres.

    Attributes
    ----------
    heights : (H, W) ndarray of float64, metres up (NaN where no data)
    x_east_m : (W,) ndarray of float64, metres
    y_north_m : (H,) ndarray of float64, metres
    """

    heights: NDArray[np.float64]
    x_east_m: NDArray[np.float64]
    y_north_m: NDArray[np.float64]


def _geo(meta: dict[str, Any], key: str) -> Any:
    v = meta.get(key)
    return getattr(v, "value", v)


def read_dem(path: str | Path) -> DemGrid:
    """The height grid of a GeoTIFF DEM in a projected coordinate system (metres).

    Pixel centres: ``x = x0 + (j + s) * sx``, ``y = y0 - (i + s) * sy`` with ``s = 0.5`` for
    ``PixelIsArea`` rasters (the tie point at a pixel's corner, GDAL's default) and 0 for
    ``PixelIsPoint``. ``GDAL_NODATA`` and non-finite heights become NaN.

    Raises
    ------
    DatasetError
        Naming the file: missing, not a GeoTIFF, geographic (degrees), rotated, not a 2-D
        single band.
    """
    import tifffile

    p = Path(path)
    if not p.is_file():
        msg = f"{p}: no such DEM file"
        raise DatasetError(msg)
    try:
        with tifffile.TiffFile(p) as tif:
            if not tif.is_geotiff:
                msg = f"{p}: not a GeoTIFF (no ModelPixelScale / ModelTiepoint tags)"
                raise DatasetError(msg)
            meta = dict(tif.geotiff_metadata or {})
            page = tif.pages[0]
            Z = np.asarray(page.asarray(), dtype=np.float64)
            tag = page.tags.get(42113)  # type: ignore[union-attr]
            nodata = None if tag is None else str(tag.value).strip("\x00 ")
    except (OSError, ValueError, tifffile.TiffFileError) as err:
        msg = f"{p}: unreadable GeoTIFF: {err}"
        raise DatasetError(msg) from err
    if Z.ndim == 3 and Z.shape[-1] == 1:
        Z = Z[..., 0]
    if Z.ndim != 2 or min(Z.shape) < 2:
        msg = f"{p}: expected one band of at least 2x2 heights, got shape {Z.shape}"
        raise DatasetError(msg)
    if int(_geo(meta, "GTModelTypeGeoKey") or 1) == 2:
        msg = (
            f"{p}: a geographic DEM (degrees); reproject it to a projected grid in metres "
            "(e.g. gdalwarp -t_srs <a local UTM or equirectangular CRS>)"
        )
        raise DatasetError(msg)
    shift = 0.0 if int(_geo(meta, "GTRasterTypeGeoKey") or 1) == 2 else 0.5
    if "ModelTransformation" in meta:
        M = np.asarray(meta["ModelTransformation"], dtype=np.float64).reshape(4, 4)
        if abs(M[0, 1]) > 0 or abs(M[1, 0]) > 0:
            msg = f"{p}: a rotated ModelTransformation is not supported; warp it north-up"
            raise DatasetError(msg)
        sx, sy, x0, y0 = M[0, 0], -M[1, 1], M[0, 3], M[1, 3]
    elif "ModelPixelScale" in meta and "ModelTiepoint" in meta:
        scale, tie = meta["ModelPixelScale"], meta["ModelTiepoint"]
        sx, sy = float(scale[0]), float(scale[1])
        i, j, x, y = (float(v) for v in tie[:2] + tie[3:5])
        x0, y0 = x - i * sx, y + j * sy
    else:
        msg = f"{p}: a GeoTIFF without ModelPixelScale + ModelTiepoint or ModelTransformation"
        raise DatasetError(msg)
    if not (math.isfinite(sx) and math.isfinite(sy) and sx > 0 and sy > 0):
        msg = f"{p}: expected positive pixel sizes, got ({sx}, {sy})"
        raise DatasetError(msg)
    if nodata:
        try:
            Z[np.equal(Z, float(nodata))] = np.nan
        except ValueError as err:
            msg = f"{p}: GDAL_NODATA {nodata!r} is not a number"
            raise DatasetError(msg) from err
    Z[~np.isfinite(Z)] = np.nan
    H, W = Z.shape
    xs = x0 + (np.arange(W) + shift) * sx
    ys = y0 - (np.arange(H) + shift) * sy
    return DemGrid(Z, xs, ys)
