"""Frame sources and dataset folders: recorded stereo sequences (DESIGN.md §5)."""

from .sequence import IMAGE_SUFFIXES, Frame, Sequence, SequenceError, open_sequence

__all__ = ["IMAGE_SUFFIXES", "Frame", "Sequence", "SequenceError", "open_sequence"]
