"""Typed, frozen configs: presets from YAML, overrides from ``field=value`` strings.

Every algorithm has one frozen dataclass of hyperparameters. :func:`build_config` turns a
preset file plus command-line overrides into an instance, checking every field's type and
range and naming the fix in one line when something is wrong.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

import yaml

from macmarl.errors import MacmarlError

C = TypeVar("C")


class ConfigError(MacmarlError, ValueError):
    """A config field is unknown, of the wrong type, or out of range."""


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(name: str, kind: Any, value: Any) -> Any:
    """Convert ``value`` (from YAML or a CLI string) to the annotated type ``kind``."""
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            return None
        return _coerce(name, args[0], value)
    if origin is typing.Literal:
        choices = typing.get_args(kind)
        if value not in choices:
            raise ConfigError(f"config field {name!r} must be one of {list(choices)}, got {value!r}")
        return value
    if origin is tuple:
        if isinstance(value, str):
            value = [v for v in value.strip("()[] ").split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config field {name!r} must be a list, e.g. {name}=32,32; got {value!r}")
        item = typing.get_args(kind)[0]
        return tuple(_coerce(name, item, v) for v in value)
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on", "false", "0", "no", "off"):
            return value.lower() in ("true", "1", "yes", "on")
        raise ConfigError(f"config field {name!r} must be true or false, got {value!r}")
    if kind is int:
        if isinstance(value, bool):
            raise ConfigError(f"config field {name!r} must be an integer, got {value!r}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config field {name!r} must be an integer, got {value!r}") from None
        if number != int(number):
            raise ConfigError(f"config field {name!r} must be an integer, got {value!r}")
        return int(number)
    if kind is float:
        if isinstance(value, bool):
            raise ConfigError(f"config field {name!r} must be a number, got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config field {name!r} must be a number, got {value!r}") from None
    if kind is str:
        return str(value)
    raise ConfigError(f"config field {name!r} has an unsupported type {kind!r}")


def parse_overrides(pairs: Sequence[str]) -> dict[str, str]:
    """``["lr=1e-3", "seeds=4"]`` -> ``{"lr": "1e-3", "seeds": "4"}``."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {pair!r} must look like field=value, e.g. lr=1e-3")
        out[key.strip()] = value.strip()
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a preset file; it must be a mapping of field names to values."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist; see `macmarl presets` for the presets")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {str(path)!r} is not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must hold a mapping of field: value")
    return data


def build_config(cls: type[C], values: Mapping[str, Any]) -> C:
    """Instantiate ``cls`` from raw values, checking names, types and ranges."""
    types_ = _field_types(cls)
    unknown = [k for k in values if k not in types_]
    if unknown:
        key = unknown[0]
        close = difflib.get_close_matches(key, types_, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown config field {key!r} for {cls.__name__}.{hint}")
    kwargs = {k: _coerce(k, types_[k], v) for k, v in values.items()}
    config = cls(**kwargs)
    check = getattr(config, "validate", None)
    if check is not None:
        check()
    return config


def to_dict(config: Any) -> dict[str, Any]:
    """A plain, YAML-friendly dict of a config (tuples become lists)."""
    out = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(message)
