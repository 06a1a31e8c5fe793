"""What the command-line modules share: the configuration options (``--config``,
``--particles``, ``--device``, ``--seed``, ``--likelihood``) and their resolution into a
``TrackConfig``, the errors a user can cause, and the one-line report of those errors."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from typing import Callable

from torchmocap.body import SubjectError
from torchmocap.config import ConfigError, TrackConfig, load_config, replace_path
from torchmocap.geometry import CalibrationError
from torchmocap.outputs.run_folder import OutputFolderError
from torchmocap.sources import SequenceError

__all__ = ["USER_ERRORS", "add_config_options", "resolve_config", "report_error", "positive_int",
           "non_negative_int", "positive_float", "run_command", "StopSignals"]

USER_ERRORS = (ConfigError, SequenceError, CalibrationError, SubjectError, OutputFolderError, OSError)
"""Errors of the inputs (files, options) that a command reports in one line, exit code 2."""

_OVERRIDES = (("particles", "filter.particles"), ("device", "compute.device"), ("seed", "tracker.seed"),
              ("likelihood", "cues.likelihood"))
"""Command-line option -> the configuration path it overrides."""


def add_config_options(ap: argparse.ArgumentParser, seed: bool = True) -> None:
    """Add ``--config``, ``--particles``, ``--device``, (``--seed``,) ``--likelihood``."""
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper_plus.yaml, the defaults)")
    ap.add_argument("--particles", type=positive_int, default=None, help="number of particles N")
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None)
    if seed:
        ap.add_argument("--seed", type=non_negative_int, default=None)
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


def _number(text: str, kind: type, ok: Callable, what: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (argparse then prints one usage error, exit code 2)."""
    return _number(text, int, lambda v: v >= 1, "an integer >= 1")


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _number(text, int, lambda v: v >= 0, "an integer >= 0")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, float, lambda v: 0 < v < float("inf"), "a finite number > 0")


TRACEBACK_ENV = "TORCHMOCAP_TRACEBACK"
"""Set this environment variable to 1 to see the traceback of an unexpected error."""


def run_command(body: Callable[[], int], user_errors: tuple = USER_ERRORS) -> int:
    """Run a command's body so that no traceback reaches the user.

    A user error (``user_errors``) is one ``error:`` line and exit code 2; Ctrl-C one line and
    130; any other exception (a bug of ours) one line naming it and exit code 1, with the
    traceback only when :data:`TRACEBACK_ENV` is set.
    """
    try:
        return body()
    except user_errors as exc:
        return report_error(exc)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 -- the last line of defence of a command
        if os.environ.get(TRACEBACK_ENV):
            raise
        print(f"error: unexpected {type(exc).__name__}: {exc} (this is a bug of torchmocap; "
              f"{TRACEBACK_ENV}=1 shows where)", file=sys.stderr)
        return 1


class StopSignals:
    """Ctrl-C (SIGINT) and SIGTERM as a request to stop after the current frame.

    A context manager: in the main thread it installs a handler of both signals that only
    records the first signal (``stop()`` is then True, :attr:`exit_code` 130 for SIGINT, 143
    for SIGTERM); a second Ctrl-C raises ``KeyboardInterrupt`` as usual (an abort). The old
    handlers come back on exit. Outside the main thread it installs nothing and never fires.
    """

    def __init__(self):
        self.signum: int | None = None
        self._old: dict = {}

    def __call__(self) -> bool:
        """Whether a stop was asked for (polled between frames)."""
        return self.signum is not None

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 (SIGINT), 143 (SIGTERM); 0 when none came."""
        return 0 if self.signum is None else 128 + int(self.signum)

    def _handle(self, signum, frame):
        if self.signum is not None:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return
        self.signum = signum

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
