"""A run folder refined into another: ``refine_run(RUN, SEQ, OUT, mode)`` (``python -m torchmocap.refine``).

The run's estimates (``poses.csv``) are refined on the sequence's frames and written as a run of
their own (``poses.csv``, ``joints.csv`` with the run's states, ``summary.json``, ``config.yaml``,
``subject.yaml``), so export, evaluate and the plots work on it. Modes:

- ``frame``: each estimate refined on its frame (``refine_poses``; the run keeps no particles,
  so the batch is the estimate alone);
- ``trajectory``: all frames jointly (``refine_trajectory``), the frames' image evidence kept in
  memory (``[F, C, 1, H, W]`` maps: 120 frames at 320 x 240 are ~110 MB);
- ``smooth``: the pure smoother (``smooth_trajectory``), no images.

The image evidence is recomputed with the run's configuration: its colour intervals learned
again from the first frames (the same frames give the same intervals), the blobs searched near
the run's previous estimate. Frames without an estimate stay without one (state kept).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from torchmocap.blobs import BlobObservation
from torchmocap.body import save_subject
from torchmocap.config import save_config
from torchmocap.metrics import summarise
from torchmocap.outputs import RunWriter
from torchmocap.outputs.manifest import utc_now
from torchmocap.outputs.reader import load_run
from torchmocap.outputs.run_folder import OutputFolderError, prepare_output_folder
from torchmocap.refine.cost import FrameCost, FrameEvidence, RefineSettings
from torchmocap.refine.frame import refine_poses
from torchmocap.refine.trajectory import accel_sigma, refine_trajectory, smooth_trajectory
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.tracking import FrameResult, Tracker

__all__ = ["MODES", "refine_run", "refine_estimates"]

MODES = ("frame", "trajectory", "smooth")


def _evidence(tracker: Tracker, seq, frames: np.ndarray, q: torch.Tensor, state: list[str]):
    """Per frame of the run: ``(maps [C, 1, H, W], blobs)`` from the tracker's image line and
    blob search (near the run's previous estimate), None where the image is missing."""
    out, last_q, last_blobs = [], None, None
    index = {int(f): i for i, f in enumerate(frames)}
    for frame in seq.frames(int(frames[0]), int(frames[-1]) + 1):
        i = index.get(frame.index)
        if i is None:
            continue
        if frame.missing or not tracker.learn_colors_once(frame.left, frame.right):
            out.append(None)
            continue
        maps = tracker.image_maps(np.stack((frame.left, frame.right)))
        settled = last_q is not None and state[i - 1] == "tracking"
        blobs = tracker.blob_search.find(maps, None, last_q, last_blobs, settled)
        out.append((maps, blobs))
        last_q = q[i] if bool(torch.isfinite(q[i]).all()) else None
        last_blobs = blobs
    return out


def refine_estimates(tracker: Tracker, q: torch.Tensor, evidence: list, mode: str, settings: RefineSettings,
                     fps: float) -> torch.Tensor:
    """``q [F, D]`` (NaN rows: no estimate) refined by ``mode`` on ``evidence`` (one
    ``(maps, blobs)`` or None per frame; unused by ``smooth``) -> ``[F, D]``, NaN where ``q`` is."""
    valid = torch.isfinite(q).all(-1)
    model = tracker.model
    if mode == "smooth":
        accel = accel_sigma(model.is_angle.cpu(), settings, fps).numpy()
        out = torch.from_numpy(smooth_trajectory(q.numpy(), model.noise_sigma.cpu().double().numpy(), accel,
                                                 settings.smooth_closeness)).float()
    else:
        cost = FrameCost(tracker.likelihood, model, settings)
        dev = tracker.device
        seen = [i for i in range(len(q)) if bool(valid[i]) and evidence[i] is not None]
        empty = (evidence[seen[0]][0], BlobObservation.missing()) if seen else None
        filled = [e if e is not None else empty for e in evidence]
        out = q.clone()
        if mode == "frame" and seen:
            ev = FrameEvidence.stack([filled[i] for i in seen], dev)
            est = q[seen].to(dev)
            out[seen] = refine_poses(cost, est[:, None], ev, est)[0].detach().cpu()
        elif mode == "trajectory" and seen:
            ok = valid.clone()
            ok[[i for i in range(len(q)) if evidence[i] is None]] = False  # no image: no image term
            q_in = torch.where(ok[:, None], q, float("nan")).to(dev)
            out = refine_trajectory(cost, q_in, FrameEvidence.stack(filled, dev), fps)[0].detach().cpu()
    return torch.where(valid[:, None], out, float("nan"))


def refine_run(run_dir, seq_path, out_dir, mode: str = "trajectory", settings: RefineSettings | None = None,
               overwrite: bool = False, log: Callable = print, command: list[str] | None = None,
               overrides: dict | None = None) -> dict:
    """Refine the run in ``run_dir`` on the sequence ``seq_path`` into ``out_dir``; returns the
    summary (``summary.json``: ``refine`` {mode, source_run, ms_per_frame, settings}, frames,
    states, and ``metrics`` where the sequence has ground truth). ``settings`` default to the
    run's configuration's ``refine`` section, with ``overrides`` (field -> value) applied.

    Raises:
        ValueError: an unknown mode. ExportError/ConfigError: an unreadable run.
        SequenceError: the run's frames are not in the sequence. OutputFolderError: ``out_dir``
            is the run, inside the sequence or holds another run (without ``overwrite``).
    """
    if mode not in MODES:
        raise ValueError(f"unknown refine mode '{mode}' (use one of {', '.join(MODES)})")
    started = utc_now()
    run = load_run(run_dir)
    seq = open_sequence(seq_path)
    try:
        if len(run.frames) and int(run.frames.max()) >= seq.num_frames:
            raise SequenceError(f"{seq_path}: has {seq.num_frames} frames, the run {run_dir} has frame "
                                f"{int(run.frames.max())}: not the run's sequence?")
        if Path(out_dir).resolve() == Path(run_dir).resolve():
            raise OutputFolderError(f"--out {out_dir}: is the run to refine; choose another folder with --out")
        prepare_output_folder(Path(out_dir), [Path(seq_path)], overwrite=overwrite, log=log)
        tracker = Tracker(run.config, seq.rig, run.subject, fps=seq.fps)
        settings = dataclasses.replace(run.config.refine if settings is None else settings, **(overrides or {}))
        if run.dof_names != tracker.model.dof_names:
            raise SequenceError(f"{run_dir}: poses.csv's DOFs are not the configuration's body model's")
        q = torch.from_numpy(run.q).float()
        t0 = time.perf_counter()
        evidence = [None] * len(q) if mode == "smooth" else _evidence(tracker, seq, run.frames, q, run.state)
        t1 = time.perf_counter()
        refined = refine_estimates(tracker, q, evidence, mode, settings, seq.fps)
        t2 = time.perf_counter()
        truth = seq.truth_joints_mm
        truth_names = list(getattr(seq, "truth_joint_names", tracker.model.keypoint_names))
    finally:
        seq.close()
    out = Path(out_dir)
    save_config(run.config, out / "config.yaml")
    save_subject(tracker.model.subject, out / "subject.yaml")
    with torch.no_grad():
        keypoints = tracker.model.keypoints(torch.nan_to_num(refined).to(tracker.device)).cpu()
    keypoints[~torch.isfinite(refined).all(-1)] = float("nan")
    states: dict[str, int] = {}
    with RunWriter(out, tracker.model.dof_names, tracker.model.keypoint_names) as writer:
        for i, frame in enumerate(run.frames):
            writer.write(FrameResult(int(frame), float(run.time_s[i]), refined[i], keypoints[i],
                                     float(run.confidence[i]), float("nan"), float("nan"), run.state[i],
                                     BlobObservation.missing()))
            states[run.state[i]] = states.get(run.state[i], 0) + 1
        F = max(1, len(q))
        summary = {
            "sequence": str(seq_path), "started_utc": started, "command": command,
            "ended_utc": utc_now(),
            "frames": len(q), "frames_planned": len(q), "frames_done": len(q), "finished": True, "interrupted": False,
            "states": states,
            "refine": {"mode": mode, "source_run": str(run_dir), "evidence_ms_per_frame": 1e3 * (t1 - t0) / F,
                       "ms_per_frame": 1e3 * (t2 - t1) / F, "settings": dict(settings.__dict__)},
        }
        if truth is not None and len(q):
            est = keypoints.numpy()
            cols = [tracker.model.keypoint_names.index(n) for n in truth_names]
            summary["metrics"] = summarise(est[:, cols], truth[run.frames], truth_names, refined.numpy(),
                                           None, tracker.model.dof_names)
        writer.write_summary(summary)
    return summary
