#!/usr/bin/env python
"""What the overlay video costs the tracking loop, per frame: drawing, handing the frame to the
writer, and the wait at the end.

    python scripts/bench_overlay.py SEQ --frames 60                    # H.264 (imageio-ffmpeg) and mp4v
    python scripts/bench_overlay.py SEQ --frames 60 --old old_overlay.py   # and another module

The tracker runs first (its time is not counted); then for each writer the same frames are
drawn (``draw_overlay``) and written, and the times on the calling thread are reported
(median ms per frame for drawing and for ``write``; ``close`` in ms in all), the CPU time per
frame of every thread and of the encoder process (less sensitive to other load on the machine
than the wall times), and the file's size. ``--old FILE``: a module with ``draw_overlay`` and ``OverlayWriter`` (e.g. an earlier
version of torchmocap/viz/overlay.py) measured the same way.
"""
from __future__ import annotations

import argparse
import importlib.util
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.config import load_config  # noqa: E402
from torchmocap.sources import open_sequence  # noqa: E402
from torchmocap.tracking import Tracker  # noqa: E402
from torchmocap.viz import overlay  # noqa: E402


def measure(module, make_writer, frames, results, tracker, seq, path) -> dict:
    cpu0 = time.process_time()
    child0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w = make_writer(path)
    draw_ms, write_ms = [], []
    for frame, result in zip(frames, results):
        t0 = time.perf_counter()
        img = module.draw_overlay(frame.left, frame.right, tracker.model, tracker.sampler, seq.rig, result.q,
                                  result.blobs, f"{frame.index:4d} {result.state} conf {result.confidence:.2f}")
        t1 = time.perf_counter()
        w.write(img)
        t2 = time.perf_counter()
        draw_ms.append(1e3 * (t1 - t0))
        write_ms.append(1e3 * (t2 - t1))
    t0 = time.perf_counter()
    w.close()
    close_ms = 1e3 * (time.perf_counter() - t0)
    child1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = time.process_time() - cpu0 + (child1.ru_utime - child0.ru_utime) + (child1.ru_stime - child0.ru_stime)
    return dict(draw=float(np.median(draw_ms)), write=float(np.median(write_ms)), close=close_ms,
                cpu=1e3 * cpu / len(frames),
                per_frame=float(np.mean(draw_ms) + np.mean(write_ms) + close_ms / len(frames)),
                kb=Path(path).stat().st_size / 1e3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("seq", type=Path)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--old", type=Path, default=None, help="another overlay module to measure the same way")
    args = p.parse_args(argv)
    seq = open_sequence(args.seq)
    tracker = Tracker(load_config(None), seq.rig, seq.subject, fps=seq.fps)
    n = min(args.frames, seq.num_frames)
    frames = list(seq.frames(0, n))
    results = [tracker.step(f.left, f.right, f.index, f.time_s) for f in frames]
    writers = {"h264 (imageio-ffmpeg)": (overlay, lambda path: overlay.OverlayWriter(path, seq.fps, codec="h264")),
               "mp4v (OpenCV)": (overlay, lambda path: overlay.OverlayWriter(path, seq.fps, codec="mp4v"))}
    if args.old is not None:
        spec = importlib.util.spec_from_file_location("old_overlay", args.old)
        old = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(old)
        writers[f"{args.old.name}"] = (old, lambda path: old.OverlayWriter(path, seq.fps))
    h, w = frames[0].left.shape[:2]
    print(f"{args.seq}: {n} frames of {w}x{h}; per frame on the tracking thread (median ms), close (ms in all),\n"
          "CPU time per frame (all threads, the ffmpeg process included)")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (module, make) in writers.items():
            r = measure(module, make, frames, results, tracker, seq, Path(tmp) / "o.mp4")
            print(f"  {name:24s} draw {r['draw']:5.1f}  write {r['write']:5.2f}  close {r['close']:6.0f}  "
                  f"=> {r['per_frame']:5.1f} ms per frame in all; CPU {r['cpu']:5.1f} ms per frame; {r['kb']:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
