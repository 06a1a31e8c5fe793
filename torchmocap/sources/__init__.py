"""Frame sources: recorded stereo sequences (image folders, videos), side-by-side videos, live
cameras, the read-ahead thread and the debug maps; the tracker CLI's source options.

All yield :class:`Frame` objects and raise :class:`SequenceError` (see :mod:`torchmocap.sources.base`).
"""

from torchmocap.sources.base import Frame, FrameSource, SequenceError, load_rig_and_subject
from torchmocap.sources.debug_maps import DebugMaps, save_maps
from torchmocap.sources.left_image import read_left_image
from torchmocap.sources.live import LIVE_MAX_FRAMES, LiveStereoSource
from torchmocap.sources.options import add_source_options, open_cli_source
from torchmocap.sources.read_ahead import Delegate, ReadAhead
from torchmocap.sources.sequence import IMAGE_SUFFIXES, Sequence, open_sequence
from torchmocap.sources.side_by_side import SideBySideSource

__all__ = ["IMAGE_SUFFIXES", "LIVE_MAX_FRAMES", "DebugMaps", "Delegate", "Frame", "FrameSource", "LiveStereoSource",
           "ReadAhead", "Sequence", "SequenceError", "SideBySideSource", "add_source_options", "load_rig_and_subject",
           "open_cli_source", "open_sequence", "read_left_image", "save_maps"]
