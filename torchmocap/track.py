"""``python -m torchmocap.track [SEQ] --out OUT``: track a recorded stereo sequence.

With no SEQ it runs the embedded default: renders a short procedural scene (about 5 s) into a
temporary folder, tracks it, prints the accuracy against its ground truth and the frame rate,
and writes the outputs and an overlay video to ``./torchmocap-out/``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from torchmocap import __version__
from torchmocap.body import SubjectError
from torchmocap.geometry.camera import CalibrationError
from torchmocap.config import ConfigError, load_config, replace_path, save_config
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.outputs.writer import RunWriter
from torchmocap.metrics import summarise

__all__ = ["main", "track_sequence", "DEFAULT_SCENE"]

DEFAULT_SCENE = dict(motion="procedural:wave", level="cluttered", seconds=5.0, seed=0)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.track", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seq", nargs="?", help="sequence folder (DESIGN.md §5); omit for the embedded demo")
    ap.add_argument("--out", default=None, help="output folder (default: ./torchmocap-out)")
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper.yaml settings)")
    ap.add_argument("--particles", type=int, default=None, help="number of particles N")
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--likelihood", default=None, help="override cues.likelihood, e.g. eq6+eq9, eq2+eq3")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch CPU threads (default: all cores; with --live one core fewer, for the capture thread)")
    ap.add_argument("--overlay", action="store_true", help="write overlay.mp4 (always on for the demo)")
    ap.add_argument("--max-frames", type=int, default=None, help="track only the first frames")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    from torchmocap.sources.streams import add_source_options  # --side-by-side, --live, --calib, --debug-maps
    add_source_options(ap)
    return ap


def resolve_config(args):
    cfg = load_config(args.config)
    for path, value in (("filter.particles", args.particles), ("tracker.device", args.device),
                        ("tracker.seed", args.seed), ("cues.likelihood", args.likelihood)):
        if value is not None:
            try:
                cfg = replace_path(cfg, path, value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"--{path.split('.')[-1]}: {exc}") from None
    return cfg


def track_sequence(seq_path, out_dir, cfg, overlay: bool = False, max_frames: int | None = None,
                   quiet: bool = False, log=print) -> dict:
    """Track one sequence folder, writing outputs frame by frame; returns the summary dict."""
    from torchmocap.tracking.tracker import Tracker

    seq = seq_path if hasattr(seq_path, "frames") else open_sequence(seq_path)  # a folder or a frame source
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
    n = seq.num_frames if max_frames is None else min(max_frames, seq.num_frames)
    overlay_writer = None
    if overlay:
        from torchmocap.viz import OverlayWriter, draw_overlay
        overlay_writer = OverlayWriter(out / "overlay.mp4", seq.fps)
    truth = seq.truth_joints_mm
    estimates = np.full((n, tracker.model.K, 3), np.nan)
    est_q = np.full((n, tracker.model.D), np.nan)
    stage_ms = {k: [] for k in ("imaging", "blobs", "filter", "estimate")}
    unconfident = 0
    bar = None
    if not quiet:
        from tqdm import tqdm
        bar = tqdm(total=n, unit="frame", desc=Path(seq_path).name, file=sys.stderr)
    t_start = time.perf_counter()
    try:
        with RunWriter(out, tracker.model.dof_names, tracker.model.keypoint_names) as writer:
            for frame in seq.frames(0, n):
                result = tracker.step(frame.left, frame.right, frame.index, frame.time_s)
                writer.write(result)
                estimates[frame.index] = result.keypoints_mm.numpy()
                est_q[frame.index] = result.q.numpy()
                unconfident += not result.confident
                for k, v in result.timings_ms.items():
                    stage_ms[k].append(v)
                if overlay_writer is not None and not frame.missing:
                    text = f"{frame.index:4d} {result.state} conf {result.confidence:.2f}"
                    truth_k = truth[frame.index] if truth is not None else None
                    overlay_writer.write(draw_overlay(frame.left, frame.right, tracker.model, tracker.sampler, seq.rig,
                                                      result.q, result.blobs, text, truth_k))
                if bar is not None:
                    bar.update(1)
            elapsed = time.perf_counter() - t_start
            summary = {
                "sequence": str(seq_path), "frames": n, "fps": n / elapsed if elapsed > 0 else float("nan"),
                "per_stage_ms": {k: float(np.median(v)) if v else float("nan") for k, v in stage_ms.items()},
                "frames_without_confident_estimate": int(unconfident),
                "reinitialisations": tracker.reinitialisations,
                "colors": tracker.color_note,
                "particles": cfg.filter.particles, "likelihood": cfg.cues.likelihood,
                "device": str(tracker.device), "fk": cfg.body.fk,
                "versions": {"torchmocap": __version__, "torch": torch.__version__, "python": platform.python_version()},
            }
            summary["tracking_fps"] = 1e3 / sum(summary["per_stage_ms"].values())
            if truth is not None:
                truth_poses = seq.truth_poses
                tq = None
                if truth_poses is not None and list(truth_poses[0]) == tracker.model.dof_names:
                    tq = truth_poses[1][:n]
                summary["metrics"] = summarise(estimates, truth[:n], tracker.model.keypoint_names, est_q, tq,
                                               tracker.model.dof_names)
            writer.write_summary(summary)
    finally:
        if bar is not None:
            bar.close()
        if overlay_writer is not None:
            overlay_writer.close()
        seq.close()
    return summary


def _report(summary: dict, out: Path, log=print) -> None:
    log(f"tracked {summary['frames']} frames at {summary['fps']:.1f} fps end to end "
        f"({summary['tracking_fps']:.1f} fps tracking; per frame: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in summary["per_stage_ms"].items()) + ")")
    m = summary.get("metrics")
    if m:
        log(f"MPJPE {m['mpjpe_mm']:.1f} mm (after initialisation {m['mpjpe_after_init_mm']:.1f} mm), "
            f"PCK@100 {100 * m['pck100']:.1f}%, initialised at frame {m['frames_to_init']}, "
            f"lost frames after init {m['lost_frames_after_init']}")
    log(f"outputs in {out}/ (poses.csv, joints.csv, summary.json, config.yaml"
        + (", overlay.mp4)" if (out / "overlay.mp4").exists() else ")"))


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
        from torchmocap.sources.streams import open_cli_source
        source = open_cli_source(args, cfg, out)  # --side-by-side, --live, --debug-maps; None otherwise
        if source is not None:
            summary = track_sequence(source, out, cfg, overlay=args.overlay, max_frames=args.max_frames,
                                     quiet=args.quiet)
        elif args.seq is None:
            from torchmocap.synth.scene import make_scene
            with tempfile.TemporaryDirectory(prefix="torchmocap-demo-") as tmp:
                seq_dir = Path(tmp) / "demo"
                print(f"rendering the demo scene ({DEFAULT_SCENE['motion']}, {DEFAULT_SCENE['level']}, "
                      f"{DEFAULT_SCENE['seconds']:.0f} s) ...", flush=True)
                make_scene(DEFAULT_SCENE["motion"], DEFAULT_SCENE["level"], DEFAULT_SCENE["seconds"],
                           DEFAULT_SCENE["seed"], seq_dir)
                summary = track_sequence(seq_dir, out, cfg, overlay=True, max_frames=args.max_frames, quiet=args.quiet)
        else:
            summary = track_sequence(args.seq, out, cfg, overlay=args.overlay, max_frames=args.max_frames,
                                     quiet=args.quiet)
    except (ConfigError, SequenceError, CalibrationError, SubjectError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _report(summary, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
