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
from torchmocap.body import save_subject
from torchmocap.config import save_config
from torchmocap.metrics import summarise
from torchmocap.outputs import RunWriter
from torchmocap.outputs.manifest import inputs_manifest, run_manifest, utc_now
from torchmocap.outputs.run_folder import prepare_output_folder
from torchmocap.sources import DebugMaps, ReadAhead, SequenceError, open_sequence
from torchmocap.tracking import Tracker
from torchmocap.tracking.memory import check_particles_fit
from torchmocap.viz import OverlayWriter

__all__ = ["track_sequence", "report_summary", "software_versions"]


def software_versions() -> dict:
    """``{"torchmocap", "torch", "python"}`` version strings, for summaries and results."""
    return {"torchmocap": __version__, "torch": torch.__version__, "python": platform.python_version()}


def track_sequence(seq_path, out_dir, cfg, overlay: bool = False, max_frames: int | None = None,
                   quiet: bool = False, log: Callable = print, overwrite: bool = False,
                   stop: Callable[[], bool] | None = None, run_info: dict | None = None,
                   refiner: Callable | None = None) -> dict:
    """Track one sequence, writing outputs frame by frame; returns the summary dict.

    ``summary.json`` is written before the first frame (``"finished": false``) and again at the
    end, so a killed run still says what it was. When ``stop()`` turns true the run ends after
    the current frame, with every output written and ``"interrupted": true``; a
    ``KeyboardInterrupt`` inside a frame also rewrites the summary (interrupted) before it goes on.

    Args:
        seq_path: a sequence folder, or an open frame source (``frames``, ``rig``, ``subject``,
            ``fps``, ``num_frames``, ``truth_joints_mm``, ``truth_poses``, ``close``); closed at
            the end.
        out_dir: the run folder (created); refused when it holds another run (unless
            ``overwrite``: that run's files are removed first) or lies inside the sequence
            folder (``outputs.prepare_output_folder``).
        cfg: the ``TrackConfig`` (saved as ``config.yaml``).
        overlay: also write ``overlay.mp4``.
        max_frames: track only the first frames.
        quiet: no progress bar (on stderr).
        log: where the line about removed files goes.
        overwrite: replace another run in ``out_dir``.
        stop: polled between frames; True ends the run (Ctrl-C / SIGTERM in the commands).
        refiner: ``(tracker, left, right, result) -> result`` after each frame's step, e.g.
            ``torchmocap.refine.online.FrameRefiner`` (``track --refine frame``); its
            ``timings_ms`` stages join ``per_stage_ms``.
        run_info: manifest entries of the caller: ``command`` (argv), ``config_file``, ``calib``
            and ``video`` (the input files of a video or live source).

    Returns:
        the ``summary.json`` content: the manifest (``started_utc``, ``ended_utc``, ``command``,
        ``inputs`` with hashes, ``config_sha256``, ``frames_planned``, ``frames_done``,
        ``finished``, ``interrupted``), frames, fps (end to end), per_stage_ms (medians),
        tracking_fps, reinitialisations, settings, versions and, with ground truth, ``metrics``
        (``torchmocap.metrics.summarise``).

    Raises:
        OutputFolderError: an ``out_dir`` that would mix or destroy data.
        ConfigError: ``filter.particles`` does not fit in memory (``tracking.memory``).
    """
    is_folder = not hasattr(seq_path, "frames")
    info = dict(run_info or {})
    seq_name = str(seq_path)
    out = Path(out_dir)
    seq = open_sequence(seq_path) if is_folder else seq_path
    if is_folder and cfg.compute.read_ahead_frames > 0:  # PNG decoding overlaps the tracking
        seq = ReadAhead(seq, depth=cfg.compute.read_ahead_frames)
    try:
        tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
        check_particles_fit(tracker)
        source_path = Path(seq_path) if is_folder else getattr(seq, "path", None)  # a source's folder or video
        seq_dir = source_path if source_path is not None and Path(source_path).is_dir() else None
        video = source_path if source_path is not None and Path(source_path).is_file() else None
        prepare_output_folder(out, [seq_dir] if seq_dir is not None else [], overwrite=overwrite, log=log)
        n = seq.num_frames if max_frames is None else min(max_frames, seq.num_frames)
        save_config(cfg, out / "config.yaml")
        save_subject(tracker.model.subject, out / "subject.yaml")
        summary = {
            **run_manifest(seq_name, out, n, inputs_manifest(seq_dir, info.get("video", video), info.get("calib"),
                                                            info.get("config_file")), info.get("command")),
            "particles": cfg.filter.particles, "likelihood": cfg.cues.likelihood,
            "device": str(tracker.device), "fk": cfg.body.fk, "versions": software_versions(),
        }
    except BaseException:
        seq.close()
        raise
    debug_maps = _delegate_of(seq, DebugMaps)  # --debug-maps: the maps the tracker computed
    if debug_maps is not None:
        debug_maps.follow_tracker()
    overlay_writer = OverlayWriter(out / "overlay.mp4", seq.fps) if overlay else None
    truth = seq.truth_joints_mm
    estimates = np.full((n, tracker.model.K, 3), np.nan)
    est_q = np.full((n, tracker.model.D), np.nan)
    stage_ms = {k: [] for k in ("imaging", "blobs", "filter", "estimate")}
    unconfident = done = 0
    states: dict[str, int] = {}  # frames per state
    last_note = ""  # the tracker's last word on a frame (why there is no estimate)
    bar = None if quiet else tqdm(total=n, unit="frame", desc=Path(seq_name).name, file=sys.stderr)
    t_start = time.perf_counter()
    try:
        with RunWriter(out, tracker.model.dof_names, tracker.model.keypoint_names) as writer:
            writer.write_summary(summary)
            try:
                for frame in seq.frames(0, n):
                    if stop is not None and stop():
                        summary["interrupted"] = True
                        break
                    result = tracker.step(frame.left, frame.right, frame.index, frame.time_s)
                    if debug_maps is not None:
                        debug_maps.tracked(frame.index, tracker.last_maps)
                    if refiner is not None:
                        result = refiner(tracker, frame.left, frame.right, result)
                    if (color_note := tracker.take_color_note()) is not None:
                        log(color_note)  # which shirt colour the tracker took, once
                    writer.write(result)
                    done += 1
                    states[result.state] = states.get(result.state, 0) + 1
                    last_note = result.note or last_note
                    estimates[frame.index] = result.keypoints_mm.numpy()
                    est_q[frame.index] = result.q.numpy()
                    unconfident += not result.confident
                    for k, v in result.timings_ms.items():
                        stage_ms.setdefault(k, []).append(v)
                    if overlay_writer is not None and not frame.missing:
                        text = f"{frame.index:4d} {result.state} conf {result.confidence:.2f}"
                        truth_k = truth[frame.index] if truth is not None else None
                        q = result.q if result.has_estimate else None
                        # the FK here; projecting, drawing and encoding on the writer's thread
                        overlay_writer.write_frame(frame.left, frame.right, tracker.model, tracker.sampler, seq.rig,
                                                   q, result.blobs, text, truth_k)
                    if bar is not None:
                        bar.update(1)
                if not summary["interrupted"] and (failure := tracker.colour_search_failure(seq_name)) is not None:
                    raise failure  # below: the frames done stay, summary.json says why
            except KeyboardInterrupt:  # a second Ctrl-C, or no handler: the summary says so, then it goes on
                summary.update(frames=done, frames_done=done, interrupted=True, ended_utc=utc_now())
                writer.write_summary(summary)
                raise
            except Exception as exc:  # e.g. no shirt found, cameras swapped: the frames done stay, and say so
                summary.update(frames=done, frames_done=done, ended_utc=utc_now(), error=str(exc),
                               colors=tracker.color_note, states=states)
                writer.write_summary(summary)
                raise
            elapsed = time.perf_counter() - t_start
            summary.update({
                "ended_utc": utc_now(), "frames_done": done, "finished": not summary["interrupted"],
                "frames": done, "fps": done / elapsed if elapsed > 0 else float("nan"),
                "per_stage_ms": {k: float(np.median(v)) if v else float("nan") for k, v in stage_ms.items()},
                "frames_without_confident_estimate": int(unconfident), "states": states,
                "no_tracking_note": last_note if not states.get("tracking") else None,
                "reinitialisations": tracker.reinitialisations,
                "colors": tracker.color_note,
            })
            stage_sum = sum(summary["per_stage_ms"].values())
            summary["tracking_fps"] = 1e3 / stage_sum if stage_sum > 0 else float("nan")
            if truth is not None and done > 0:
                truth_poses = seq.truth_poses
                tq = None
                if truth_poses is not None and list(truth_poses[0]) == tracker.model.dof_names:
                    tq = truth_poses[1][:done]
                # truth has the 11 key points of every body family; a full25 model has more
                truth_names = list(getattr(seq, "truth_joint_names", tracker.model.keypoint_names))
                try:
                    cols = [tracker.model.keypoint_names.index(name) for name in truth_names]
                except ValueError:
                    raise SequenceError(f"{seq_path}: truth/joints.csv names key points the model lacks: "
                                        f"{sorted(set(truth_names) - set(tracker.model.keypoint_names))}") from None
                summary["metrics"] = summarise(estimates[:done][:, cols], truth[:done], truth_names,
                                               est_q[:done], tq, tracker.model.dof_names)
            writer.write_summary(summary)
    finally:
        if bar is not None:
            bar.close()
        if overlay_writer is not None:
            overlay_writer.close()
        seq.close()
    return summary


def _delegate_of(source, kind):
    """The first wrapper of type ``kind`` in a chain of sources (``.source`` links), or None."""
    seen = 0
    while source is not None and seen < 16:
        if isinstance(source, kind):
            return source
        source = source.__dict__.get("source") if hasattr(source, "__dict__") else None
        seen += 1
    return None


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
            f"lost frames after init {m['lost_frames_after_init']}"
            + (f"; {m['frames_with_estimate']} of {m['frames']} frames have an estimate (the measures are over "
               f"those)" if m.get("frames_with_estimate", m["frames"]) < m["frames"] else ""))
    states = summary.get("states") or {}
    if summary.get("frames") and not states.get("tracking"):
        log("no frame was tracked (" + ", ".join(f"{k} {v}" for k, v in states.items()) + ")"
            + (f": {summary['no_tracking_note']}" if summary.get("no_tracking_note") else ""))
    log(f"outputs in {out}/ (poses.csv, joints.csv, summary.json, config.yaml, subject.yaml"
        + (", overlay.mp4)" if (out / "overlay.mp4").exists() else ")"))
