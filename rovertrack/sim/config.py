"""Configuration of the simulator: nested frozen dataclasses, YAML files, ``--set key=value``.

Every parameter of a simulated traverse lives in one :class:`SimConfig` tree. A preset gives the
starting values (:data:`PRESETS`), a YAML file may change any of them, and ``--set`` overrides
change single keys by their dotted name (``scenario.step_m=0.7``). Values are checked against
the field's type and range; an unknown key or a bad value is a :class:`ConfigError` that names it
and lists the valid keys.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from rovertrack.configvalues import coerce, load_yaml, parse_value
from rovertrack.errors import ConfigError, RovertrackError
from rovertrack.fileio import read_text
from rovertrack.sim.render import RenderConfig
from rovertrack.sim.terrain import TerrainConfig

__all__ = [
    "DESIGNATION_KINDS",
    "PRESETS",
    "ConfigError",
    "RoverConfig",
    "ScenarioConfig",
    "SimConfig",
    "config_keys",
    "key_ranges",
    "load_config",
    "to_dict",
]


@dataclass(frozen=True)
class RoverConfig:
    """The simulated rover (:func:`rovertrack.sim.rover.default_rig`).

    Attributes
    ----------
    mast_width_px, mast_height_px, haz_width_px, haz_height_px : int
        Image sizes; the fields of view stay those of the default rig.
    mast_baseline_m, haz_baseline_m : float
        Stereo baselines, metres.
    rear_hazcams : bool
        Whether the rover also has a rear hazard camera pair (not imaged by the scenario).
    arm : bool
        Whether the logged rover carries the packaged instrument arm (``rover.arm``: its URDF
        on the ``arm_base`` frame); off in the presets, so their traverses stay as they were.
    image_bits : int
        Bit depth of the stored images.
    mast_head_rotation_rad, mast_head_offset_m, mast_stereo_rotation_rad : (3,) float
        Calibration error of the mast head as a whole (rotation vector and offset in the tilt
        frame) and of the right camera against the left (rotation vector, camera axes):
        :class:`~rovertrack.sim.rover.RigErrors`. The images come from the true rig, the
        traverse logs the calibrated (nominal) one.
    haz_rotation_rad, haz_offset_m : (3,) float
        Calibration error of the front hazard pair against the rover (rover frame).
    pan_bias_rad, tilt_bias_rad : float
        Joint zero offsets: the true angle is the encoders' plus this (never logged).
    """

    mast_width_px: int = 1024
    mast_height_px: int = 1024
    haz_width_px: int = 1024
    haz_height_px: int = 1024
    mast_baseline_m: float = 0.2
    haz_baseline_m: float = 0.1
    rear_hazcams: bool = False
    # Left out of to_dict (the provenance) while False: the presets' traverses keep their bytes.
    arm: bool = dataclasses.field(default=False, metadata={"omit_if_default": True})
    image_bits: int = 12
    mast_head_rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mast_head_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mast_stereo_rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    haz_rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    haz_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pan_bias_rad: float = 0.0
    tilt_bias_rad: float = 0.0


@dataclass(frozen=True)
class ScenarioConfig:
    """The traverse: target choice, stop-and-go approach, pose drift, pointing, base placement.

    Attributes
    ----------
    target_range_m : float
        Distance from the start to the designated target rock, metres.
    target_bearing_rad : float
        Direction of the target from the start, from the rover's forward axis (positive right).
    target_rock_diameter_m : (float, float)
        Diameters of rocks that may carry the target, metres.
    standoff_m : float
        Horizontal distance from the rover origin to the target at the handoff stop, metres:
        the target then lies in the front hazard cameras and the arm's workspace.
    step_m : float
        Length of one stop-and-go drive step, metres.
    max_step_height_m : float
        Rocks taller than this are obstacles the path avoids (Rocky 8: 0.2 m).
    rover_half_width_m : float
        Clearance kept between the rover's centre line and obstacles, metres.
    drift_fraction : float
        Standard deviation of the estimated position error per metre driven, per horizontal axis
        (0.02 = 2 % of distance travelled).
    heading_drift_rad_per_m : float
        Standard deviation of the heading error per metre driven, radians.
    attitude_sigma_rad : float
        Standard deviation of roll and pitch errors per step, radians (an IMU keeps them small).
    triangulation_sigma_px : float
        Matching error of the onboard stereo triangulation of the target, pixels; it sets the
        error of the target position the rover carries forward between stops.
    pointing_sigma_rad : float
        Standard deviation of the kinematic pointing error added to each commanded pan and tilt:
        the camera ends up this far from where the kinematic model says, unseen by the encoders.
    encoder_sigma_rad : float
        Noise of the measured (logged) joint angles about the commanded ones, radians.
    panorama_offset_px : (float, float)
        Where the panorama frame puts the target, relative to the image centre, pixels.
    base_placement_moves : int
        Number of base-placement motions after the handoff stop.
    base_placement_range_m : (float, float)
        Length range of each base-placement motion, metres.
    sun_azimuth_step_rad : float
        Change of the sun's azimuth from one stop to the next (0: a fixed sun).
    occluded_stops : tuple of int
        Approach stops at which a boulder is placed between the mast and the target.
    stop_interval_s : float
        Time between stops, seconds (frames within a stop are 1 s apart).
    designation_kind : str
        Where the scientist clicks: ``rock_face`` (60 % up the target rock's face),
        ``rock_top`` (just below its silhouette seen from the start), ``pebble`` (the face of a
        pebble of ``pebble_diameter_m``) or ``ground`` (textured ground, no rock).
    pebble_diameter_m : (float, float)
        Diameter range of the target pebble, metres.
    """

    target_range_m: float = 10.0
    target_bearing_rad: float = 0.0
    target_rock_diameter_m: tuple[float, float] = (0.25, 0.7)
    standoff_m: float = 1.0
    step_m: float = 0.5
    max_step_height_m: float = 0.2
    rover_half_width_m: float = 0.55
    drift_fraction: float = 0.02
    heading_drift_rad_per_m: float = 0.005
    attitude_sigma_rad: float = 0.0005
    triangulation_sigma_px: float = 0.3
    pointing_sigma_rad: float = 0.012
    encoder_sigma_rad: float = 0.0005
    panorama_offset_px: tuple[float, float] = (120.0, 60.0)
    base_placement_moves: int = 3
    base_placement_range_m: tuple[float, float] = (0.1, 0.3)
    sun_azimuth_step_rad: float = 0.0
    occluded_stops: tuple[int, ...] = ()
    stop_interval_s: float = 60.0
    designation_kind: str = "rock_face"
    pebble_diameter_m: tuple[float, float] = (0.05, 0.1)


@dataclass(frozen=True)
class SimConfig:
    """Everything that determines a simulated traverse (with the seed: byte for byte)."""

    name: str = "sim"
    seed: int = 0
    #: Which draw of the sensor noise: 0 is the seed's own; another number redraws only the
    #: image noise, with the field, poses, pointing and truth of the seed unchanged (to tell
    #: what an error owes to the noise from what it owes to the scene).
    noise_draw: int = 0
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    rover: RoverConfig = field(default_factory=RoverConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)


#: Where a scientist may designate the target (``scenario.designation_kind``).
DESIGNATION_KINDS = ("rock_face", "rock_top", "pebble", "ground")


def _norm_below(limit: float) -> Any:
    return lambda x: math.sqrt(sum(v * v for v in x)) <= limit


# Checks beyond the type: key -> (predicate, what is expected). Keys not listed only need the type.
_POSITIVE = (lambda x: x > 0, "a positive number")
_NON_NEGATIVE = (lambda x: x >= 0, "a number >= 0")
_RANGES: dict[str, tuple[Any, str]] = {
    "rover.mast_width_px": (lambda x: 16 <= x <= 8192, "an integer in [16, 8192]"),
    "rover.mast_height_px": (lambda x: 16 <= x <= 8192, "an integer in [16, 8192]"),
    "rover.haz_width_px": (lambda x: 16 <= x <= 8192, "an integer in [16, 8192]"),
    "rover.haz_height_px": (lambda x: 16 <= x <= 8192, "an integer in [16, 8192]"),
    "rover.mast_baseline_m": _POSITIVE,
    "rover.haz_baseline_m": _POSITIVE,
    "rover.image_bits": (lambda x: x in (8, 10, 12, 14, 16), "one of 8, 10, 12, 14, 16"),
    "scenario.target_range_m": (lambda x: 2.0 <= x <= 30.0, "a range in [2, 30] m"),
    "scenario.standoff_m": (lambda x: 0.6 <= x <= 2.0, "a distance in [0.6, 2.0] m"),
    "scenario.step_m": (lambda x: 0.05 <= x <= 5.0, "a step in [0.05, 5] m"),
    "scenario.max_step_height_m": _POSITIVE,
    "scenario.rover_half_width_m": _NON_NEGATIVE,
    "scenario.drift_fraction": _NON_NEGATIVE,
    "scenario.heading_drift_rad_per_m": _NON_NEGATIVE,
    "scenario.attitude_sigma_rad": _NON_NEGATIVE,
    "scenario.triangulation_sigma_px": _NON_NEGATIVE,
    "scenario.pointing_sigma_rad": _NON_NEGATIVE,
    "scenario.encoder_sigma_rad": _NON_NEGATIVE,
    "scenario.base_placement_moves": (lambda x: 0 <= x <= 20, "an integer in [0, 20]"),
    "scenario.stop_interval_s": _POSITIVE,
    "scenario.target_rock_diameter_m": (
        lambda x: 0 < x[0] < x[1],
        "[min, max] diameters with 0 < min < max",
    ),
    "scenario.base_placement_range_m": (
        lambda x: 0 < x[0] <= x[1],
        "[min, max] lengths with 0 < min <= max",
    ),
    "scenario.occluded_stops": (lambda x: all(s >= 1 for s in x), "approach stop indices >= 1"),
    "seed": (lambda x: x >= 0, "an integer >= 0"),
    "rover.mast_head_rotation_rad": (_norm_below(0.05), "a rotation vector of norm <= 0.05 rad"),
    "rover.mast_head_offset_m": (_norm_below(0.05), "an offset of norm <= 0.05 m"),
    "rover.mast_stereo_rotation_rad": (
        _norm_below(0.005),
        "a rotation vector of norm <= 0.005 rad (a rover's: <= 0.02 deg, 3.5e-4 rad)",
    ),
    "rover.haz_rotation_rad": (_norm_below(0.05), "a rotation vector of norm <= 0.05 rad"),
    "rover.haz_offset_m": (_norm_below(0.05), "an offset of norm <= 0.05 m"),
    "rover.pan_bias_rad": (lambda x: abs(x) <= 0.05, "a bias in [-0.05, 0.05] rad"),
    "rover.tilt_bias_rad": (lambda x: abs(x) <= 0.05, "a bias in [-0.05, 0.05] rad"),
    "scenario.designation_kind": (
        lambda x: x in DESIGNATION_KINDS,
        f"one of {', '.join(DESIGNATION_KINDS)}",
    ),
    "scenario.pebble_diameter_m": (
        lambda x: 0.01 <= x[0] <= x[1] <= 0.2,
        "[min, max] diameters with 0.01 <= min <= max <= 0.2 m",
    ),
    "render.albedo_source": (
        lambda x: bool(x),
        "builtin (procedural), skimage (scikit-image's photographs) or a folder of images",
    ),
    "render.albedo_texel_m": (lambda x: 1e-4 <= x <= 0.1, "metres per texel in [1e-4, 0.1]"),
    "render.albedo_seed": (lambda x: x >= 0, "an integer >= 0 (which photographs and offsets)"),
    "render.mipmap": (lambda x: True, "true (filter to the pixel footprint) or false"),
    "render.haze": (lambda x: 0 <= x <= 0.99, "the airlight fraction at 10 m, in [0, 0.99]"),
    "render.sun_elevation_rad": (
        lambda x: -math.pi / 2 <= x <= math.pi / 2,
        "an elevation in [-pi/2, pi/2] rad (the field preset draws 15-70 deg)",
    ),
    "terrain.rock_shapes": (
        lambda x: all(w >= 0 for w in x) and sum(x) > 0,
        "weights >= 0 of round, slab, block, buried rocks, not all 0",
    ),
    "noise_draw": (lambda x: x >= 0, "an integer >= 0"),
}

PRESETS: dict[str, dict[str, Any]] = {
    # The embedded default of `make demo`: a 10 m approach with 1024x1024 mast and hazard images.
    "demo": {"name": "demo"},
    # Fast, for tests: 256x256 images, a smaller and coarser field, a 5 m approach in 1 m steps.
    "small": {
        "name": "small",
        "terrain": {"size_m": 12.0, "resolution_m": 0.04, "max_rock_diameter_m": 0.8},
        "rover": {
            "mast_width_px": 256,
            "mast_height_px": 256,
            "haz_width_px": 256,
            "haz_height_px": 256,
        },
        "scenario": {
            "target_range_m": 5.0,
            "step_m": 1.0,
            "panorama_offset_px": [30.0, 15.0],
            "base_placement_moves": 2,
        },
    },
    # Scene families: photographs on the ground and rocks, rocks of several shapes, a sun at
    # 15-70 deg, haze, calibration errors and a designation kind, drawn per seed
    # (rovertrack.sim.field; the draws are config values, so the provenance records them).
    "field": {
        "name": "field",
        "render": {"albedo_source": "skimage"},
        "terrain": {"rock_abundance": 0.09},
    },
}

C = TypeVar("C")


def _fields(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def config_keys(cls: type = SimConfig, prefix: str = "") -> list[str]:
    """Every dotted key of a config tree, in declaration order."""
    keys: list[str] = []
    for name, tp in _fields(cls).items():
        if dataclasses.is_dataclass(tp):
            keys.extend(config_keys(tp, f"{prefix}{name}."))  # type: ignore[arg-type]
        else:
            keys.append(f"{prefix}{name}")
    return keys


def _check_range(key: str, value: Any) -> None:
    rule = _RANGES.get(key)
    if rule is not None and value is not None and not rule[0](value):
        msg = f"{key}: expected {rule[1]}, got {value!r}"
        raise ConfigError(msg)


def _unknown(key: str) -> ConfigError:
    return ConfigError(f"unknown key {key!r}; valid keys: {', '.join(config_keys())}")


def _build(cls: type[C], d: Mapping[str, Any], prefix: str, base: C) -> C:
    if not isinstance(d, Mapping):
        msg = f"{prefix.rstrip('.') or 'config'}: expected a mapping, got {d!r:.60}"
        raise ConfigError(msg)
    types_ = _fields(cls)
    changes: dict[str, Any] = {}
    for name, value in d.items():
        key = f"{prefix}{name}"
        if name not in types_:
            raise _unknown(key)
        tp = types_[name]
        if dataclasses.is_dataclass(tp):
            changes[name] = _build(tp, value, f"{key}.", getattr(base, name))  # type: ignore[arg-type]
        else:
            v = coerce(value, tp, key)
            _check_range(key, v)
            changes[name] = v
    try:
        return dataclasses.replace(base, **changes)  # type: ignore[type-var]
    except (ValueError, TypeError, RovertrackError) as err:
        # The stage's own dataclass rejected a combination of values (its message names it).
        msg = f"{prefix.rstrip('.') or 'config'}: {err}"
        raise ConfigError(msg) from err


def _parse_set(item: str) -> tuple[list[str], Any]:
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        msg = f"--set {item!r}: expected key=value, e.g. scenario.step_m=0.7"
        raise ConfigError(msg)
    return key.split("."), parse_value(key, text)


def _nest(parts: list[str], value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {parts[-1]: value}
    for p in reversed(parts[:-1]):
        out = {p: out}
    return out


def load_config(
    preset: str = "demo",
    *,
    config_file: str | Path | None = None,
    overrides: Iterable[str] = (),
    seed: int | None = None,
) -> SimConfig:
    """The configuration of a preset, changed by a YAML file, ``--set`` items and a seed.

    Parameters
    ----------
    preset : str
        A key of :data:`PRESETS`.
    config_file : path, optional
        A YAML file with a (partial) configuration tree.
    overrides : iterable of str
        ``key=value`` items with dotted keys; values are YAML scalars or lists.
    seed : int, optional
        Replaces ``seed``.

    Raises
    ------
    ConfigError
        Naming the preset, file, key or value that is wrong, and listing the valid ones.
    """
    if preset not in PRESETS:
        msg = f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}"
        raise ConfigError(msg)
    overrides = tuple(overrides)
    cfg = _load(PRESETS[preset], config_file, overrides, seed)
    if preset == "field":
        from rovertrack.sim.field import field_values

        # The seed's draws, then the file and --set items over them (what a user sets wins).
        base = _build(SimConfig, PRESETS[preset], "", SimConfig())
        drawn = _build(SimConfig, field_values(cfg.seed), "", base)
        cfg = _load(to_dict(drawn), config_file, overrides, seed)
    return cfg


def _load(
    preset: Mapping[str, Any],
    config_file: str | Path | None,
    overrides: tuple[str, ...],
    seed: int | None,
) -> SimConfig:
    cfg = _build(SimConfig, preset, "", SimConfig())
    if config_file is not None:
        path, text = read_text(config_file, error=ConfigError, what="the config file")
        try:
            doc = load_yaml(text)
        except yaml.YAMLError as err:
            msg = f"{path}: not valid YAML: {err}"
            raise ConfigError(msg) from err
        try:
            cfg = _build(SimConfig, doc or {}, "", cfg)
        except ConfigError as err:
            msg = f"{path}: {err}"
            raise ConfigError(msg) from err
    valid = set(config_keys())
    for item in overrides:
        parts, value = _parse_set(item)
        if ".".join(parts) not in valid:
            raise _unknown(".".join(parts))
        cfg = _build(SimConfig, _nest(parts, value), "", cfg)
    if seed is not None:
        cfg = _build(SimConfig, {"seed": seed}, "", cfg)
    return cfg


def key_ranges() -> dict[str, str]:
    """What each checked key expects (``rovertrack simulate --list-keys`` prints it)."""
    return {k: text for k, (_, text) in _RANGES.items()}


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config tree as plain values (tuples become lists), for YAML and provenance."""

    def plain(x: Any) -> Any:
        if isinstance(x, tuple):
            return [plain(v) for v in x]
        return x

    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if f.metadata.get("omit_if_default") and v == f.default:
            continue
        out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else plain(v)
    return out
