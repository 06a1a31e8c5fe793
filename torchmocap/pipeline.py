"""Track one sequence: frames from a source -> :class:`~torchmocap.tracking.Tracker` -> the run
folder (``poses.csv``, ``joints.csv``, ``summary.json``, ``config.yaml``; docs/formats.md §4),
an optional overlay video and, where the source has ground truth, the accuracy measures.

:func:`track_sequence` is what ``python -m torchmocap.track`` and the serial evaluation run;
:func:`report_summary` prints its summary the way the command does.
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from torchmocap._version import __version__
from torchmocap.config import save_config
from torchmocap.metrics import summarise
from torchmocap.outputs import RunWriter
from torchmocap.sources import open_sequence
from torchmocap.tracking import Tracker
from torchmocap.viz import OverlayWriter, draw_overlay

__all__ = ["track_sequence", "report_summary", "software_versions"]


def software_versions() -> dict:
    """``{"torchmocap", "torch", "python"}`` version strings, for summaries and results."""
    return {"torchmocap": __version__, "torch": torch.__version__, "python": platform.python_version()}


def track_sequence(seq_path, out_dir, cfg, overlay: bool = False, max_frames: int | None = None,
                   quiet: bool = False, log: Callable = print) -> dict:
    """Track one sequence, writing outputs frame by frame; returns the summary dict.

    Args:
        seq_path: a sequence folder, or an open frame source (``frames``, ``rig``, ``subject``,
            ``fps``, ``num_frames``, ``truth_joints_mm``, ``truth_poses``, ``close``); closed at
            the end.
        out_dir: the run folder (created).
        cfg: the ``TrackConfig`` (saved as ``config.yaml``).
        overlay: also write ``overlay.mp4``.
        max_frames: track only the first frames.
        quiet: no progress bar (on stderr).

    Returns:
        the ``summary.json`` content: frames, fps (end to end), per_stage_ms (medians),
        tracking_fps, reinitialisations, settings, versions and, with ground truth, ``metrics``
        (``torchmocap.metrics.summarise``).
    """
    seq = seq_path if hasattr(seq_path, "frames") else open_sequence(seq_path)  # a folder or a frame source
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
    n = seq.num_frames if max_frames is None else min(max_frames, seq.num_frames)
    overlay_writer = OverlayWriter(out / "overlay.mp4", seq.fps) if overlay else None
    truth = seq.truth_joints_mm
    estimates = np.full((n, tracker.model.K, 3), np.nan)
    est_q = np.full((n, tracker.model.D), np.nan)
    stage_ms = {k: [] for k in ("imaging", "blobs", "filter", "estimate")}
    unconfident = 0
    bar = None if quiet else tqdm(total=n, unit="frame", desc=Path(seq_path).name, file=sys.stderr)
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
                "versions": software_versions(),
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


def report_summary(summary: dict, out: Path, log: Callable = print) -> None:
    """The lines ``python -m torchmocap.track`` prints after a run: speed, per-stage times, the
    accuracy (when the summary has ``metrics``) and where the outputs are."""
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
