"""The search space of a tuning sweep: which tracker parameters vary, and over which ranges.

A search-space file is a YAML mapping of :class:`~rovertrack.tracking.params.TrackerParams`
field names to ranges (``docs/tuning.md``; the shipped default is ``default_space.yaml`` next to
this module, :func:`default_space_path`)::

    ncc_min_score: {type: float, low: 0.3, high: 0.85}
    lk_step_limit_px: {type: float, low: 0.5, high: 4.0, log: true}
    lk_levels: {type: int, low: 1, high: 3}
    lk_combine: {type: categorical, choices: [median, largest]}
    lk_template_half_px: {type: int, low: 3, high: 12, scales: [1.0, 1.333, 1.667]}
    lk_affine: true          # a plain value: fixed for every trial, not searched

Tuple-valued parameters (``lk_template_half_px``) have two encodings: ``type: int`` with
``scales`` searches one integer ``s`` and makes the sizes ``round(s * scale)`` (duplicates
dropped: ``s = 6`` with the scales above gives ``(6, 8, 10)``), so the sampler sees an ordered
number; ``type: categorical`` with lists as choices (``[[4, 6], [6, 8, 10]]``) searches the
lists given (optuna stores each as the string ``"4,6"``).

Every range is checked when the file is read (:func:`load_space`): an unknown parameter, an
unknown key, ``low >= high``, a log range with ``low <= 0``, a step that does not divide the
range, or an end point or choice that ``TrackerParams`` would reject is a
:class:`~rovertrack.errors.ConfigError` naming the file and the parameter. Combinations that
only fail together (``ncc_template_half_px`` below 2 px at ``ncc_level``, a minimum search
window above the maximum) are found per trial: :meth:`SearchSpace.params_for` raises, and the
objective records the trial as infeasible.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml

from rovertrack.configvalues import load_yaml, show
from rovertrack.errors import ConfigError
from rovertrack.fileio import read_text
from rovertrack.tracking.params import TrackerParams

__all__ = ["KINDS", "ParamSpec", "SearchSpace", "default_space_path", "load_space", "parse_space"]

#: The ``type`` of a searched parameter.
KINDS = ("float", "int", "categorical")
Kind = Literal["float", "int", "categorical"]
_KEYS = ("type", "low", "high", "log", "step", "choices", "scales")
_HINTS = get_type_hints(TrackerParams)
_FIELDS = [f.name for f in dataclasses.fields(TrackerParams)]
# Values that satisfy every cross-field rule of TrackerParams, so that one field's value can be
# checked on its own (its range, not its combination with the defaults of the others).
_PERMISSIVE: dict[str, Any] = {
    "ncc_level": 0,
    "ncc_template_half_px": 256,
    "min_search_half_px": 1.0,
    "max_search_half_px": 4096.0,
}


def default_space_path() -> Path:
    """The shipped default search space (``rovertrack/tuning/default_space.yaml``)."""
    return Path(__file__).with_name("default_space.yaml")


def _is_tuple(name: str) -> bool:
    return get_origin(_HINTS[name]) is tuple


def _base_type(name: str) -> Any:
    tp = _HINTS[name]
    return get_args(tp)[0] if get_origin(tp) is tuple else tp


def _encode_choice(value: Any) -> Any:
    """A YAML choice as optuna stores it: lists become ``"4,6"`` (optuna takes scalars only)."""
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    return value


@dataclass(frozen=True)
class ParamSpec:
    """The range of one searched parameter (see the module docstring for the file format).

    Attributes
    ----------
    name : str
        A :class:`~rovertrack.tracking.params.TrackerParams` field.
    kind : {"float", "int", "categorical"}
        How optuna samples it.
    low, high : float or int, optional
        Inclusive bounds (float and int).
    log : bool
        Sample uniformly in the logarithm (float and int, ``low > 0``).
    step : float or int, optional
        Grid spacing from ``low`` (float and int; not with ``log``).
    choices : tuple, optional
        The values of a categorical parameter, as the file gives them (lists for tuples).
    scales : tuple of float, optional
        For a tuple parameter of ``kind="int"``: the sizes are ``round(s * scale)``.
    """

    name: str
    kind: Kind
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] | None = None
    scales: tuple[float, ...] | None = None

    def suggest(self, trial: Any) -> Any:
        """The raw value optuna's ``trial`` samples (an int base, a float, a stored choice)."""
        if self.kind == "categorical":
            assert self.choices is not None
            return trial.suggest_categorical(self.name, [_encode_choice(c) for c in self.choices])
        assert self.low is not None and self.high is not None
        if self.kind == "int":
            step = 1 if self.step is None else int(self.step)
            return trial.suggest_int(
                self.name, int(self.low), int(self.high), step=step, log=self.log
            )
        return trial.suggest_float(
            self.name, float(self.low), float(self.high), step=self.step, log=self.log
        )

    def decode(self, raw: Any) -> Any:
        """The ``TrackerParams`` value of a raw (stored) value.

        Examples
        --------
        >>> spec = ParamSpec("lk_template_half_px", "int", 3, 12, scales=(1.0, 1.333, 1.667))
        >>> spec.decode(6)
        (6, 8, 10)
        >>> ParamSpec("lk_template_half_px", "categorical", choices=([4, 6], [8])).decode("4,6")
        (4, 6)
        """
        if self.kind == "categorical":
            assert self.choices is not None
            for c in self.choices:
                if _encode_choice(c) == raw:
                    return tuple(c) if isinstance(c, (list, tuple)) else c
            msg = f"{self.name}: stored value {show(raw)} is not one of the choices"
            raise ConfigError(msg)
        if self.scales is not None:
            return tuple(dict.fromkeys(round(int(raw) * s) for s in self.scales))
        return int(raw) if self.kind == "int" else float(raw)

    def encode(self, value: Any) -> Any | None:
        """The raw value that decodes to ``value``, or None when the range does not hold it."""
        if self.kind == "categorical":
            assert self.choices is not None
            for c in self.choices:
                if self.decode(_encode_choice(c)) == value:
                    return _encode_choice(c)
            return None
        assert self.low is not None and self.high is not None
        if self.scales is not None:
            for base in range(int(self.low), int(self.high) + 1):
                if self.decode(base) == tuple(value):
                    return base
            return None
        if not self.low <= value <= self.high:
            return None
        if self.step is not None:
            k = (value - self.low) / self.step
            if abs(k - round(k)) > 1e-9:
                return None
        return int(value) if self.kind == "int" else float(value)

    def to_dict(self) -> dict[str, Any]:
        """The file's spelling of this range (only the keys that are set)."""
        out: dict[str, Any] = {"type": self.kind}
        for key in ("low", "high", "step"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.log:
            out["log"] = True
        if self.choices is not None:
            out["choices"] = [list(c) if isinstance(c, tuple) else c for c in self.choices]
        if self.scales is not None:
            out["scales"] = list(self.scales)
        return out


@dataclass(frozen=True)
class SearchSpace:
    """Searched parameters and fixed ones; :meth:`params_for` turns a trial into parameters.

    Attributes
    ----------
    parameters : tuple of ParamSpec
        The searched parameters, in file order.
    fixed : dict
        Parameters set for every trial (the rest keep the ``TrackerParams`` defaults).
    source : str
        Where the space came from (a file name), for messages.
    """

    parameters: tuple[ParamSpec, ...]
    fixed: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    source: str = "space"

    @property
    def names(self) -> list[str]:
        """The searched parameter names."""
        return [p.name for p in self.parameters]

    def suggest(self, trial: Any) -> dict[str, Any]:
        """Raw values for every searched parameter, sampled by an optuna trial."""
        return {p.name: p.suggest(trial) for p in self.parameters}

    def decode(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        """``TrackerParams`` values of the searched parameters in ``raw`` (optuna's params)."""
        specs = {p.name: p for p in self.parameters}
        return {k: specs[k].decode(v) for k, v in raw.items() if k in specs}

    def params_for(self, raw: Mapping[str, Any], where: str = "trial") -> TrackerParams:
        """The parameters of a trial: defaults, then the fixed values, then the decoded ones.

        Raises
        ------
        ConfigError
            When the combination is rejected (e.g. ``ncc_template_half_px`` under 2 px at
            ``ncc_level``), naming ``where``.
        """
        return TrackerParams().updated({**self.fixed, **self.decode(raw)}, where)

    def encode(self, params: TrackerParams) -> dict[str, Any]:
        """Raw values of ``params`` for the searched parameters whose range holds them."""
        out = {}
        for p in self.parameters:
            raw = p.encode(getattr(params, p.name))
            if raw is not None:
                out[p.name] = raw
        return out

    def to_dict(self) -> dict[str, Any]:
        """The space as a search-space file would write it (fixed values plain)."""
        out: dict[str, Any] = {p.name: p.to_dict() for p in self.parameters}
        for k, v in self.fixed.items():
            out[k] = list(v) if isinstance(v, tuple) else v
        return out

    def fingerprint(self) -> str:
        """A short hash of the ranges and fixed values (not of the file's name or comments)."""
        text = json.dumps(self.to_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def load_space(path: str | os.PathLike[str] | None = None) -> SearchSpace:
    """Read and check a search-space file (None: the shipped default).

    Raises
    ------
    ConfigError
        ``"<file>: <parameter>: expected ..., got ..."``: unreadable file, bad YAML, unknown
        parameter or key, invalid range, a value ``TrackerParams`` rejects.

    Examples
    --------
    >>> space = load_space()
    >>> "ncc_min_score" in space.names
    True
    """
    p = default_space_path() if path is None else Path(path)
    _, text = read_text(p, error=ConfigError, what="the search-space file")
    try:
        doc = load_yaml(text)
    except yaml.YAMLError as err:
        msg = f"{p}: not valid YAML: {err}"
        raise ConfigError(msg) from err
    return parse_space(doc, str(p))


def parse_space(doc: Any, where: str = "space") -> SearchSpace:
    """A :class:`SearchSpace` from a parsed search-space mapping (see :func:`load_space`).

    Examples
    --------
    >>> parse_space({"ncc_min_score": {"type": "float", "low": 0.9, "high": 0.5}}, "s.yaml")
    Traceback (most recent call last):
    ...
    rovertrack.errors.ConfigError: s.yaml: ncc_min_score: expected low < high, got low=0.9, high=0.5
    """
    if not isinstance(doc, Mapping) or not doc:
        msg = f"{where}: expected a mapping of tracker parameter names to ranges, got {show(doc)}"
        raise ConfigError(msg)
    specs: list[ParamSpec] = []
    fixed: dict[str, Any] = {}
    for name, entry in doc.items():
        if name not in _FIELDS:
            msg = f"{where}: {name}: unknown parameter; expected one of {', '.join(_FIELDS)}"
            raise ConfigError(msg)
        if isinstance(entry, Mapping):
            specs.append(_parse_spec(str(name), entry, where))
        else:
            fixed[str(name)] = entry
    fixed = {k: _check_value(k, None, v, where) for k, v in fixed.items()}
    if not specs:
        msg = f"{where}: expected at least one searched parameter (a mapping with a type)"
        raise ConfigError(msg)
    return SearchSpace(tuple(specs), fixed, where)


def _number(entry: Mapping[str, Any], key: str, name: str, where: str, *, integer: bool) -> Any:
    value = entry.get(key)
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not math.isfinite(float(value or 0)):
        kind = "an integer" if integer else "a number"
        msg = f"{where}: {name}.{key}: expected {kind}, got {show(value)}"
        raise ConfigError(msg)
    return value


def _parse_spec(name: str, entry: Mapping[str, Any], where: str) -> ParamSpec:
    for key in entry:
        if key not in _KEYS:
            msg = f"{where}: {name}: unknown key {key!r}; expected {', '.join(_KEYS)}"
            raise ConfigError(msg)
    kind = entry.get("type")
    if kind not in KINDS:
        msg = f"{where}: {name}.type: expected one of {', '.join(KINDS)}, got {show(kind)}"
        raise ConfigError(msg)
    base = _base_type(name)
    if kind == "categorical":
        spec = _parse_categorical(name, entry, where)
    else:
        if base not in (int, float):
            msg = f"{where}: {name}: a {base.__name__} parameter needs type: categorical"
            raise ConfigError(msg)
        if kind == "float" and base is int:
            msg = f"{where}: {name}.type: an integer parameter needs int or categorical, got float"
            raise ConfigError(msg)
        spec = _parse_range(name, kind, entry, where)
    for label, raw in _probe_values(spec):
        _check_value(name, label, spec.decode(raw), where)
    return spec


def _parse_categorical(name: str, entry: Mapping[str, Any], where: str) -> ParamSpec:
    extra = [k for k in ("low", "high", "log", "step", "scales") if k in entry]
    if extra:
        msg = f"{where}: {name}: {extra[0]} does not apply to type: categorical (use choices)"
        raise ConfigError(msg)
    choices = entry.get("choices")
    if not isinstance(choices, list) or not choices:
        msg = f"{where}: {name}.choices: expected a non-empty list, got {show(choices)}"
        raise ConfigError(msg)
    tup = _is_tuple(name)
    for c in choices:
        if tup != isinstance(c, list) or (not tup and isinstance(c, Mapping)):
            want = "a list of integers" if tup else "a single value"
            msg = f"{where}: {name}.choices: expected each choice to be {want}, got {show(c)}"
            raise ConfigError(msg)
    encoded = [_encode_choice(c) for c in choices]
    if len(set(map(repr, encoded))) != len(encoded):
        msg = f"{where}: {name}.choices: expected distinct choices, got {show(choices)}"
        raise ConfigError(msg)
    return ParamSpec(name, "categorical", choices=tuple(tuple(c) if tup else c for c in choices))


def _parse_range(name: str, kind: Kind, entry: Mapping[str, Any], where: str) -> ParamSpec:
    if "choices" in entry:
        msg = f"{where}: {name}: choices apply to type: categorical only"
        raise ConfigError(msg)
    integer = kind == "int"
    low = _number(entry, "low", name, where, integer=integer)
    high = _number(entry, "high", name, where, integer=integer)
    if not low < high:
        msg = f"{where}: {name}: expected low < high, got low={low}, high={high}"
        raise ConfigError(msg)
    log = entry.get("log", False)
    if not isinstance(log, bool):
        msg = f"{where}: {name}.log: expected true or false, got {show(log)}"
        raise ConfigError(msg)
    if log and low <= 0:
        msg = f"{where}: {name}: a log range needs low > 0, got low={low}"
        raise ConfigError(msg)
    step = None
    if "step" in entry:
        step = _number(entry, "step", name, where, integer=integer)
        if step <= 0:
            msg = f"{where}: {name}.step: expected a step > 0, got {step}"
            raise ConfigError(msg)
        if log and step != 1:
            msg = f"{where}: {name}: step and log cannot be combined"
            raise ConfigError(msg)
        k = (high - low) / step
        if abs(k - round(k)) > 1e-9 * max(1.0, abs(k)):
            msg = f"{where}: {name}.step: expected a step that divides high - low, got {step}"
            raise ConfigError(msg)
    scales = None
    if _is_tuple(name):
        raw = entry.get("scales")
        if kind != "int" or not isinstance(raw, list) or not raw:
            msg = (
                f"{where}: {name}: a list-valued parameter needs type: int with scales "
                "(e.g. scales: [1.0, 1.333, 1.667]) or type: categorical with lists as choices"
            )
            raise ConfigError(msg)
        if any(isinstance(s, bool) or not isinstance(s, (int, float)) or s <= 0 for s in raw):
            msg = f"{where}: {name}.scales: expected positive numbers, got {show(raw)}"
            raise ConfigError(msg)
        scales = tuple(float(s) for s in raw)
    elif "scales" in entry:
        msg = f"{where}: {name}: scales apply to list-valued parameters only"
        raise ConfigError(msg)
    return ParamSpec(name, kind, low, high, log, step, None, scales)


def _probe_values(spec: ParamSpec) -> list[tuple[str, Any]]:
    """Raw values whose decoded values must all pass TrackerParams' checks."""
    if spec.kind == "categorical":
        assert spec.choices is not None
        return [("choices", _encode_choice(c)) for c in spec.choices]
    return [("low", spec.low), ("high", spec.high)]


def _check_value(name: str, label: str | None, value: Any, where: str) -> Any:
    """``value`` as TrackerParams stores it, checked on its own (not with other fields)."""
    values = {k: v for k, v in _PERMISSIVE.items() if k != name}
    values[name] = value
    try:
        return getattr(TrackerParams(**values), name)
    except ConfigError as err:
        text = str(err)
        text = text[len(name) + 2 :] if text.startswith(f"{name}: ") else text
        msg = f"{where}: {name}{'' if label is None else '.' + label}: {text}"
        raise ConfigError(msg) from err
