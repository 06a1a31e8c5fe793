"""Frame sources: recorded stereo sequences (image folders, videos), side-by-side videos, live cameras."""

from torchmocap.sources.sequence import IMAGE_SUFFIXES, Frame, Sequence, SequenceError, open_sequence

__all__ = ["IMAGE_SUFFIXES", "Frame", "Sequence", "SequenceError", "open_sequence"]
