"""What the Mars 2020 importer takes from one product: image, model, mast, time, site and drive.

A product is a raw image (PNG browse or ``.IMG``) with its ``-metadata.json`` (the raw-image
site's metadata, read by :mod:`rovertrack.calib.formats.m2020_json`) and/or its PDS4 label
(``.xml``, read with ``pds4_tools``); any one of the files names the product, the others are
found next to it (``X.png``, ``X-metadata.json``, ``X.xml``, ``X.IMG``).

* camera model: the delivered image's model (tiles and downsampled subframes as delivered), in
  the rover navigation frame, kept as the traverse's ``rover`` frame; a PDS4 label's
  ``geom:Camera_Model_Parameters`` must name ``ROVER_NAV_FRAME``. The label's model is used
  when both are given (the JSON's is the same model, printed with fewer digits).
* mast: ``mast_az`` / ``mast_el`` (degrees) or the label's RSM ``AZIMUTH-MEASURED`` /
  ``ELEVATION-MEASURED`` (radians) -> pan / tilt measured; positive clockwise / up.
* time: ``date_taken_utc`` or the label's ``start_date_time`` -> ``time_ns`` (UTC); with
  ``time_source="sclk"`` the spacecraft clock (``sclk``, ``msn:spacecraft_clock_start``).
* site, drive: ``site`` / ``drive`` or the label's ``geom:Motion_Counter``; the sequence from
  the image id (``..._N0320604NCAM08111_...``: site 32, drive 604, ``NCAM08111``).
* rover pose: only a PDS4 label has it (``geom:Coordinate_Space_Definition`` of the
  ``ROVER_NAV_FRAME`` in its ``SITE_FRAME``); the JSON has the rover's position ``xyz`` alone.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.formats import build_jpl_model
from rovertrack.calib.formats.m2020_json import ROVER_FRAME, parse_m2020_metadata
from rovertrack.datasets.importers.pds3_product import camera_name, utc_ns
from rovertrack.datasets.importers.rig import CameraView
from rovertrack.errors import DatasetError
from rovertrack.fileio import read_bytes
from rovertrack.geometry import R_from_q_wxyz, make_T, nearest_rotation

__all__ = ["M2020Product", "TimeSource", "m2020_camera", "product_files", "read_m2020_product"]

TimeSource = Literal["start_time", "sclk"]
_IMAGE_EXT = (".png", ".PNG", ".IMG", ".img")
_META = "-metadata.json"
# M2020 instruments not named like MSL's: Mastcam-Z (on the mast), the SuperCam RMI.
_M2020_CAMERAS = {"MCZ_LEFT": ("mastcamz_left", True), "MCZ_RIGHT": ("mastcamz_right", True)}
_SCLK = re.compile(r"([0-9]{1,15})(?:\.([0-9]{1,9}))?")
_IMAGE_ID = re.compile(r"_[A-Z_]([0-9]{3})([0-9]{4})([A-Z]{4}[0-9]{5})_")


def m2020_camera(instrument: str) -> tuple[str, bool | None]:
    """Camera name of a Mars 2020 ``instrument`` and whether it rides on the mast.

    >>> m2020_camera("NAVCAM_LEFT"), m2020_camera("MCZ_RIGHT"), m2020_camera("FRONT_HAZCAM_LEFT_A")
    (('navcam_left', True), ('mastcamz_right', True), ('hazcam_front_left', False))
    """
    key = instrument.strip().upper()
    return _M2020_CAMERAS.get(key) or camera_name(key)


def product_files(
    path: str | os.PathLike[str],
) -> tuple[str, Path | None, Path | None, Path | None]:
    """``(stem, image, metadata JSON, PDS4 label)`` of the product one of its files names."""
    p = Path(path)
    name = p.name
    stem = name[: -len(_META)] if name.endswith(_META) else p.stem
    folder = p.parent

    def sibling(*suffixes: str) -> Path | None:
        for s in suffixes:
            q = folder / f"{stem}{s}"
            if q.is_file():
                return q
        return None

    image = p if p.suffix in _IMAGE_EXT else sibling(*_IMAGE_EXT)
    meta = p if name.endswith(_META) else sibling(_META)
    label = p if p.suffix.lower() == ".xml" else sibling(".xml", ".XML")
    return stem, image, meta, label


@dataclass(frozen=True, eq=False)
class M2020Product:
    """What the importer takes from one Mars 2020 product (the image stays on disk).

    Attributes
    ----------
    stem : str
        The product's name (its files' common stem).
    image_path, metadata_path, label_path : pathlib.Path or None
    camera, instrument : str
    on_mast : bool
    time_ns : int
    site, drive : int or None
    sequence_id : str or None
    model_rover : CameraModel
        The delivered image's model in the rover frame (frame name ``"rover"``).
    pan_measured_rad, tilt_measured_rad : float
        NaN when not given.
    position_site_m : (3,) ndarray or None
        The JSON's ``xyz``: the rover's position, taken as in its site's ``SITE_FRAME``.
    T_site_from_rover : (4, 4) ndarray or None
        The PDS4 label's rover pose in ``SITE_FRAME`` ``site``.
    head_rover : (3,) ndarray or None
        The label's ``RSM_HEAD_FRAME`` origin in the rover frame.
    subframe_rect : (4,) tuple or None
        ``(first sample, first line, samples, lines)`` on the sensor, 1-based.
    scale_factor : int
    bits : int or None
        Sample bits from the label (``img:sample_bits``).
    """

    stem: str
    image_path: Path
    metadata_path: Path | None
    label_path: Path | None
    camera: str
    instrument: str
    on_mast: bool
    time_ns: int
    site: int | None
    drive: int | None
    sequence_id: str | None
    model_rover: CameraModel
    pan_measured_rad: float
    tilt_measured_rad: float
    position_site_m: FloatArray | None
    T_site_from_rover: FloatArray | None
    head_rover: FloatArray | None
    subframe_rect: tuple[float, float, float, float] | None
    scale_factor: int
    bits: int | None

    @property
    def path(self) -> Path:
        """The product's first file (the metadata, else the label, else the image)."""
        return self.metadata_path or self.label_path or self.image_path

    def view(self) -> CameraView:
        """The product's calibration, for :func:`~rovertrack.datasets.importers.nominal_rig`."""
        return CameraView(
            self.camera, self.model_rover, self.on_mast, self.pan_measured_rad,
            self.tilt_measured_rad, self.head_rover, (1.0, 1.0),
        )  # fmt: skip

    def image(self) -> NDArray[np.uint8] | NDArray[np.uint16]:
        """The image, 2-D uint8 or uint16 (colour read as BT.601 luma), of the model's size.

        Raises
        ------
        DatasetError
            If the image cannot be read, is not of integer samples or not of the model's size.
        """
        from rovertrack.datasets.images import read_image

        arr = read_image(self.image_path)
        if arr.dtype not in (np.uint8, np.uint16) or arr.ndim != 2:
            msg = f"{self.image_path}: {arr.dtype} {arr.shape} image: expected 8 or 16-bit grey"
            raise DatasetError(msg)
        w, h = self.model_rover.image_size
        if arr.shape != (h, w):
            src = self.metadata_path or self.label_path
            msg = (
                f"{self.image_path}: the image is {arr.shape[1]}x{arr.shape[0]} px, but "
                f"{src.name if src else 'its model'} says {w}x{h} (dimension)"
            )
            raise DatasetError(msg)
        return arr


# ------------------------------------------------------------------------ the JSON
def _int_key(doc: dict[str, Any], key: str, source: str) -> int | None:
    v = doc.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | str) or not str(v).strip().isdigit():
        msg = f"{source}: {key}: expected a non-negative integer, got {v!r}"
        raise DatasetError(msg)
    return int(v)


def _xyz(value: Any, source: str) -> FloatArray:
    """The rover position ``xyz``: ``"(x,y,z)"`` or ``[x, y, z]``, metres."""
    items = value if isinstance(value, list) else str(value).strip().strip("()").split(",")
    try:
        out = np.array([float(x) for x in items], dtype=np.float64)
    except (TypeError, ValueError):
        out = np.zeros(0)
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        msg = f"{source}: xyz: expected 3 numbers '(x,y,z)' (metres), got {value!r}"
        raise DatasetError(msg)
    return out


def _json_part(path: Path) -> tuple[dict[str, Any], Any]:
    import json

    text = read_bytes(path, what="the metadata file").decode("utf-8", errors="replace")
    meta = parse_m2020_metadata(text, source=str(path), frame=ROVER_FRAME)
    return json.loads(text), meta


# ------------------------------------------------------------------------ the PDS4 label
def _text(node: Any, path: str, source: str, *, required: bool = True) -> str | None:
    found = node.find(path)
    if found is None or found.text is None or not found.text.strip():
        if required:
            msg = f"{source}: missing {path}"
            raise DatasetError(msg)
        return None
    return str(found.text).strip()


def _number(node: Any, path: str, source: str) -> float:
    text = _text(node, path, source)
    try:
        x = float(str(text))
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        msg = f"{source}: {path}: expected a number, got {text!r}"
        raise DatasetError(msg)
    return x


def _vector(node: Any, path: str, names: tuple[str, str, str], source: str) -> list[float]:
    part = node.find(path)
    if part is None:
        msg = f"{source}: missing {path}"
        raise DatasetError(msg)
    return [_number(part, f"geom:{n}", f"{source}: {path}") for n in names]


def _indices(node: Any, item: str) -> dict[str, int]:
    out = {}
    for idx in node.findall(item):
        key = idx.findtext("geom:index_id")
        val = idx.findtext("geom:index_value_number")
        if key and val and val.strip().lstrip("-").isdigit():
            out[key.strip().upper()] = int(val)
    return out


def _descendant_text(node: Any, name: str) -> str:
    """Text of the first descendant named ``name`` in any namespace ("" if none).

    The PDS common namespace is the labels' default one, which pds4_tools' paths do not match
    reliably (``Local_Internal_Reference`` inside a ``geom:`` class), so its names are matched
    by their local part.
    """
    for e in node.iter():
        if str(e.tag).rsplit("}", 1)[-1] == name and e.text:
            return str(e.text).strip()
    return ""


def _quaternion_T(node: Any, source: str) -> FloatArray:
    """``T_reference_from_frame`` of a ``geom:Coordinate_Space_Definition``."""
    t = _vector(node, "geom:Vector_Origin_Offset", ("x_position", "y_position", "z_position"),
                source)  # fmt: skip
    q = node.find("geom:Quaternion_Plus_Direction")
    if q is None:
        msg = f"{source}: missing geom:Quaternion_Plus_Direction"
        raise DatasetError(msg)
    w, x, y, z = (_number(q, f"geom:{k}", source) for k in ("qcos", "qsin1", "qsin2", "qsin3"))
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.5:
        msg = (
            f"{source}: geom:Quaternion_Plus_Direction: not a unit quaternion ({w}, {x}, {y}, {z})"
        )
        raise DatasetError(msg)
    R = R_from_q_wxyz(np.array([w, x, y, z]) / n)  # qcos first: scalar first, as PDS3's
    return make_T(nearest_rotation(R), t)


def _label_part(path: Path) -> dict[str, Any]:
    """What the importer reads from a PDS4 label (see the module notes)."""
    try:
        from pds4_tools.reader.label_objects import Label  # heavy: only for labels
    except ImportError as err:  # pragma: no cover - a dependency of the package
        msg = f"{path}: reading PDS4 labels needs pds4_tools (pip install pds4-tools)"
        raise DatasetError(msg) from err
    src = str(path)
    try:
        label = Label.from_file(str(path))
    except Exception as err:  # pds4_tools raises plain exceptions for malformed XML
        msg = f"{src}: not a readable PDS4 label ({type(err).__name__}: {err})"
        raise DatasetError(msg) from err
    out: dict[str, Any] = {}
    cam = label.find(".//geom:Camera_Model_Parameters")
    if cam is None:
        msg = f"{src}: missing geom:Camera_Model_Parameters (the camera model)"
        raise DatasetError(msg)
    kind = str(_text(cam, "geom:model_type", src)).upper()
    if kind not in ("CAHV", "CAHVOR", "CAHVORE"):
        msg = f"{src}: geom:model_type: expected CAHV, CAHVOR or CAHVORE, got {kind!r}"
        raise DatasetError(msg)
    model = cam.find(f"geom:{kind}_Model")
    if model is None:
        msg = f"{src}: missing geom:Camera_Model_Parameters/geom:{kind}_Model"
        raise DatasetError(msg)
    where = f"{src}: geom:{kind}_Model"
    unit, pixel, pos = ("x_unit", "y_unit", "z_unit"), ("x_pixel", "y_pixel", "z_pixel"), (
        "x_position", "y_position", "z_position")  # fmt: skip
    vectors = {
        "C": _vector(model, "geom:Vector_Center", pos, where),
        "A": _vector(model, "geom:Vector_Axis", unit, where),
        "H": _vector(model, "geom:Vector_Horizontal", pixel, where),
        "V": _vector(model, "geom:Vector_Vertical", pixel, where),
    }
    mtype, linearity = None, None
    if kind in ("CAHVOR", "CAHVORE"):
        vectors["O"] = _vector(model, "geom:Vector_Optical", unit, where)
        vectors["R"] = _vector(model, "geom:Radial_Terms", ("c0", "c1", "c2"), where)
    if kind == "CAHVORE":
        vectors["E"] = _vector(model, "geom:Entrance_Terms", ("c0", "c1", "c2"), where)
        t = _number(model, "geom:cahvore_model_type", where)
        if t not in (1.0, 2.0, 3.0):
            msg = f"{where}: geom:cahvore_model_type: expected 1, 2 or 3, got {t}"
            raise DatasetError(msg)
        mtype = int(t)
        param = _number(model, "geom:cahvore_model_parameter", where)
        linearity = param if mtype == 3 else (1.0 if mtype == 1 else 0.0)
    frame = cam.findtext(
        "geom:Coordinate_Space_Reference/geom:Coordinate_Space_Indexed/"
        "geom:coordinate_space_frame_type"
    )
    if frame is not None and frame.strip() != ROVER_FRAME:
        msg = (
            f"{src}: geom:Camera_Model_Parameters: the model is in {frame.strip()!r}; only "
            f"{ROVER_FRAME} models can be imported"
        )
        raise DatasetError(msg)
    axes = label.findall(".//File_Area_Observational/Array_2D_Image/Axis_Array") or label.findall(
        ".//File_Area_Observational/Array_3D_Image/Axis_Array"
    )
    size = {str(a.findtext("axis_name")).strip().lower(): a.findtext("elements") for a in axes}
    try:
        width, height = int(str(size["sample"])), int(str(size["line"]))
    except (KeyError, ValueError) as err:
        msg = f"{src}: Array_2D_Image: expected Axis_Array elements for Line and Sample"
        raise DatasetError(msg) from err
    out["kind"], out["vectors"], out["size"] = kind, vectors, (width, height)
    out["model_type"], out["linearity"] = mtype, linearity
    out["instrument"] = label.findtext(".//img_surface:ops_instrument_key") or label.findtext(
        ".//Observing_System_Component/name"
    )
    out["start_time"] = label.findtext(".//Time_Coordinates/start_date_time")
    out["sclk"] = label.findtext(".//msn:spacecraft_clock_start")
    out["sequence_id"] = label.findtext(".//msn_surface:sequence_id")
    counter = label.find(".//geom:Motion_Counter")
    if counter is not None:
        idx = _indices(counter, "geom:Motion_Counter_Index")
        out["site"], out["drive"] = idx.get("SITE"), idx.get("DRIVE")
    for dev in label.findall(".//geom:Articulation_Device_Parameters"):
        if (dev.findtext("geom:device_id") or "").strip().upper() != "RSM":
            continue
        for a in dev.findall(".//geom:Device_Angle_Index"):
            key = (a.findtext("geom:index_id") or "").strip().upper()
            if key in ("AZIMUTH-MEASURED", "ELEVATION-MEASURED"):
                out[key] = _number(a, "geom:index_value_angle", f"{src}: RSM {key}")
    for cs in label.findall(".//geom:Coordinate_Space_Definition"):
        present = cs.find("geom:Coordinate_Space_Present/geom:Coordinate_Space_Indexed")
        name = None if present is None else present.findtext("geom:coordinate_space_frame_type")
        ref_node = cs.find("geom:Coordinate_Space_Reference")
        ref = "" if ref_node is None else _descendant_text(ref_node, "local_identifier_reference")
        if name and name.strip() == ROVER_FRAME and ref.strip().upper().startswith("SITE_FRAME"):
            out["T_site_from_rover"] = _quaternion_T(cs, f"{src}: {ROVER_FRAME} definition")
            out["pose_site"] = _indices(present, "geom:Coordinate_Space_Index").get("SITE")
        elif name and name.strip() == "RSM_HEAD_FRAME" and ref.strip().startswith(ROVER_FRAME):
            out["head_rover"] = _quaternion_T(cs, f"{src}: RSM_HEAD_FRAME definition")[:3, 3]
    sub = label.find(".//img:Imaging/img:Subframe")
    if sub is not None:
        out["subframe"] = tuple(
            _number(sub, f"img:{k}", f"{src}: img:Subframe")
            for k in ("first_sample", "first_line", "samples", "lines")
        )
    avg = label.find(".//img:Imaging/img:Downsampling/img:Pixel_Averaging_Dimensions")
    if avg is not None:
        out["scale"] = int(_number(avg, "img:width_pixels", f"{src}: img:Downsampling"))
    bits = label.findtext(".//img:Imaging/img:Sampling/img:sample_bits")
    out["bits"] = int(bits) if bits and bits.strip().isdigit() else None
    return out


# ------------------------------------------------------------------------ one product
def _time(value: Any, sclk: Any, source: str, time_source: TimeSource, where: str) -> int:
    if time_source == "sclk":
        # the count's decimal text, not a float: 726421425.133 s is not exact in binary
        m = _SCLK.fullmatch(str(sclk).strip()) if isinstance(sclk, str | int | float) else None
        if m is None or isinstance(sclk, bool):
            msg = (
                f"{source}: sclk: missing or not a clock count ({sclk!r}); "
                "try time source 'start_time'"
            )
            raise DatasetError(msg)
        return int(m.group(1)) * 10**9 + int((m.group(2) or "").ljust(9, "0"))
    t = utc_ns(str(value)) if value is not None else None
    if t is None:
        msg = f"{source}: {where}: missing or not a UTC time ({value!r}); try time source 'sclk'"
        raise DatasetError(msg)
    return t


def read_m2020_product(
    path: str | os.PathLike[str], *, time_source: TimeSource = "start_time"
) -> M2020Product:
    """Read what the importer needs from one Mars 2020 product (see the module notes).

    Parameters
    ----------
    path : str or path-like
        The image (``.png`` / ``.IMG``), its ``-metadata.json`` or its PDS4 ``.xml`` label.
    time_source : {"start_time", "sclk"}

    Raises
    ------
    DatasetError, CalibrationError
        Naming the file and the key: no image or no metadata next to it, a malformed model,
        a model not in the rover frame, no time, an unknown instrument.
    """
    stem, image, meta_path, label_path = product_files(path)
    where = Path(path)
    if image is None:
        msg = f"{where}: no image next to it ({stem}.png or {stem}.IMG)"
        raise DatasetError(msg)
    if meta_path is None and label_path is None:
        msg = f"{where}: no metadata next to it ({stem}{_META} or {stem}.xml)"
        raise DatasetError(msg)
    doc: dict[str, Any] = {}
    meta = None
    if meta_path is not None:
        doc, meta = _json_part(meta_path)
    lab = _label_part(label_path) if label_path is not None else {}
    src = str(meta_path or label_path)
    if lab:
        model = build_jpl_model(
            lab["kind"], lab["vectors"], width=lab["size"][0], height=lab["size"][1],
            frame="rover", model_type=lab["model_type"], linearity=lab["linearity"],
            source=f"{label_path}: geom:Camera_Model_Parameters",
        )  # fmt: skip
    else:
        assert meta is not None
        model = meta.model.transformed(np.eye(4), frame="rover")
    instrument = str(doc.get("instrument") or lab.get("instrument") or "").strip()
    if not instrument:
        msg = f"{src}: missing key 'instrument' (it names the camera)"
        raise DatasetError(msg)
    camera, mast = m2020_camera(instrument)
    if lab.get("start_time") and not doc.get("date_taken_utc"):
        t = _time(lab["start_time"], lab.get("sclk"), src, time_source, "start_date_time")
    else:
        t = _time(doc.get("date_taken_utc"), doc.get("sclk", lab.get("sclk")), src, time_source,
                  "date_taken_utc")  # fmt: skip
    site = _int_key(doc, "site", src) if "site" in doc else lab.get("site")
    drive = _int_key(doc, "drive", src) if "drive" in doc else lab.get("drive")
    seq = lab.get("sequence_id")
    m = _IMAGE_ID.search(str(doc.get("imageid") or stem))
    if seq is None and m is not None:
        seq = m.group(3)
    pan = meta.mast_az_rad if meta is not None and meta.mast_az_rad is not None else None
    tilt = meta.mast_el_rad if meta is not None and meta.mast_el_rad is not None else None
    pan = lab.get("AZIMUTH-MEASURED", pan)
    tilt = lab.get("ELEVATION-MEASURED", tilt)
    position = None if doc.get("xyz") is None else _xyz(doc["xyz"], src)
    if lab.get("T_site_from_rover") is not None and lab.get("pose_site") not in (None, site):
        msg = (
            f"{label_path}: the rover pose is in SITE_FRAME {lab['pose_site']}, the product's "
            f"site is {site}"
        )
        raise DatasetError(msg)
    rect = meta.subframe_rect if meta is not None else lab.get("subframe")
    scale = meta.scale_factor if meta is not None else int(lab.get("scale") or 1)
    return M2020Product(
        stem=stem, image_path=image, metadata_path=meta_path, label_path=label_path,
        camera=camera, instrument=instrument,
        on_mast=bool(mast) if mast is not None else pan is not None,
        time_ns=t, site=site, drive=drive, sequence_id=None if seq is None else str(seq),
        model_rover=model,
        pan_measured_rad=math.nan if pan is None else float(pan),
        tilt_measured_rad=math.nan if tilt is None else float(tilt),
        position_site_m=position, T_site_from_rover=lab.get("T_site_from_rover"),
        head_rover=lab.get("head_rover"), subframe_rect=rect, scale_factor=scale,
        bits=lab.get("bits"),
    )  # fmt: skip
