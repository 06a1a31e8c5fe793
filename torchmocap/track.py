"""``python -m torchmocap.track [SEQ] --out OUT``: track a recorded stereo sequence.

With no SEQ it runs the embedded default: renders a short procedural scene (about 5 s) into
``OUT/demo_scene/`` (kept, so that ``export OUT --truth OUT/demo_scene`` works on it), tracks it,
prints the accuracy against its ground truth and the frame rate, and writes the outputs and an
overlay video to ``OUT`` (default ``./torchmocap-out/``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch

from torchmocap.cli_common import StopSignals, add_config_options, positive_int, resolve_config, run_command
from torchmocap.outputs.reader import run_sequence
from torchmocap.outputs.run_folder import check_output_folder
from torchmocap.config import ConfigError
from torchmocap.pipeline import report_summary, track_sequence
from torchmocap.refine.offline import refine_run
from torchmocap.refine.online import FrameRefiner
from torchmocap.sources import add_source_options, open_cli_source
from torchmocap.synth.scene import make_scene, scene_is_current

__all__ = ["build_parser", "main", "DEFAULT_SCENE"]

DEFAULT_SCENE = dict(motion="procedural:wave", level="cluttered", seconds=5.0, seed=0)
"""The embedded demo's scene (``torchmocap.synth.scene.make_scene`` arguments)."""
DEMO_SCENE_DIR = "demo_scene"
"""The demo's scene folder inside OUT (kept after the run; re-rendered only when its settings change)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.track", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seq", nargs="?", help="sequence folder (docs/formats.md §1); omit for the embedded demo")
    ap.add_argument("--out", default=None, help="output folder (default: ./torchmocap-out); one that holds "
                    "another run is refused unless --overwrite")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the run in OUT: its files (and only those) are removed first")
    add_config_options(ap)
    ap.add_argument("--threads", type=positive_int, default=None,
                    help="torch CPU threads (default: all cores; with --live one core fewer, for the capture thread)")
    ap.add_argument("--overlay", action="store_true", help="write overlay.mp4 (always on for the demo)")
    ap.add_argument("--max-frames", type=positive_int, default=None, help="track only the first frames")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--refine", choices=("frame", "trajectory"), default=None,
                    help="frame: refine each frame's estimate by gradient steps on its frame (written in OUT); "
                    "trajectory: after tracking, refine all frames jointly into OUT/refined/ (docs/refinement.md)")
    add_source_options(ap)  # --side-by-side, --live, --calib, --debug-maps
    return ap


def _render_demo(out: Path, args) -> Path:
    """Render :data:`DEFAULT_SCENE` into ``OUT/demo_scene`` (unless a complete one of the same
    settings is there); returns the folder. The scene stays, ground truth included."""
    seq_dir = out / DEMO_SCENE_DIR
    scene = (DEFAULT_SCENE["motion"], DEFAULT_SCENE["level"], DEFAULT_SCENE["seconds"], DEFAULT_SCENE["seed"])
    what = f"the demo scene ({scene[0]}, {scene[1]}, {scene[2]:.0f} s)"
    if scene_is_current(seq_dir, *scene):
        print(f"{what}: rendered before, in {seq_dir}/", flush=True)
    else:
        print(f"rendering {what} into {seq_dir}/ ...", flush=True)
        make_scene(*scene, seq_dir, progress=None if args.quiet else True)
    print(f"the scene stays there, with its ground truth: python -m torchmocap.export {out} --format plots "
          f"--truth {seq_dir}", flush=True)
    return seq_dir


def _is_demo(args) -> bool:
    """No SEQ and no other input: the embedded demo."""
    return args.seq is None and args.side_by_side is None and getattr(args, "live", None) is None


def _holds_demo_run(out: Path) -> bool:
    """Whether ``out`` holds a run of the demo: its summary.json names a ``demo_scene`` folder
    that lies in ``out`` (the name as written, relative to wherever the demo ran)."""
    sequence = run_sequence(out)
    return sequence is not None and Path(sequence).name == DEMO_SCENE_DIR and (out / DEMO_SCENE_DIR).is_dir()


def main(argv=None) -> int:
    """The command; its exit status: 0 done, 2 a usage or input error (one ``error:`` line), 130 /
    143 stopped by Ctrl-C / SIGTERM after the current frame (every output written), 1 a bug."""
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    args = build_parser().parse_args(argv)
    return run_command(lambda: _run(args, argv))


def _run(args, argv) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    elif getattr(args, "live", None) is not None:
        # the capture thread grabs all the time; with every core also running an OpenMP thread
        # they thrash (measured, 2 cores, one of them busy: 0.7 Hz with 2 threads, 6.3 Hz with 1)
        torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
    cfg = resolve_config(args)
    out = Path(args.out or "torchmocap-out")
    if _is_demo(args) and _holds_demo_run(out):
        args.overwrite = True  # the demo replaces its own earlier run (README's first command, run twice)
    # before cameras open or the demo renders; track_sequence checks again and removes (--overwrite)
    check_output_folder(out, [args.seq] if args.seq else [], overwrite=args.overwrite)
    args.run_info = {"command": ["python", "-m", "torchmocap.track", *argv], "config_file": args.config,
                     "calib": args.calib, "video": args.side_by_side}
    refiner = _refiner(args)
    demo = _is_demo(args)
    # the demo renders before the signal handlers: Ctrl-C there ends the command at once
    seq = _render_demo(out, args) if demo else args.seq
    # Ctrl-C / SIGTERM: stop after the current frame (with --live, the camera source takes
    # Ctrl-C over: it ends the stream, a normal end); the old handlers come back afterwards
    with StopSignals() as stop:
        source = open_cli_source(args, cfg, out)  # --side-by-side, --live, --debug-maps; None otherwise
        summary = track_sequence(source if source is not None else seq, out, cfg, overlay=args.overlay or demo,
                                 max_frames=args.max_frames, quiet=args.quiet, overwrite=args.overwrite,
                                 stop=stop, run_info=args.run_info, refiner=refiner)
    if summary["interrupted"]:
        print(f"interrupted after {summary['frames_done']} of {summary['frames_planned']} frames; "
              f"outputs in {out}/", file=sys.stderr)
        return stop.exit_code or 130
    report_summary(summary, out)
    if args.refine == "trajectory":
        _refine_trajectory(args, out)
    return 0


def _refiner(args):
    """``track --refine frame``: the per-frame refiner for ``track_sequence`` (else None);
    refuses ``--refine trajectory`` without a sequence folder (SEQ or the demo's), before
    tracking."""
    if args.refine == "trajectory" and (args.side_by_side is not None or getattr(args, "live", None) is not None):
        raise ConfigError("--refine trajectory needs a sequence folder SEQ (it reads the frames again); "
                          "use --refine frame for videos and live cameras")
    return FrameRefiner() if args.refine == "frame" else None


def _refine_trajectory(args, out: Path) -> None:
    """``track --refine trajectory``: the run in OUT refined jointly into OUT/refined/."""
    seq = args.seq if args.seq is not None else out / DEMO_SCENE_DIR  # checked by _refiner: a folder or the demo
    summary = refine_run(out, seq, out / "refined", "trajectory", overwrite=args.overwrite, log=print)
    m = summary.get("metrics")
    print(f"trajectory refinement: {summary['refine']['ms_per_frame']:.1f} ms a frame"
          + (f", MPJPE {m['mpjpe_mm']:.1f} mm, PCK@100 {100 * m['pck100']:.1f}%" if m else "")
          + f"; outputs in {out / 'refined'}/")


if __name__ == "__main__":
    sys.exit(main())
