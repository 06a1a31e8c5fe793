"""Configuration schema: frozen dataclasses of plain values, checked and converted from YAML dicts.

Every stage of the pipeline has its own frozen dataclass (``body.config.BodyConfig``,
``imaging.config.ImagingConfig``, ...) whose fields are documented by the string literal below
them; ``tracking.config.TrackConfig`` nests them. This module holds what they share: the error
type, two validators, the conversion between nested dicts and dataclasses that rejects
unknown keys and wrong types with a message naming the file and the dotted key, and
:func:`read_yaml`, the one reader of the YAML files a user writes (configs, ``subject.yaml``,
``meta.yaml``) that turns every way such a file can be unreadable into one error naming it.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path

import yaml

__all__ = ["ConfigError", "boolean", "choice", "is_finite_number", "non_negative", "positive", "dataclass_from_dict",
           "dataclass_to_dict", "read_yaml"]


class ConfigError(ValueError):
    """A configuration file has an unknown key, a wrong type or an impossible value."""


def read_yaml(path, error: type[Exception] = ConfigError, what: str = "config"):
    """The content of the YAML file ``path`` (``yaml.safe_load``; None for an empty file).

    Every way the file can be unusable raises one ``error`` whose message starts with the path:
    no such file (``"<path>: <what> file not found"``), a folder or an unreadable file, bytes
    that are not UTF-8 text, YAML that does not parse (or nests too deep to parse).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, expected a YAML {what} file") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file (expected a YAML {what} file)") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror or exc})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise error(f"{path}: not valid YAML ({detail})") from None
    except RecursionError:
        raise error(f"{path}: not valid YAML (nested too deep)") from None


def choice(key: str, value, allowed) -> None:
    if value not in allowed:
        raise ConfigError(f"'{key}' must be one of {', '.join(map(str, allowed))}, got {value!r}")


def boolean(key: str, value) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"'{key}' must be true or false, got {value!r}")


def is_finite_number(value) -> bool:
    """A real number (not a bool) that is finite as a float (an integer too large for a float is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def non_negative(key: str, value) -> None:
    if not (is_finite_number(value) and value >= 0):
        raise ConfigError(f"'{key}' must be a number >= 0, got {value!r}")


def positive(key: str, value) -> None:
    if not (is_finite_number(value) and value > 0):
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
        if isinstance(value, int) and not is_finite_number(value):
            raise ConfigError(f"{where}: '{key}' is a number too large for a float")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{key}' must be an integer, got {value!r}")
        if not -2**63 <= value < 2**63:
            raise ConfigError(f"{where}: '{key}' is an integer too large (beyond 64 bits)")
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
            raise ConfigError(f"{where}: unknown key {dotted!r} (known: {', '.join(sorted(names))})")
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
