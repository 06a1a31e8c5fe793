"""Configuration: frozen dataclasses per pipeline stage, nested in ``TrackConfig``.

Presets live in ``configs/*.yaml`` (``configs/paper.yaml`` is the paper's settings and equals
the defaults here). YAML is read with ``yaml.safe_load`` only; unknown keys and wrong types are
rejected with a message naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

__all__ = ["ConfigError", "BodyConfig", "TrackConfig", "load_config", "save_config", "config_from_dict",
           "config_to_dict", "replace_path"]


class ConfigError(ValueError):
    """A configuration file has an unknown key, a wrong type or an impossible value."""


@dataclass(frozen=True)
class BodyConfig:
    """The body model and how its silhouette edges are sampled."""

    kind: str = "upper17"
    """``upper17`` (the paper's 17-DOF upper body) or ``full25``."""
    edge_spacing_px: float = 1.0
    """Spacing of edge points along projected contour lines at ``min_distance_mm`` (paper: Δ = 1 px)."""
    min_distance_mm: float = 1500.0
    """Closest expected subject distance; fixes the number of edge points per part."""
    fk: str = "fused"
    """``fused`` (fast FK built from the pytorch-kinematics chain) or ``pk`` (its own FK)."""

    def __post_init__(self):
        _choice("body.kind", self.kind, ("upper17", "full25"))
        _choice("body.fk", self.fk, ("fused", "pk"))
        _positive("body.edge_spacing_px", self.edge_spacing_px)
        _positive("body.min_distance_mm", self.min_distance_mm)


def _choice(key: str, value, allowed) -> None:
    if value not in allowed:
        raise ConfigError(f"'{key}' must be one of {', '.join(map(str, allowed))}, got {value!r}")


def _positive(key: str, value) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"'{key}' must be a positive number, got {value!r}")


from .cues.config import CueConfig  # noqa: E402
from .filters.config import FilterConfig  # noqa: E402
from .imaging.config import BlobConfig, ImagingConfig  # noqa: E402
from .tracker_config import TrackerConfig  # noqa: E402


@dataclass(frozen=True)
class TrackConfig:
    """The whole tracker's configuration: one frozen dataclass per pipeline stage."""

    body: BodyConfig = field(default_factory=BodyConfig)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    blobs: BlobConfig = field(default_factory=BlobConfig)
    cues: CueConfig = field(default_factory=CueConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)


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


def config_from_dict(data: dict, where: str = "<dict>") -> "TrackConfig":
    """Nested dict -> ``TrackConfig``; missing keys take their defaults."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level")
    return _from_dict(TrackConfig, data, "", where)


def config_to_dict(cfg) -> dict:
    """``TrackConfig`` (or any nested frozen dataclass) -> plain nested dict for YAML."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v
    return plain(cfg)


def load_config(path=None) -> "TrackConfig":
    """Read a YAML preset; ``None`` gives the defaults (= ``configs/paper.yaml``)."""
    if path is None:
        return TrackConfig()
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    return config_from_dict(data, str(path))


def save_config(cfg, path) -> None:
    Path(path).write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))


def replace_path(cfg, dotted: str, value):
    """A copy of ``cfg`` with the field at ``dotted`` (e.g. ``filter.particles``) replaced."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})
