"""Where and how the tracker computes: the device, and ``torch.compile`` with an eager fallback."""

from __future__ import annotations

import warnings

import torch

from torchmocap.schema import ConfigError

__all__ = ["compiled_or_eager", "resolve_device"]


def resolve_device(name: str) -> torch.device:
    """``compute.device`` (``auto``, ``cpu``, ``cuda``) -> a torch device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("compute.device is 'cuda', but torch sees no CUDA device")
    return torch.device(name)


def compiled_or_eager(fn):
    """``fn`` through ``torch.compile(dynamic=False)``; if compiling fails (no C++ compiler, an
    unsupported op), one warning and ``fn`` itself from then on."""
    state = {"fn": torch.compile(fn, dynamic=False), "tried": False}

    def call(*args):
        if state["tried"]:  # after the first call: no more catching (real errors stay errors)
            return state["fn"](*args)
        state["tried"] = True
        try:
            return state["fn"](*args)
        except Exception as err:  # noqa: BLE001 - a compile failure, whatever its type
            warnings.warn(f"compute.compile: torch.compile failed ({type(err).__name__}: {err}); running eagerly",
                          stacklevel=2)
            state["fn"] = fn
            return fn(*args)

    return call
