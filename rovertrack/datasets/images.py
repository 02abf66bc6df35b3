"""Image and range-map files of a traverse: read any supported format, write deterministically.

Formats, chosen by the file's extension (case-insensitive):

=================================  =========================================  ==============
extension                          read with                                  written
=================================  =========================================  ==============
``.png``                           OpenCV (8 or 16 bit)                       yes
``.tif`` ``.tiff``                 OpenCV (8 or 16 bit; float32 range maps)   yes
``.pgm`` ``.pnm``                  OpenCV (8 or 16 bit, binary)               yes
``.dng`` ``.cr2`` ``.nef`` ...     rawpy (LibRaw), see :data:`RAW_EXTENSIONS`  no
``.img``                           ``rovertrack.datasets.pds3_image``         no
=================================  =========================================  ==============

Every reader returns a 2-D single-channel array (``img[row, col]``). Trackers work on grey
images, so a colour file (3 or 4 channels, OpenCV's BGR(A) order) is converted to grey on read
with the ITU-R BT.601 luma weights ``Y = 0.299 R + 0.587 G + 0.114 B`` (``cv2.cvtColor``,
rounded to the file's integer type; an alpha channel is dropped). Camera RAW files are
demosaicked by LibRaw with the camera's white balance, no gamma (linear), no automatic
brightening, no rotation (pixels stay in sensor order, as calibrations are) and 16 bits, then
converted to grey with the same weights.

Writers produce the same bytes for the same array (fixed compression settings, no time stamps),
and write atomically. 12-bit data is stored in 16-bit files as values 0..4095.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from rovertrack.errors import DatasetError, RovertrackError, ShapeError
from rovertrack.fileio import atomic_write_bytes, open_input, read_bytes, reason

__all__ = [
    "IMAGE_EXTENSIONS",
    "PICTURE_EXTENSIONS",
    "RAW_EXTENSIONS",
    "WRITE_FORMATS",
    "check_picture_path",
    "read_depth",
    "read_image",
    "read_picture",
    "write_depth",
    "write_image",
    "write_picture",
]

#: Extensions of the pictures made for people (overlays, contact sheets): :func:`write_picture`.
PICTURE_EXTENSIONS = (".png", ".jpg", ".jpeg")

_OPENCV_EXTENSIONS = (".png", ".tif", ".tiff", ".pgm", ".pnm")
#: Camera RAW extensions read through rawpy (LibRaw).
RAW_EXTENSIONS = (
    ".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2", ".orf",
    ".rw2", ".raf", ".pef", ".srw", ".3fr", ".erf", ".kdc", ".mef", ".mos", ".raw",
)  # fmt: skip
_PDS3_EXTENSIONS = (".img",)
#: Every image extension :func:`read_image` reads.
IMAGE_EXTENSIONS = _OPENCV_EXTENSIONS + RAW_EXTENSIONS + _PDS3_EXTENSIONS

#: Format name -> (extension, OpenCV encoder parameters) for :func:`write_image`.
WRITE_FORMATS: dict[str, tuple[str, list[int]]] = {
    "png": (".png", [cv2.IMWRITE_PNG_COMPRESSION, 6]),
    "tiff": (".tif", [cv2.IMWRITE_TIFF_COMPRESSION, cv2.IMWRITE_TIFF_COMPRESSION_ADOBE_DEFLATE]),
    "pgm": (".pgm", [cv2.IMWRITE_PXM_BINARY, 1]),
}
_BY_EXTENSION = {".png": "png", ".tif": "tiff", ".tiff": "tiff", ".pgm": "pgm", ".pnm": "pgm"}


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own log while decoding (failures are reported as DatasetError)."""
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    if logging is None:  # pragma: no cover - every OpenCV 4/5 build has it
        yield
        return
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        logging.setLogLevel(level)


def _to_grey(img: NDArray[Any], path: Path) -> NDArray[Any]:
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        grey: NDArray[Any] = cv2.cvtColor(img, code)
        return grey
    msg = f"{path}: expected a single-channel (grey) or 3/4-channel image, got shape {img.shape}"
    raise DatasetError(msg)


def _read_opencv(path: Path, *, grey: bool = True) -> NDArray[Any]:
    data = np.frombuffer(read_bytes(path), dtype=np.uint8)  # a FIFO is refused, not waited on
    if data.size == 0:
        msg = f"{path}: empty file, expected a {path.suffix.lstrip('.').upper()} image"
        raise DatasetError(msg)
    with _quiet_opencv():
        try:
            img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        except cv2.error as err:
            img = None
            detail = f" ({str(err).strip().splitlines()[-1]})"
        else:
            detail = ""
    if img is None:
        msg = (
            f"{path}: cannot be decoded as a {path.suffix.lstrip('.').upper()} image "
            f"(truncated or corrupt){detail}"
        )
        raise DatasetError(msg)
    arr = np.asarray(img)
    return _to_grey(arr, path) if grey else arr


def _read_raw(path: Path) -> NDArray[Any]:
    try:
        rawpy = importlib.import_module("rawpy")
    except ImportError as err:
        msg = f"{path}: reading camera RAW files needs rawpy (pip install 'rovertrack[raw]')"
        raise DatasetError(msg) from err
    try:
        open_input(path).close()  # LibRaw would wait on a FIFO: refuse what is not a file
    except OSError as err:
        msg = f"{path}: cannot read the file ({reason(err)})"
        raise DatasetError(msg) from err
    try:
        with rawpy.imread(os.fspath(path)) as raw:
            rgb = raw.postprocess(
                gamma=(1.0, 1.0),
                no_auto_bright=True,
                output_bps=16,
                use_camera_wb=True,
                user_flip=0,
            )
    except (rawpy.LibRawError, OSError, ValueError) as err:
        msg = f"{path}: cannot be decoded as a camera RAW file ({type(err).__name__}: {err})"
        raise DatasetError(msg) from err
    # rawpy gives RGB; the grey weighting is the same as for colour files (R and B swapped in).
    grey: NDArray[Any] = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    return grey


def _read_pds3(path: Path) -> NDArray[Any]:
    name = "rovertrack.datasets.pds3_image"
    try:
        module = importlib.import_module(name)
    except ImportError as err:
        if getattr(err, "name", name) != name:
            raise
        msg = f"{path}: reading PDS3 .IMG products needs {name}, which is not installed"
        raise DatasetError(msg) from err
    try:
        img = np.asarray(module.read_pds3_image(path))
    except DatasetError:
        raise
    except RovertrackError as err:
        msg = f"{path}: cannot be read as a PDS3 image: {err}"
        raise DatasetError(msg) from err
    return _to_grey(img, path)


def read_image(path: str | os.PathLike[str]) -> NDArray[Any]:
    """Read an image file as a 2-D single-channel array.

    Parameters
    ----------
    path : str or path-like
        A PNG, TIFF or PGM file (8 or 16 bit), a camera RAW file (rawpy) or a PDS3 ``.IMG``
        product; the extension picks the reader (:data:`IMAGE_EXTENSIONS`).

    Returns
    -------
    (height, width) ndarray
        The stored type (``uint8`` / ``uint16`` for PNG, TIFF and PGM; ``uint16`` linear for
        RAW; what the PDS3 reader gives for ``.IMG``). Colour is converted to grey (module
        docstring).

    Raises
    ------
    DatasetError
        Naming the file: missing, unreadable, empty, not decodable (truncated or corrupt), an
        unknown extension, a missing optional reader.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = write_image(pathlib.Path(tmp) / "a.png", np.full((2, 3), 4095, np.uint16))
    ...     read_image(p).tolist()
    [[4095, 4095, 4095], [4095, 4095, 4095]]
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        msg = f"{p}: no such file" if not p.exists() else f"{p}: not a regular file"
        raise DatasetError(msg)
    if suffix in _OPENCV_EXTENSIONS:
        return _read_opencv(p)
    if suffix in RAW_EXTENSIONS:
        return _read_raw(p)
    if suffix in _PDS3_EXTENSIONS:
        return _read_pds3(p)
    msg = (
        f"{p}: unknown image extension {suffix or '(none)'!r}; known: {' '.join(IMAGE_EXTENSIONS)}"
    )
    raise DatasetError(msg)


def _encode(path: Path, image: NDArray[Any], fmt: str) -> bytes:
    ext, params = WRITE_FORMATS[fmt]
    with _quiet_opencv():
        try:
            ok, buf = cv2.imencode(ext, image, params)
        except cv2.error as err:
            msg = f"{path}: cannot encode a {image.dtype} image as {fmt}: {err}"
            raise DatasetError(msg) from err
    if not ok:  # pragma: no cover - OpenCV raises rather than returning False
        msg = f"{path}: cannot encode a {image.dtype} image as {fmt}"
        raise DatasetError(msg)
    return bytes(buf.tobytes())


def write_image(
    path: str | os.PathLike[str], image: NDArray[Any], *, format: str | None = None
) -> Path:
    """Write a 2-D ``uint8`` or ``uint16`` image atomically, with reproducible bytes.

    Parameters
    ----------
    path : str or path-like
        Target file; its folder must exist.
    image : (height, width) ndarray of uint8 or uint16
    format : {"png", "tiff", "pgm"}, optional
        Default: from the extension of ``path``.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ShapeError
        For an image that is not 2-D ``uint8`` / ``uint16``.
    DatasetError
        For an unknown format or extension.
    OutputError
        For a file that cannot be written (naming it and the reason).
    """
    p = Path(path)
    fmt = format if format is not None else _BY_EXTENSION.get(p.suffix.lower())
    if fmt not in WRITE_FORMATS:
        msg = f"{p}: cannot write images as {fmt or p.suffix!r}; formats: {sorted(WRITE_FORMATS)}"
        raise DatasetError(msg)
    arr = np.asarray(image)
    if arr.ndim != 2 or arr.dtype not in (np.uint8, np.uint16) or arr.size == 0:
        msg = f"image: expected a non-empty 2-D uint8 or uint16 array, got {arr.dtype} {arr.shape}"
        raise ShapeError(msg)
    data = _encode(p, np.ascontiguousarray(arr), str(fmt))
    atomic_write_bytes(p, data)  # OutputError: "<p>: cannot write the file (<reason>)"
    return p


def check_picture_path(path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path, if it names a picture :func:`write_picture` can write.

    Raises
    ------
    DatasetError
        For another extension.
    """
    p = Path(path)
    if p.suffix.lower() not in PICTURE_EXTENSIONS:
        msg = f"{p}: expected a .png or .jpg file name"
        raise DatasetError(msg)
    return p


def write_picture(
    path: str | os.PathLike[str], image: NDArray[Any], *, jpeg_quality: int = 88
) -> Path:
    """Write a picture for people (an overlay, a contact sheet) atomically, PNG or JPEG.

    Parameters
    ----------
    path : str or path-like
        Target file, ``.png`` or ``.jpg``; its folder must exist.
    image : (H, W) or (H, W, 3) ndarray of uint8
        Grey or BGR.
    jpeg_quality : int
        For ``.jpg``.

    Raises
    ------
    DatasetError
        For another extension or an image OpenCV cannot encode.
    OutputError
        For a file that cannot be written (naming it and the reason).
    """
    p = check_picture_path(path)
    params = [] if p.suffix.lower() == ".png" else [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
    with _quiet_opencv():
        try:
            ok, buf = cv2.imencode(p.suffix.lower(), np.ascontiguousarray(image), params)
        except cv2.error as err:
            msg = f"{p}: cannot encode the picture: {err}"
            raise DatasetError(msg) from err
    if not ok:  # pragma: no cover - OpenCV raises rather than returning False
        msg = f"{p}: cannot encode the picture"
        raise DatasetError(msg)
    atomic_write_bytes(p, bytes(buf.tobytes()))  # OutputError names the file and why
    return p


def read_picture(path: str | os.PathLike[str]) -> NDArray[np.uint8] | None:
    """A picture made for people (an overlay) as a BGR ``uint8`` (H, W, 3) array, or None when
    it is missing, not a regular file or cannot be decoded (readers of a run's outputs draw a
    placeholder instead)."""
    p = Path(path)
    try:
        img = _read_opencv(p, grey=False)
    except DatasetError:
        return None
    if img.dtype != np.uint8:
        return None
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim != 3 or img.shape[2] != 3:
        return None
    out: NDArray[np.uint8] = np.ascontiguousarray(img)
    return out


def write_depth(path: str | os.PathLike[str], range_m: NDArray[Any]) -> Path:
    """Write a range map (metres, NaN where nothing is hit) as a float32 TIFF, atomically.

    Parameters
    ----------
    path : str or path-like
        Target ``.tif`` / ``.tiff`` file.
    range_m : (height, width) array_like of float
        Converted to float32; NaN survives the round trip.
    """
    p = Path(path)
    if p.suffix.lower() not in (".tif", ".tiff"):
        msg = f"{p}: range maps are float32 TIFF files (.tif), got {p.suffix!r}"
        raise DatasetError(msg)
    arr = np.asarray(range_m)
    if arr.ndim != 2 or arr.size == 0 or not np.issubdtype(arr.dtype, np.floating):
        msg = f"depth_m: expected a non-empty 2-D float array, got {arr.dtype} {arr.shape}"
        raise ShapeError(msg)
    data = _encode(p, np.ascontiguousarray(arr, dtype=np.float32), "tiff")
    atomic_write_bytes(p, data)  # OutputError: "<p>: cannot write the file (<reason>)"
    return p


def read_depth(path: str | os.PathLike[str]) -> NDArray[np.float32]:
    """Read a float32 TIFF range map (metres, NaN where nothing is hit).

    Raises
    ------
    DatasetError
        For a missing or undecodable file, or one that is not a 2-D float32 image.
    """
    p = Path(path)
    if p.suffix.lower() not in (".tif", ".tiff"):
        msg = f"{p}: range maps are float32 TIFF files (.tif), got {p.suffix!r}"
        raise DatasetError(msg)
    if not p.is_file():
        msg = f"{p}: no such file" if not p.exists() else f"{p}: not a regular file"
        raise DatasetError(msg)
    img = _read_opencv(p, grey=False)
    if img.ndim != 2 or img.dtype != np.float32:
        msg = f"{p}: expected a single-channel float32 range map, got {img.dtype} {img.shape}"
        raise DatasetError(msg)
    out: NDArray[np.float32] = img
    return out
