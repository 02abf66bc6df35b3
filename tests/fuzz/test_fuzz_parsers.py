"""Hypothesis feeds the traverse readers damaged files: the manifest (traverse.yaml),
captures.csv, camera-model files inside a traverse, PDS3 / VICAR image labels, PNG / TIFF
images and range maps, tracker parameter files and ``--set`` values.

Every case must end with a valid result or a :class:`~rovertrack.errors.RovertrackError`
subclass naming the file: never another exception, never a hang (each call runs under a
wall-clock guard), never a numpy warning (warnings are errors in the test run). The camera
model text parsers on their own are fuzzed in tests/calib/test_parser_fuzz.py; here they are
reached through a traverse.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rovertrack.calib.formats.cmod import format_cmod
from rovertrack.calib.formats.m2020_json import format_m2020_json
from rovertrack.calib.formats.pds3 import format_pds3_label
from rovertrack.calib.io import read_camera_model
from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.datasets.images import read_depth, read_image, write_depth, write_image
from rovertrack.datasets.pds3_image import read_pds3_image
from rovertrack.errors import RovertrackError
from rovertrack.tracking.params import TrackerParams, load_params
from tests.datasets import write_small_traverse
from tests.datasets.test_pds3_image import write_img, write_vic
from tests.fuzz import bounded
from tests.support.mutations import mutated

# ROVERTRACK_FUZZ_EXAMPLES=500 for a deeper local search (CI: 40, derandomized: the same
# examples every run).
FUZZ = settings(
    max_examples=int(os.environ.get("ROVERTRACK_FUZZ_EXAMPLES", "40")),
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)
T = TypeVar("T")


@pytest.fixture(scope="module")
def source() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield write_small_traverse(Path(tmp) / "t", frames=2)


@pytest.fixture(scope="module")
def work() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


def fresh(source: Path, work: Path) -> Path:
    """A copy of the small traverse in ``work`` (replacing the last one)."""
    dst = work / "t"
    if dst.exists():
        shutil.rmtree(dst)
    return Path(shutil.copytree(source, dst))


def ends_well(fn: Callable[[], T]) -> T | RovertrackError:
    """``fn()``'s result or the RovertrackError it raised; anything else fails the test."""
    try:
        return bounded(fn)
    except RovertrackError as err:
        assert str(err).strip() and "\n" not in str(err).strip(), repr(err)  # one line
        return err


def check_traverse(path: Path) -> None:
    """open_traverse reads it or raises a RovertrackError; validate_traverse never raises and
    agrees: a traverse that opens may still have file problems, one that does not is not ok."""
    opened = ends_well(lambda: open_traverse(path))
    report = bounded(lambda: validate_traverse(path))
    if isinstance(opened, RovertrackError):
        assert not report.ok, (str(opened), report.format())
    else:
        assert report.n_captures == len(opened.captures)
        report.format()


# ------------------------------------------------------------------------------ traverse.yaml
def _seed(source: Path, name: str) -> str:
    return (source / name).read_text()


@FUZZ
@given(data=st.data())
def test_manifest(source: Path, work: Path, data: st.DataObject) -> None:
    text = data.draw(mutated([_seed(source, "traverse.yaml")]))
    path = fresh(source, work)
    (path / "traverse.yaml").write_text(text, encoding="utf-8", errors="surrogatepass")
    check_traverse(path)


# ------------------------------------------------------------------------------ captures.csv
CSV_TOKENS = ["", ",", ",,", '"', '""', "\n", "\r\n", "nan", "inf", "-1", "1e999", "9" * 40,
              "0x10", "1_000", "+5", " 7 ", "mast_left", "visible", "outside", "../x.png",
              "/etc/passwd", "images", "a\\b", "\x00", "\ufeff"]  # fmt: skip


@st.composite
def damaged_table(draw: st.DrawFn, text: str) -> str:
    """captures.csv with whole cells replaced (by tokens or another cell) or text mutations."""
    if draw(st.booleans()):
        return draw(mutated([text]))
    rows = [line.split(",") for line in text.splitlines()]
    for _ in range(draw(st.integers(1, 5))):
        r = draw(st.integers(0, len(rows) - 1))
        c = draw(st.integers(0, len(rows[r]) - 1))
        other = rows[draw(st.integers(0, len(rows) - 1))]
        cell = other[draw(st.integers(0, len(other) - 1))]
        rows[r][c] = draw(st.sampled_from(CSV_TOKENS) | st.just(cell) | st.text(max_size=6))
    return "\n".join(",".join(r) for r in rows) + "\n"


@FUZZ
@given(data=st.data())
def test_captures_csv(source: Path, work: Path, data: st.DataObject) -> None:
    text = data.draw(damaged_table(_seed(source, "captures.csv")))
    path = fresh(source, work)
    (path / "captures.csv").write_text(text, encoding="utf-8", errors="surrogatepass")
    check_traverse(path)


@settings(FUZZ, max_examples=max(FUZZ.max_examples // 2, 1))
@given(data=st.data(), raw=st.binary(max_size=400))
def test_captures_csv_bytes(source: Path, work: Path, data: st.DataObject, raw: bytes) -> None:
    head = _seed(source, "captures.csv").encode()
    cut = data.draw(st.integers(0, len(head)))
    path = fresh(source, work)
    (path / "captures.csv").write_bytes(head[:cut] + raw)  # any bytes after a prefix
    check_traverse(path)


# ------------------------------------------------------------------------------ camera files
def _camera_seeds(source: Path) -> list[tuple[str, str]]:
    model = read_camera_model(source / "cameras" / "mast_left.cahvor")
    return [
        (".cahvor", format_cmod(model)),
        (".LBL", format_pds3_label(model)),
        (".json", format_m2020_json(model)),
    ]


@FUZZ
@given(data=st.data())
def test_camera_model_in_a_traverse(source: Path, work: Path, data: st.DataObject) -> None:
    suffix, seed = data.draw(st.sampled_from(_camera_seeds(source)))
    text = data.draw(mutated([seed]))
    path = fresh(source, work)
    model = path / "cameras" / "mast_left.cahvor"
    model.write_text(text, encoding="utf-8", errors="surrogatepass")
    check_traverse(path)
    result = ends_well(lambda: read_camera_model(model.rename(model.with_suffix(suffix))))
    if not isinstance(result, RovertrackError):
        assert result.width > 0 and result.height > 0


# ------------------------------------------------------------------------------ image labels
@pytest.fixture(scope="module")
def label_seeds(work: Path) -> list[bytes]:
    rng = np.random.default_rng(3)
    cube = rng.integers(0, 4096, (1, 6, 5)).astype(np.int16)
    write_img(work / "a.IMG", cube, "MSB_INTEGER", 16)
    write_img(work / "b.IMG", cube, "LSB_UNSIGNED_INTEGER", 16, storage="BIL", prefix=2)
    write_vic(work / "c.VIC", cube, "HALF", "int16")
    return [(work / n).read_bytes() for n in ("a.IMG", "b.IMG", "c.VIC")]


@st.composite
def damaged_bytes(draw: st.DrawFn, seeds: list[bytes]) -> bytes:
    """A seed with its label text mutated (keeping the data after it) or bytes flipped."""
    seed = draw(st.sampled_from(seeds))
    split = max(seed.rfind(b"END"), 0) + 3
    if draw(st.booleans()):
        label = seed[:split].decode("latin-1")
        return draw(mutated([label])).encode("latin-1", errors="replace") + seed[split:]
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255))
    return bytes(data[: draw(st.integers(0, len(data)))] if draw(st.booleans()) else data)


@FUZZ
@given(data=st.data())
def test_image_labels(work: Path, label_seeds: list[bytes], data: st.DataObject) -> None:
    raw = data.draw(damaged_bytes(label_seeds))
    path = work / f"fuzz{data.draw(st.sampled_from(['.IMG', '.VIC', '.img']))}"
    path.write_bytes(raw)
    for read in (read_pds3_image, read_image):
        img = ends_well(lambda read=read: read(path))  # type: ignore[misc]
        if not isinstance(img, RovertrackError):
            assert img.ndim == 2 and img.size > 0


# ------------------------------------------------------------------------------ images
@pytest.fixture(scope="module")
def image_seeds(work: Path) -> dict[str, bytes]:
    rng = np.random.default_rng(4)
    write_image(work / "s.png", rng.integers(0, 4096, (12, 9)).astype(np.uint16))
    write_image(work / "s.tif", rng.integers(0, 255, (12, 9)).astype(np.uint8))
    write_depth(work / "d.tif", rng.random((12, 9)).astype(np.float32))
    return {n: (work / n).read_bytes() for n in ("s.png", "s.tif", "d.tif")}


@FUZZ
@given(data=st.data())
def test_images_and_range_maps(
    work: Path, image_seeds: dict[str, bytes], data: st.DataObject
) -> None:
    name = data.draw(st.sampled_from(sorted(image_seeds)))
    raw = bytearray(image_seeds[name])
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(1, len(raw)))
    path = work / f"fuzz_{name}"
    path.write_bytes(bytes(raw[:cut]))
    reader = read_depth if name.startswith("d") else read_image
    img = ends_well(lambda: reader(path))
    if not isinstance(img, RovertrackError):
        assert img.ndim == 2 and img.size > 0


# ------------------------------------------------------------------------------ parameters
PARAM_SEED = """\
ncc_min_score: 6e-1
lk_levels: 3
lk_template_half_px: [4, 5, 6]
lk_step_limit_px: 2.0
"""
SET_VALUES = ["ncc_min_score=6e-1", "lk_levels=1e1", "lk_levels=3.5", "ncc_min_score=1e999",
              "ncc_min_score=nan", "lk_template_half_px=[4, 5]", "lk_template_half_px=[]",
              "nosuchkey=1", "=", "lk_levels", "lk_levels=", "ncc_min_score=-inf",
              "lk_levels=999999999999999999999", "ncc_level=-1"]  # fmt: skip


@FUZZ
@given(text=mutated([PARAM_SEED]), sets=st.lists(st.sampled_from(SET_VALUES), max_size=2))
def test_tracker_parameters(work: Path, text: str, sets: list[str]) -> None:
    path = work / "params.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    params = ends_well(lambda: load_params(path, sets))
    if not isinstance(params, RovertrackError):
        assert isinstance(params, TrackerParams)


def test_bounded_fails_a_hang() -> None:
    import time

    with pytest.raises(AssertionError, match="did not end within"):
        bounded(lambda: time.sleep(5), seconds=0.2)
