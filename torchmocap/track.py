"""``python -m torchmocap.track [SEQ] --out OUT``: track a recorded stereo sequence.

With no SEQ it runs the embedded default: renders a short procedural scene (about 5 s) into a
temporary folder, tracks it, prints the accuracy against its ground truth and the frame rate,
and writes the outputs and an overlay video to ``./torchmocap-out/``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import torch

from torchmocap.cli_common import USER_ERRORS, add_config_options, report_error, resolve_config
from torchmocap.pipeline import report_summary, track_sequence
from torchmocap.sources import add_source_options, open_cli_source
from torchmocap.synth.scene import make_scene

__all__ = ["build_parser", "main", "DEFAULT_SCENE"]

DEFAULT_SCENE = dict(motion="procedural:wave", level="cluttered", seconds=5.0, seed=0)
"""The embedded demo's scene (``torchmocap.synth.scene.make_scene`` arguments)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.track", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seq", nargs="?", help="sequence folder (docs/formats.md §1); omit for the embedded demo")
    ap.add_argument("--out", default=None, help="output folder (default: ./torchmocap-out)")
    add_config_options(ap)
    ap.add_argument("--threads", type=int, default=None,
                    help="torch CPU threads (default: all cores; with --live one core fewer, for the capture thread)")
    ap.add_argument("--overlay", action="store_true", help="write overlay.mp4 (always on for the demo)")
    ap.add_argument("--max-frames", type=int, default=None, help="track only the first frames")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    add_source_options(ap)  # --side-by-side, --live, --calib, --debug-maps
    return ap


def _track_demo(out: Path, cfg, args) -> dict:
    """Render :data:`DEFAULT_SCENE` into a temporary folder and track it (with the overlay)."""
    with tempfile.TemporaryDirectory(prefix="torchmocap-demo-") as tmp:
        seq_dir = Path(tmp) / "demo"
        print(f"rendering the demo scene ({DEFAULT_SCENE['motion']}, {DEFAULT_SCENE['level']}, "
              f"{DEFAULT_SCENE['seconds']:.0f} s) ...", flush=True)
        make_scene(DEFAULT_SCENE["motion"], DEFAULT_SCENE["level"], DEFAULT_SCENE["seconds"],
                   DEFAULT_SCENE["seed"], seq_dir)
        return track_sequence(seq_dir, out, cfg, overlay=True, max_frames=args.max_frames, quiet=args.quiet)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    elif getattr(args, "live", None) is not None:
        # the capture thread grabs all the time; with every core also running an OpenMP thread
        # they thrash (measured, 2 cores, one of them busy: 0.7 Hz with 2 threads, 6.3 Hz with 1)
        torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
    try:
        cfg = resolve_config(args)
        out = Path(args.out or "torchmocap-out")
        source = open_cli_source(args, cfg, out)  # --side-by-side, --live, --debug-maps; None otherwise
        if source is None and args.seq is None:
            summary = _track_demo(out, cfg, args)
        else:
            summary = track_sequence(source if source is not None else args.seq, out, cfg, overlay=args.overlay,
                                     max_frames=args.max_frames, quiet=args.quiet)
    except USER_ERRORS as exc:
        return report_error(exc)
    report_summary(summary, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
