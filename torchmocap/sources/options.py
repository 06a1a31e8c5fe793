"""The tracker CLI's source options: ``add_source_options`` adds ``--side-by-side``, ``--live``,
``--calib`` and ``--debug-maps`` to a parser, ``open_cli_source`` opens what they ask for
(``torchmocap.track`` calls both)."""

from __future__ import annotations

import argparse
from pathlib import Path

from torchmocap.sources.base import SequenceError
from torchmocap.sources.debug_maps import DebugMaps
from torchmocap.sources.live import LiveStereoSource
from torchmocap.sources.read_ahead import ReadAhead
from torchmocap.sources.sequence import open_sequence
from torchmocap.sources.side_by_side import SideBySideSource

__all__ = ["add_source_options", "camera_index", "every_nth", "open_cli_source"]


def camera_index(text: str):
    """argparse type of ``--live``: an OpenCV device index (an integer >= 0) or, for anything
    that is not an integer, a device file or stream URL (kept as given)."""
    body = text.strip()
    if body.lstrip("+-").isdigit():
        value = int(body)
        if value < 0:
            raise argparse.ArgumentTypeError(f"expected a camera index >= 0 (or a device path / URL), got {text}")
        return value
    if not body:
        raise argparse.ArgumentTypeError("expected a camera index >= 0 (or a device path / URL), got ''")
    return text


def every_nth(text: str) -> int:
    """argparse type of ``--debug-maps N``: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 (every Nth frame), got {text}")
    return value


def add_source_options(parser) -> None:
    """Add ``--side-by-side``, ``--live``, ``--calib``, ``--debug-maps``, ``--allow-gaps``."""
    g = parser.add_argument_group("other inputs (instead of SEQ)")
    g.add_argument("--side-by-side", metavar="VIDEO", default=None,
                   help="one stereo video, left view in the left half (needs --calib)")
    g.add_argument("--live", nargs=2, metavar=("L", "R"), default=None, type=camera_index,
                   help="two live cameras by OpenCV device index (needs --calib; Ctrl-C stops)")
    g.add_argument("--calib", metavar="CALIB.yaml", default=None,
                   help="calibration for --side-by-side / --live (subject.yaml beside it is used)")
    g.add_argument("--debug-maps", nargs="?", type=every_nth, const=10, default=None, metavar="N",
                   help="save the gradient, shirt and skin maps of every Nth frame (default 10) to OUT/maps/")
    parser.add_argument("--allow-gaps", action="store_true",
                        help="SEQ's left/ and right/: track a frame number that lacks its image in one or both "
                             "folders as a missing frame (default: an error naming the first such file)")


def open_cli_source(args, cfg, out_dir):
    """The frame source the CLI options ask for, or None for a plain SEQ folder (or the demo).

    Raises:
        SequenceError: conflicting options, a missing --calib, or a source that cannot be opened.
    """
    sbs, live = getattr(args, "side_by_side", None), getattr(args, "live", None)
    debug = getattr(args, "debug_maps", None)
    allow_gaps = getattr(args, "allow_gaps", False)
    if allow_gaps and args.seq is None:
        raise SequenceError("--allow-gaps is for a SEQ folder (its left/ and right/ image numbering)")
    if sum(x is not None for x in (args.seq, sbs, live)) > 1:
        raise SequenceError("give one input: SEQ, --side-by-side VIDEO or --live L R")
    if (sbs is not None or live is not None) and not args.calib:
        raise SequenceError(f"{'--side-by-side' if sbs is not None else '--live'} needs --calib CALIB.yaml")
    if args.calib and sbs is None and live is None:
        raise SequenceError("--calib is for --side-by-side or --live (a SEQ folder has its own calib.yaml)")
    if sbs is None and live is None and debug is None and not allow_gaps:
        return None
    if sbs is not None:
        source = ReadAhead(SideBySideSource(sbs, args.calib))
    elif live is not None:
        indices = [camera_index(str(x)) if isinstance(x, str) else x for x in live]
        if indices[0] == indices[1]:
            raise SequenceError(f"--live {live[0]} {live[1]}: the left and right cameras must be two devices")
        cam = LiveStereoSource(indices[0], indices[1], args.calib, max_frames=args.max_frames)
        cam.install_interrupt_handler()
        # a short queue that blocks: every grabbed frame is tracked (contiguous frame numbers);
        # frames the cameras deliver meanwhile are lost at the driver and counted as drops
        source = ReadAhead(cam, depth=2)
    elif args.seq is not None:
        source = ReadAhead(open_sequence(args.seq, allow_gaps=allow_gaps))
    else:
        raise SequenceError("--debug-maps needs an input: SEQ, --side-by-side VIDEO or --live L R")
    if debug is not None:  # inside the read-ahead: maps are computed on the reader thread
        source.source = DebugMaps(source.source, Path(out_dir) / "maps", debug, cfg.imaging)
    return source
