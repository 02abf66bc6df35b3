"""OpenCV FileStorage YAML calibration files (what ``cv2.FileStorage`` and the samples write).

A file holds a ``%YAML:1.0`` (OpenCV 3-4) or ``%YAML 1.2`` (OpenCV 5) header and matrices
tagged ``!!opencv-matrix`` with ``rows``, ``cols``, ``dt`` and row-major ``data``::

    %YAML:1.0
    ---
    image_width: 640
    image_height: 480
    camera_matrix: !!opencv-matrix
       rows: 3
       cols: 3
       dt: d
       data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]
    distortion_coefficients: !!opencv-matrix
       rows: 1
       cols: 5
       dt: d
       data: [ -0.3, 0.1, 0., 0., -0.02 ]

Keys read (aliases as calibration programs write them): ``camera_matrix`` (``K``,
``cameraMatrix``), ``distortion_coefficients`` (``D``, ``distCoeffs``), ``image_width`` and
``image_height`` (or ``image_size`` / ``imageSize`` as ``[w, h]`` or a 2-element matrix).
Optional: the camera's pose, either ``R`` and ``T`` in OpenCV's extrinsic convention
(``P_cam = R @ P_frame + T``, as ``solvePnP`` and ``stereoCalibrate`` give) or a 4x4
``T_frame_from_cam``; and ``frame``, the name of the frame. ``distortion_model: fisheye``
(or ``equidistant``) marks OpenCV's fisheye model (``cv2.fisheye``, 4 coefficients k1..k4), read
as a :class:`~rovertrack.calib.fisheye.FisheyeModel`. Other keys are ignored.

The text is parsed here with PyYAML's safe loader (the header and tag handled explicitly), not
with ``cv2.FileStorage``, so that every problem is a :class:`CalibrationError` naming the file
and the key or line. The helpers ``_load_mapping``, ``_matrix`` and ``_fmt`` are shared with
:mod:`rovertrack.calib.formats.ros_yaml`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from rovertrack import __version__
from rovertrack.calib.base import FloatArray
from rovertrack.calib.fisheye import FisheyeModel
from rovertrack.calib.pinhole import PinholeModel
from rovertrack.configvalues import add_number_resolver
from rovertrack.errors import CalibrationError

__all__ = ["format_opencv_yaml", "looks_like_opencv_yaml", "parse_opencv_yaml"]

_OPENCV_MATRIX_TAG = "tag:yaml.org,2002:opencv-matrix"
_OPENCV_ND_MATRIX_TAG = "tag:yaml.org,2002:opencv-nd-matrix"
_NUMBER = re.compile(r"^[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$")
_DT_CODES = frozenset("ucwsifdh")


class _OpenCVMatrix:
    """The mapping of an ``!!opencv-matrix`` or ``!!opencv-nd-matrix`` node.

    The first holds rows, cols, dt, data; the second (cv2 writes 1-D numpy arrays so)
    sizes, dt, data.
    """

    def __init__(self, fields: dict[Any, Any], *, nd: bool = False) -> None:
        self.fields = fields
        self.nd = nd


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, plus ``!!opencv-matrix`` and an error on duplicate keys."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:  # unhashable: the base class reports it
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping",
                        node.start_mark,
                        f"found duplicate key {key!r}",
                        key_node.start_mark,
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)  # type: ignore[arg-type]


def _construct_opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> _OpenCVMatrix:
    nd = node.tag == _OPENCV_ND_MATRIX_TAG
    if not isinstance(node, yaml.MappingNode):
        what = "!!opencv-nd-matrix" if nd else "!!opencv-matrix"
        raise yaml.constructor.ConstructorError(
            None, None, f"{what}: expected a mapping (dt, data and the sizes)", node.start_mark
        )
    return _OpenCVMatrix(loader.construct_mapping(node, deep=True), nd=nd)


_Loader.add_constructor(_OPENCV_MATRIX_TAG, _construct_opencv_matrix)
_Loader.add_constructor(_OPENCV_ND_MATRIX_TAG, _construct_opencv_matrix)
add_number_resolver(_Loader)  # 6e-1 and 1e12 are numbers, as in YAML 1.2


# --------------------------------------------------------------- shared helpers
def _load_mapping(text: str, *, source: str) -> dict[Any, Any]:
    """Parse YAML text whose top level is a mapping; a ``%YAML`` header line is blanked."""
    if not isinstance(text, str):
        msg = f"{source}: expected text, got {type(text).__name__}"
        raise CalibrationError(msg)
    text = text.removeprefix("\ufeff")
    lines = text.split("\n", 1)
    if lines[0].lstrip().startswith("%YAML"):
        # OpenCV writes "%YAML:1.0", which is not a valid YAML directive; keep line numbers.
        text = "\n" + (lines[1] if len(lines) > 1 else "")
    if not text.strip() or all(
        not ln.strip() or ln.lstrip().startswith("#") or ln.strip() == "---"
        for ln in text.splitlines()
    ):
        msg = f"{source}: empty file"
        raise CalibrationError(msg)
    try:
        doc = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = err.problem or err.context or "invalid YAML"
        msg = f"{source}: {where}invalid YAML: {problem}"
        raise CalibrationError(msg) from err
    except yaml.reader.ReaderError as err:  # a character YAML does not allow
        line = text.count("\n", 0, err.position) + 1
        msg = f"{source}: line {line}: invalid YAML: unacceptable character #x{err.character:04x}"
        raise CalibrationError(msg) from err
    except (yaml.YAMLError, ValueError, OverflowError, RecursionError) as err:
        # ReaderError (bad characters) and values the safe constructors reject (dates).
        msg = f"{source}: invalid YAML: {err}"
        raise CalibrationError(msg) from err
    if not isinstance(doc, dict):
        msg = f"{source}: expected a mapping at the top level, got {type(doc).__name__}"
        raise CalibrationError(msg)
    return doc


def _float(value: Any, key: str, *, source: str) -> float:
    """A finite float from a YAML value (numbers, and numeric strings such as ``1e-05``)."""
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        msg = f"{source}: {key}: expected a number, got {value!r}"
        raise CalibrationError(msg)
    if isinstance(value, str) and not _NUMBER.match(value.strip()):
        msg = f"{source}: {key}: expected a number, got {value!r}"
        raise CalibrationError(msg)
    try:
        out = float(value)
    except (ValueError, OverflowError) as err:
        msg = f"{source}: {key}: expected a finite number, got {value!r}"
        raise CalibrationError(msg) from err
    if not np.isfinite(out):
        msg = f"{source}: {key}: expected a finite number, got {value!r}"
        raise CalibrationError(msg)
    return out


def _int(value: Any, key: str, *, source: str, minimum: int = 0) -> int:
    """An integer ``>= minimum`` from a YAML value (integral floats such as ``640.`` allowed)."""
    number = _float(value, key, source=source)
    if number != int(number) or number < minimum:
        msg = f"{source}: {key}: expected an integer >= {minimum}, got {value!r}"
        raise CalibrationError(msg)
    return int(number)


def _get(doc: dict[Any, Any], keys: Sequence[str], *, source: str, required: bool = True) -> Any:
    """The value of the one key of ``keys`` present in ``doc`` (the first is the main name)."""
    found = [k for k in keys if k in doc]
    if len(found) > 1:
        msg = f"{source}: {found[0]}: given twice, as {' and '.join(found)}"
        raise CalibrationError(msg)
    if not found:
        if required:
            also = f" (or {' / '.join(keys[1:])})" if len(keys) > 1 else ""
            msg = f"{source}: {keys[0]}: missing key{also}"
            raise CalibrationError(msg)
        return None
    return doc[found[0]]


def _matrix(
    value: Any,
    key: str,
    *,
    source: str,
    shape: tuple[int, int] | None = None,
    tagged: bool | None = None,
) -> FloatArray:
    """A (rows, cols) float64 matrix from a ``{rows, cols, data}`` mapping.

    ``tagged`` True requires ``!!opencv-matrix`` (with ``dt``), False forbids the tag, None
    accepts both. ``shape`` checks the size.
    """
    is_tagged = isinstance(value, _OpenCVMatrix)
    if tagged is False and is_tagged:
        msg = f"{source}: {key}: unexpected !!opencv-matrix tag"
        raise CalibrationError(msg)
    nd = is_tagged and value.nd
    fields = value.fields if is_tagged else value
    if not isinstance(fields, dict):
        msg = f"{source}: {key}: expected a matrix (rows, cols, data), got {type(value).__name__}"
        raise CalibrationError(msg)
    for name in ("sizes", "dt", "data") if nd else ("rows", "cols", "data"):
        if name not in fields:
            msg = f"{source}: {key}.{name}: missing key"
            raise CalibrationError(msg)
    if nd:
        rows, cols = _nd_shape(fields["sizes"], f"{key}.sizes", source=source)
    else:
        rows = _int(fields["rows"], f"{key}.rows", source=source)
        cols = _int(fields["cols"], f"{key}.cols", source=source)
    if is_tagged or tagged:
        if "dt" not in fields:
            msg = f"{source}: {key}.dt: missing key"
            raise CalibrationError(msg)
        dt = fields["dt"]
        if not isinstance(dt, str) or len(dt) != 1 or dt not in _DT_CODES:
            msg = f"{source}: {key}.dt: expected a type code (u c w s i f d h), got {dt!r}"
            raise CalibrationError(msg)
    data = fields["data"]
    if data is None and rows * cols == 0:
        data = []
    if not isinstance(data, list):
        msg = f"{source}: {key}.data: expected a list of numbers, got {type(data).__name__}"
        raise CalibrationError(msg)
    if len(data) != rows * cols:
        msg = f"{source}: {key}.data: expected {rows * cols} numbers, got {len(data)}"
        raise CalibrationError(msg)
    if shape is not None and (rows, cols) != shape:
        msg = f"{source}: {key}: expected a {shape[0]}x{shape[1]} matrix, got {rows}x{cols}"
        raise CalibrationError(msg)
    out = np.array([_float(x, f"{key}.data[{i}]", source=source) for i, x in enumerate(data)])
    return out.reshape(rows, cols)


def _nd_shape(sizes: Any, key: str, *, source: str) -> tuple[int, int]:
    """``(rows, cols)`` of an n-d matrix of 1 (a row) or 2 dimensions."""
    if not isinstance(sizes, list) or len(sizes) not in (1, 2):
        msg = f"{source}: {key}: expected 1 or 2 sizes, got {sizes!r}"
        raise CalibrationError(msg)
    dims = [_int(n, f"{key}[{i}]", source=source) for i, n in enumerate(sizes)]
    return (1, dims[0]) if len(dims) == 1 else (dims[0], dims[1])


def _camera_matrix(
    K: FloatArray, key: str, *, source: str
) -> tuple[float, float, float, float, float]:
    """``(fx, fy, cx, cy, skew)`` of a 3x3 camera matrix, checking its fixed entries."""
    if K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        msg = (
            f"{source}: {key}: expected [[fx, skew, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}"
        )
        raise CalibrationError(msg)
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(K[0, 1])


# Where a PinholeModel's own error (named by its parameter) sits in the file.
_MODEL_KEYS = {
    "fx": "camera_matrix",
    "fy": "camera_matrix",
    "cx": "camera_matrix",
    "cy": "camera_matrix",
    "skew": "camera_matrix",
    "distortion": "distortion_coefficients",
    "image size": "image_width",
}


def _build(source: str, *, fisheye: bool = False, **kwargs: Any) -> PinholeModel | FisheyeModel:
    """Construct the model, prefixing its own errors with the file and the file's key."""
    fx, fy, cx, cy = (kwargs.pop(k) for k in ("fx", "fy", "cx", "cy"))
    try:
        if fisheye:
            return FisheyeModel(fx, fy, cx, cy, **kwargs)
        return PinholeModel(fx, fy, cx, cy, **kwargs)
    except CalibrationError as err:
        text = str(err)
        key = _MODEL_KEYS.get(text.split(":", 1)[0])
        msg = f"{source}: {key}: {text}" if key else f"{source}: {text}"
        raise CalibrationError(msg) from err


def _fmt(x: float) -> str:
    """Shortest round-trip text of a float that YAML 1.1 (PyYAML) and OpenCV read as a float."""
    s = repr(float(x))
    if "e" in s and "." not in s:
        mantissa, exponent = s.split("e")
        s = f"{mantissa}.0e{exponent}"
    return s


def _flow(values: FloatArray) -> str:
    return "[ " + ", ".join(_fmt(v) for v in np.asarray(values).ravel()) + " ]"


# ------------------------------------------------------------------- public API
def looks_like_opencv_yaml(text: str) -> bool:
    """True when ``text`` looks like an OpenCV FileStorage YAML file.

    It does when it has OpenCV's ``%YAML:`` header or an ``!!opencv-matrix`` tag; nothing
    is parsed.
    """
    return text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text


def parse_opencv_yaml(text: str, *, source: str) -> PinholeModel | FisheyeModel:
    """Read a pinhole (or fisheye) camera from OpenCV FileStorage YAML text.

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Name of the file, used in error messages.

    Returns
    -------
    PinholeModel or FisheyeModel
        With the pose from ``R``/``T`` or ``T_frame_from_cam`` (identity when absent); a
        :class:`FisheyeModel` for ``distortion_model: fisheye`` / ``equidistant``.

    Raises
    ------
    CalibrationError
        For any malformed input; the message starts with ``source`` and names the key or line.

    Examples
    --------
    >>> cam = parse_opencv_yaml(format_opencv_yaml(PinholeModel(
    ...     500.0, 500.0, 319.5, 239.5, distortion=(-0.3, 0.1, 0.0, 0.0, -0.02),
    ...     width=640, height=480)), source="cam.yaml")
    >>> cam.distortion_coefficients.tolist()
    [-0.3, 0.1, 0.0, 0.0, -0.02]
    >>> parse_opencv_yaml("image_width: 640", source="cam.yaml")
    Traceback (most recent call last):
    ...
    rovertrack.errors.CalibrationError: cam.yaml: camera_matrix: missing key (or K / cameraMatrix)
    """
    doc = _load_mapping(text, source=source)
    K = _matrix(
        _get(doc, ("camera_matrix", "K", "cameraMatrix"), source=source),
        "camera_matrix",
        source=source,
        shape=(3, 3),
    )
    fx, fy, cx, cy, skew = _camera_matrix(K, "camera_matrix", source=source)
    dist = _matrix(
        _get(doc, ("distortion_coefficients", "D", "distCoeffs"), source=source),
        "distortion_coefficients",
        source=source,
    )
    if dist.size and min(dist.shape) != 1:
        rows, cols = dist.shape
        msg = f"{source}: distortion_coefficients: expected 1xN or Nx1, got {rows}x{cols}"
        raise CalibrationError(msg)
    width, height = _image_size(doc, source=source)
    model_name = doc.get("distortion_model")
    if model_name not in (None, "fisheye", "equidistant", "pinhole"):
        msg = (
            f"{source}: distortion_model: expected fisheye, equidistant or pinhole,"
            f" got {model_name!r}"
        )
        raise CalibrationError(msg)
    frame = doc.get("frame")
    if frame is not None and not isinstance(frame, str):
        msg = f"{source}: frame: expected a frame name, got {frame!r}"
        raise CalibrationError(msg)
    return _build(
        source,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        skew=skew,
        distortion=dist.ravel(),
        width=width,
        height=height,
        T_frame_from_cam=_pose(doc, source=source),
        frame=frame,
        fisheye=model_name in ("fisheye", "equidistant"),
    )


def _image_size(doc: dict[Any, Any], *, source: str) -> tuple[int, int]:
    if "image_width" in doc or "image_height" in doc:
        w = _get(doc, ("image_width",), source=source)
        h = _get(doc, ("image_height",), source=source)
        return (
            _int(w, "image_width", source=source, minimum=1),
            _int(h, "image_height", source=source, minimum=1),
        )
    size = _get(doc, ("image_size", "imageSize"), source=source, required=False)
    if size is None:
        msg = f"{source}: image_width: missing key (or image_size / imageSize)"
        raise CalibrationError(msg)
    values: list[Any] | FloatArray
    if isinstance(size, _OpenCVMatrix | dict):
        values = _matrix(size, "image_size", source=source).ravel()
    elif isinstance(size, list):
        values = size
    else:
        msg = f"{source}: image_size: expected [width, height], got {size!r}"
        raise CalibrationError(msg)
    if len(values) != 2:
        msg = f"{source}: image_size: expected 2 numbers (width, height), got {len(values)}"
        raise CalibrationError(msg)
    return (
        _int(values[0], "image_size[0]", source=source, minimum=1),
        _int(values[1], "image_size[1]", source=source, minimum=1),
    )


def _pose(doc: dict[Any, Any], *, source: str) -> FloatArray:
    has_rt = "R" in doc or "T" in doc
    if has_rt and "T_frame_from_cam" in doc:
        msg = f"{source}: T_frame_from_cam: pose given twice (also as R and T)"
        raise CalibrationError(msg)
    if "T_frame_from_cam" in doc:
        return _matrix(doc["T_frame_from_cam"], "T_frame_from_cam", source=source, shape=(4, 4))
    if not has_rt:
        return np.eye(4)
    R = _matrix(_get(doc, ("R",), source=source), "R", source=source, shape=(3, 3))
    t = _matrix(_get(doc, ("T",), source=source), "T", source=source)
    if t.size != 3 or min(t.shape) != 1:
        msg = f"{source}: T: expected a 3x1 translation, got {t.shape[0]}x{t.shape[1]}"
        raise CalibrationError(msg)
    with np.errstate(all="ignore"):
        rotation = np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    if not rotation:
        msg = f"{source}: R: not a rotation matrix (R R^T != I or det R < 0)"
        raise CalibrationError(msg)
    # R, T map frame points into the camera: the camera's pose is the inverse.
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ t.ravel()
    return T


def _opencv_matrix_text(key: str, m: FloatArray) -> str:
    rows, cols = m.shape
    return (
        f"{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
        f"   data: {_flow(m) if m.size else '[]'}\n"
    )


def format_opencv_yaml(model: PinholeModel | FisheyeModel) -> str:
    """OpenCV FileStorage YAML text of a pinhole or fisheye model (``cv2.FileStorage`` reads it).

    Writes ``image_width``, ``image_height``, ``camera_matrix`` and
    ``distortion_coefficients`` (the ``n_distortion`` coefficients as 1xN; 0x0 when none;
    k1..k4 after ``distortion_model: fisheye`` for a fisheye model),
    and ``frame`` and ``T_frame_from_cam`` when the model has a frame or a pose. Floats are
    written to round-trip exactly.
    """
    parts = [
        "%YAML:1.0\n---\n",
        f"# {type(model).__name__} written by rovertrack {__version__}\n",
        f"image_width: {model.width}\nimage_height: {model.height}\n",
        _opencv_matrix_text("camera_matrix", model.K),
    ]
    if isinstance(model, FisheyeModel):
        parts.append("distortion_model: fisheye\n")
    d = model.distortion_coefficients
    parts.append(
        _opencv_matrix_text(
            "distortion_coefficients", d.reshape(1, -1) if d.size else d.reshape(0, 0)
        )
    )
    if model.frame is not None:
        parts.append(f"frame: {json.dumps(model.frame)}\n")
    if model.frame is not None or not np.array_equal(model.T_frame_from_cam, np.eye(4)):
        parts.append(_opencv_matrix_text("T_frame_from_cam", model.T_frame_from_cam))
    return "".join(parts)
