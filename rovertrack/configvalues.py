"""Typed configuration values: one reader and one checker for every config tree.

:func:`load_yaml` (files) and :func:`parse_value` (``--set key=value``) read YAML with numbers
as Python and YAML 1.2 write them: PyYAML follows YAML 1.1, where ``6e-1``, ``1e12`` and
``1.5e3`` (no dot, or no exponent sign) are strings; here they are floats
(:func:`add_number_resolver` teaches any PyYAML loader the same). :func:`coerce` turns a value
into a dataclass field's type (bool, int, float, str, tuples of them, optional values) or raises
a :class:`~rovertrack.errors.ConfigError` naming the key, what was expected and what was given.
"""

from __future__ import annotations

import math
import re
import types
import typing
from typing import Any

import yaml

from rovertrack.errors import ConfigError

__all__ = ["add_number_resolver", "coerce", "load_yaml", "parse_value", "show"]

# Floats YAML 1.1 misses: an exponent without a dot (6e-1, 1e12) or without a sign (1.5e3).
_EXP_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$")
_MAX_EXACT_INT = 2**53  # larger floats are not exact integers


def add_number_resolver(loader: type[Any]) -> type[Any]:
    """Teach a PyYAML loader class (or resolver) the floats YAML 1.1 leaves as strings.

    Returns the class, changed in place (its own resolver table; the base classes keep theirs).
    """
    loader.add_implicit_resolver("tag:yaml.org,2002:float", _EXP_FLOAT, list("-+0123456789."))
    return loader


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 / Python floats."""


add_number_resolver(_Loader)


def load_yaml(text: str) -> Any:
    """Parse YAML safely (no Python objects), with ``6e-1`` and ``1e12`` read as floats.

    Raises
    ------
    yaml.YAMLError
        As :func:`yaml.safe_load` does (callers name the file).
    """
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: no Python objects


def parse_value(key: str, text: str) -> Any:
    """The value of a ``--set key=value`` item: a YAML scalar or list, ``6e-1`` a float.

    An empty text is None.

    Raises
    ------
    ConfigError
        ``"--set <key>: cannot parse value <text>: <why>"``.
    """
    if not text.strip():
        return None
    try:
        return load_yaml(text)
    except yaml.YAMLError as err:
        why = " ".join(str(err).split())
        msg = f"--set {key}: cannot parse value {text!r}: {why}"
        raise ConfigError(msg) from err


def show(value: Any) -> str:
    """``repr(value)``, cut to 60 characters for error messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _is_int(v: Any) -> bool:
    if isinstance(v, float):
        return v.is_integer() and abs(v) <= _MAX_EXACT_INT
    return isinstance(v, int) and not isinstance(v, bool)


def coerce(value: Any, tp: Any, key: str) -> Any:
    """``value`` as type ``tp`` (int, float, bool, str, tuples of them, ``X | None``).

    Raises
    ------
    ConfigError
        ``"<key>: expected <type>, got <value>"``; a variable-length tuple of integers says
        ``"expected a list of integers"``.
    TypeError
        For a field type this does not handle (a bug in the config class, not user input).
    """
    origin = typing.get_origin(tp)
    bad = ConfigError(f"{key}: expected {_type_name(tp)}, got {show(value)}")
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return coerce(value, options[0], key)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            if args[0] is int and (
                not isinstance(value, (list, tuple)) or not all(_is_int(v) for v in value)
            ):
                msg = f"{key}: expected a list of integers, got {show(value)}"
                raise ConfigError(msg)
            if not isinstance(value, (list, tuple)):
                raise bad
            return tuple(coerce(v, args[0], key) for v in value)
        if not isinstance(value, (list, tuple)):
            raise bad
        if len(value) != len(args):
            msg = f"{key}: expected {len(args)} values, got {show(list(value))}"
            raise ConfigError(msg)
        return tuple(coerce(v, a, key) for v, a in zip(value, args, strict=True))
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, float) and value.is_integer() and abs(value) <= _MAX_EXACT_INT:
            return int(value)  # 1e3, as Python would write a round number
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if not math.isfinite(value):
            msg = f"{key}: expected a finite number, got {show(value)}"
            raise ConfigError(msg)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    msg = f"{key}: unsupported field type {tp!r}"
    raise TypeError(msg)
