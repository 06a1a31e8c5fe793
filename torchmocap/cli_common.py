"""What the command-line modules share: the configuration options (``--config``,
``--particles``, ``--device``, ``--seed``, ``--likelihood``) and their resolution into a
``TrackConfig``, the errors a user can cause, and the one-line report of those errors."""

from __future__ import annotations

import argparse
import sys

from torchmocap.body import SubjectError
from torchmocap.config import ConfigError, TrackConfig, load_config, replace_path
from torchmocap.geometry import CalibrationError
from torchmocap.sources import SequenceError

__all__ = ["USER_ERRORS", "add_config_options", "resolve_config", "report_error"]

USER_ERRORS = (ConfigError, SequenceError, CalibrationError, SubjectError, OSError)
"""Errors of the inputs (files, options) that a command reports in one line, exit code 2."""

_OVERRIDES = (("particles", "filter.particles"), ("device", "compute.device"), ("seed", "tracker.seed"),
              ("likelihood", "cues.likelihood"))
"""Command-line option -> the configuration path it overrides."""


def add_config_options(ap: argparse.ArgumentParser, seed: bool = True) -> None:
    """Add ``--config``, ``--particles``, ``--device``, (``--seed``,) ``--likelihood``."""
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper_plus.yaml, the defaults)")
    ap.add_argument("--particles", type=int, default=None, help="number of particles N")
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None)
    if seed:
        ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--likelihood", default=None, help="override cues.likelihood, e.g. eq6+eq9, eq2+eq3")


def resolve_config(args: argparse.Namespace) -> TrackConfig:
    """The configuration of ``--config`` (default: the defaults) with the options of
    :func:`add_config_options` that were given applied.

    Raises:
        ConfigError: an unreadable preset, or an override the configuration rejects.
    """
    cfg = load_config(args.config)
    for option, path in _OVERRIDES:
        value = getattr(args, option, None)
        if value is not None:
            try:
                cfg = replace_path(cfg, path, value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"--{option}: {exc}") from None
    return cfg


def report_error(exc: BaseException) -> int:
    """Print ``error: <message>`` to stderr; the exit code of a user error (2)."""
    print(f"error: {exc}", file=sys.stderr)
    return 2
