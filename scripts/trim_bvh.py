#!/usr/bin/env python
"""Cut a BVH clip to its first seconds, leaving everything else as it was.

    python scripts/trim_bvh.py MOCAP/cmu_002_05.bvh torchmocap/synth/data/mocap/cmu_002_05.bvh --seconds 4
    python scripts/trim_bvh.py IN.bvh OUT.bvh --seconds 4 --extra-frames 3   # keep a 3-frame lead-in too

The HIERARCHY section and the ``Frame Time:`` line are copied byte for byte; only the
``Frames:`` count changes, and the first N motion lines are kept verbatim (no number is
re-printed), so the trimmed clip's frames equal the original's first N frames exactly. This is
how the packaged clips in ``torchmocap/synth/data/mocap/`` were made.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path


def trim_bvh_text(text: str, seconds: float, extra_frames: int = 0, source: str = "<string>") -> str:
    """``text`` with only its first ``ceil(seconds / frame_time) + extra_frames`` frames (all of
    them when the clip is shorter).

    Raises:
        ValueError: no ``MOTION`` / ``Frames:`` / ``Frame Time:`` header, naming ``source``.
    """
    lines = text.splitlines(keepends=True)
    k = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if k is None or k + 2 >= len(lines):
        raise ValueError(f"{source}: no MOTION section")
    frames_m = re.match(r"\s*Frames:\s*(\d+)", lines[k + 1])
    time_m = re.match(r"\s*Frame Time:\s*([0-9.eE+-]+)", lines[k + 2])
    if frames_m is None or time_m is None:
        raise ValueError(f"{source}: expected 'Frames:' and 'Frame Time:' after MOTION")
    n_file = int(frames_m.group(1))
    body = [ln for ln in lines[k + 3:] if ln.strip()]
    n_keep = min(n_file, len(body), math.ceil(seconds / float(time_m.group(1)) - 1e-9) + extra_frames)
    newline = "\r\n" if lines[k + 1].endswith("\r\n") else "\n"
    return "".join(lines[: k + 1] + [f"Frames: {n_keep}{newline}", lines[k + 2]] + body[:n_keep])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--seconds", type=float, required=True, help="seconds to keep from the start")
    p.add_argument("--extra-frames", type=int, default=0, help="frames kept beyond --seconds (a lead-in)")
    args = p.parse_args(argv)
    try:
        with open(args.src, encoding="utf-8", newline="") as fh:  # keep the line endings as they are
            text = fh.read()
        out = trim_bvh_text(text, args.seconds, args.extra_frames, str(args.src))
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.dst.parent.mkdir(parents=True, exist_ok=True)
    args.dst.write_text(out, encoding="utf-8", newline="")
    print(f"{args.dst}: {out.split('Frames:')[-1].split()[0]} frames, {len(out.encode()) / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
