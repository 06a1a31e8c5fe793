"""Configuration schema: frozen dataclasses of plain values, checked and converted from YAML dicts.

Every stage of the pipeline has its own frozen dataclass (``body.config.BodyConfig``,
``imaging.config.ImagingConfig``, ...) whose fields are documented by the string literal below
them; ``tracking.config.TrackConfig`` nests them. This module holds what they share: the error
type, two validators, and the conversion between nested dicts and dataclasses that rejects
unknown keys and wrong types with a message naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing

__all__ = ["ConfigError", "choice", "non_negative", "positive", "dataclass_from_dict", "dataclass_to_dict"]


class ConfigError(ValueError):
    """A configuration file has an unknown key, a wrong type or an impossible value."""


def choice(key: str, value, allowed) -> None:
    if value not in allowed:
        raise ConfigError(f"'{key}' must be one of {', '.join(map(str, allowed))}, got {value!r}")


def non_negative(key: str, value) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0):
        raise ConfigError(f"'{key}' must be a number >= 0, got {value!r}")


def positive(key: str, value) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"'{key}' must be a positive number, got {value!r}")


def _convert(value, tp, key: str, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: '{key}' must be a mapping, got {type(value).__name__}")
        return _from_dict(tp, value, key, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(value, inner[0], key, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: '{key}' must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]", where) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: '{key}' must have {len(args)} entries, got {len(value)}")
        return tuple(_convert(v, a, f"{key}[{i}]", where) for i, (v, a) in enumerate(zip(value, args)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{key}' must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{key}' must be a string, got {value!r}")
        return value
    return value


def _from_dict(cls, data: dict, prefix: str, where: str):
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if key not in names:
            raise ConfigError(f"{where}: unknown key '{dotted}' (known: {', '.join(sorted(names))})")
        kwargs[key] = _convert(value, hints[key], dotted, where)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {prefix or 'config'}: {exc}") from None


def dataclass_from_dict(cls, data, where: str = "<dict>"):
    """Nested dict -> frozen dataclass ``cls``; missing keys take their defaults."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level")
    return _from_dict(cls, data, "", where)


def dataclass_to_dict(cfg) -> dict:
    """A (nested) frozen dataclass -> plain nested dict for YAML."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v
    return plain(cfg)
