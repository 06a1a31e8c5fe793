"""The error of reading or exporting a run folder."""

from __future__ import annotations

__all__ = ["ExportError"]


class ExportError(ValueError):
    """A run folder is incomplete or malformed; the message names the file and the problem."""
