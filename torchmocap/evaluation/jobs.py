"""The runs of an evaluation: sequences found in suite folders, one job per sequence and seed,
and the two ways of tracking them (one by one, or several in one batched particle filter).

Both runners write every job's run folder (``poses.csv``, ``joints.csv``, ``summary.json``,
``config.yaml``; docs/formats.md §4) and return ``{job: summary}``.

* :func:`run_serial` tracks one job at a time with :func:`torchmocap.pipeline.track_sequence`;
  a run's result depends only on its own seed.

A run the tracker refuses (:data:`RUN_FAILURES`: no shirt colour found in the sequence, left and
right swapped) does not stop the evaluation: its files so far stay, its summary says why
(``error``), and it counts as a run without an estimate on any frame (:func:`failed_summary`).
* :func:`run_batched` tracks up to ``max_batch`` jobs at once (``BatchTracker``, state
  ``[S, N, D]``), as many as share subject, calibration and fps; a batched run's particles also
  depend on which runs share its batch (one generator per batch). On the 2-core CPU machine
  batching measured 0.9-1.2x (the particle work grows with S x N and the per-sequence image
  line and blob search cannot be shared); it pays on CUDA.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import yaml

from torchmocap.body import save_subject
from torchmocap.config import replace_path, save_config
from torchmocap.outputs import RunWriter
from torchmocap.outputs.manifest import inputs_manifest, run_manifest, utc_now
from torchmocap.pipeline import software_versions, track_sequence
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.tracking import BatchTracker, Tracker, batch_key
from torchmocap.tracking.evidence import CamerasSwapped, ShirtNotFound
from torchmocap.tracking.memory import check_particles_fit

__all__ = ["EvaluationInterrupted", "RUN_FAILURES", "RunJob", "expand_sequences", "failed_summary", "make_jobs",
           "run_serial", "run_batched"]

RUN_FAILURES = (ShirtNotFound, CamerasSwapped)
"""What the tracker raises for a sequence it cannot track (the inputs' fault, not the code's):
an evaluation records such a run as failed and goes on."""


class EvaluationInterrupted(Exception):
    """The runs were stopped (``stop()`` turned true) after ``runs_done`` of ``runs`` runs; the
    stopped run's folder has its outputs and ``"interrupted": true`` in its summary."""

    def __init__(self, runs_done: int, runs: int):
        super().__init__(f"interrupted after {runs_done} of {runs} runs")
        self.runs_done, self.runs = runs_done, runs


def _is_sequence(path: Path) -> bool:
    return (path / "calib.yaml").is_file()


def expand_sequences(paths: Sequence) -> list[Path]:
    """Sequence folders named by ``paths``: a sequence folder itself; a suite folder's
    sequences (those listed in its ``suite.yaml``, in order, else every subfolder holding a
    ``calib.yaml``, sorted). Duplicates are dropped.

    Raises:
        SequenceError: a path that is neither a sequence nor a folder of sequences.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if not p.is_dir():
            raise SequenceError(f"{p}: no such folder")
        if _is_sequence(p):
            found = [p]
        elif (p / "suite.yaml").is_file():
            try:
                index = yaml.safe_load((p / "suite.yaml").read_text()) or {}
            except yaml.YAMLError as exc:
                raise SequenceError(f"{p / 'suite.yaml'}: not valid YAML ({exc})") from None
            names = [e["name"] for e in index.get("sequences", []) if isinstance(e, dict) and "name" in e]
            found = [p / n for n in names if _is_sequence(p / n)]
            missing = [n for n in names if not _is_sequence(p / n)]
            if missing:
                print(f"warning: {p / 'suite.yaml'} lists {len(missing)} sequence(s) without a folder "
                      f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''})", file=sys.stderr)
        else:
            found = sorted(c for c in p.iterdir() if c.is_dir() and _is_sequence(c))
        if not found:
            raise SequenceError(f"{p}: neither a sequence (calib.yaml) nor a folder of sequences")
        out += [f for f in found if f.resolve() not in {o.resolve() for o in out}]
    return out


@dataclasses.dataclass(frozen=True)
class RunJob:
    """One tracking run: a sequence with one seed."""

    sequence: Path
    name: str
    """Unique display name of the sequence (its folder name, with the parent's when needed)."""
    run: int
    seed: int
    out_dir: Path


def _names(seqs: list[Path]) -> list[str]:
    names = [s.name for s in seqs]
    if len(set(names)) < len(names):
        names = [f"{s.parent.name}/{s.name}" if names.count(s.name) > 1 else s.name for s in seqs]
    return names


def make_jobs(seqs: list[Path], runs: int, out: Path) -> tuple[list[RunJob], list[Path]]:
    """Jobs for every sequence with ground truth, seeds 0..runs-1 (run folders
    ``out/runs/<name>/run<r>``); and the skipped sequences."""
    jobs, skipped = [], []
    for seq, name in zip(seqs, _names(seqs)):
        if not (seq / "truth" / "joints.csv").is_file():
            skipped.append(seq)
            continue
        for r in range(runs):
            jobs.append(RunJob(seq, name, r, r, out / "runs" / name.replace("/", "__") / f"run{r}"))
    return jobs, skipped


def _job_config(cfg, job: RunJob):
    return replace_path(cfg, "tracker.seed", job.seed)


def failed_summary(job: "RunJob", error: Exception, max_frames: int | None = None, log: Callable = print) -> dict:
    """The summary of a run that stopped with ``error`` (one of :data:`RUN_FAILURES`): the one
    its run folder holds, with ``error``, ``failed`` and ``frames`` = the whole sequence's (up to
    ``max_frames``), so that it is measured as a run without an estimate on every frame it did
    not write; ``fps`` NaN. Logs one line."""
    path = job.out_dir / "summary.json"
    summary = json.loads(path.read_text()) if path.is_file() else {}
    with open_sequence(job.sequence) as seq:
        frames = seq.num_frames if max_frames is None else min(max_frames, seq.num_frames)
    summary.update(frames=frames, fps=float("nan"), error=str(error), failed=True, batch_size=1)
    log(f"{job.name} run {job.run} failed (counted as no estimate on any frame): {error}")
    return summary


def run_serial(jobs: Sequence[RunJob], cfg, max_frames: int | None = None, quiet: bool = True,
               log: Callable = print, stop: Callable[[], bool] | None = None) -> dict[RunJob, dict]:
    """Track each job one by one with ``pipeline.track_sequence``; ``{job: summary}`` (plus
    ``wall_s`` and ``batch_size`` 1). ``stop()`` true: the current run ends after its current
    frame and :class:`EvaluationInterrupted` is raised."""
    out = {}
    for k, job in enumerate(jobs):
        t0 = time.perf_counter()
        try:
            summary = track_sequence(job.sequence, job.out_dir, _job_config(cfg, job), max_frames=max_frames,
                                     quiet=True, stop=stop)
        except RUN_FAILURES as exc:
            out[job] = failed_summary(job, exc, max_frames, log)
            continue
        if summary["interrupted"]:
            raise EvaluationInterrupted(k, len(jobs))
        summary["wall_s"] = time.perf_counter() - t0
        summary["batch_size"] = 1
        out[job] = summary
        if not quiet:
            log(f"[{k + 1}/{len(jobs)}] {job.name} run {job.run}: {summary['frames']} frames, {summary['fps']:.1f} fps")
    return out


def run_batched(jobs: Sequence[RunJob], cfg, max_frames: int | None = None, max_batch: int = 8,
                quiet: bool = True, log: Callable = print,
                stop: Callable[[], bool] | None = None) -> dict[RunJob, dict]:
    """Track the jobs in batches of up to ``max_batch`` (``BatchTracker``): jobs whose trackers
    share subject, calibration and fps go together. Writes the same per-run outputs as
    ``track_sequence``; ``{job: summary}`` (its ``fps`` the batch's throughput, its
    ``per_stage_ms`` per frame of the whole batch). ``stop()`` true: the batch ends after its
    current frame, its summaries say ``"interrupted": true``, and :class:`EvaluationInterrupted`
    is raised."""
    if max_batch < 1:
        raise ValueError(f"max_batch must be >= 1, got {max_batch}")
    groups: dict[tuple, list] = {}
    opened: dict[Path, object] = {}  # each sequence opened once; its runs share the frames read
    for job in jobs:
        seq = opened.get(job.sequence) or opened.setdefault(job.sequence, open_sequence(job.sequence))
        tracker = Tracker(_job_config(cfg, job), seq.rig, seq.subject, fps=seq.fps)
        groups.setdefault(batch_key(tracker), []).append((job, seq, tracker))
    batches = [g[i:i + max_batch] for g in groups.values() for i in range(0, len(g), max_batch)]
    out = {}
    for b, batch in enumerate(batches):
        t_start = time.perf_counter()
        check_particles_fit(batch[0][2], sequences=len(batch))  # S x N particles, before any is allocated
        bt = BatchTracker([t for _, _, t in batch])
        n = [s.num_frames if max_frames is None else min(max_frames, s.num_frames) for _, s, _ in batch]
        writers = []
        try:
            summaries = []  # each run's manifest, as track_sequence writes it (written now and at the end)
            for (job, seq, tracker), n_s in zip(batch, n):
                job.out_dir.mkdir(parents=True, exist_ok=True)
                save_config(tracker.config, job.out_dir / "config.yaml")
                save_subject(tracker.model.subject, job.out_dir / "subject.yaml")
                writers.append(RunWriter(job.out_dir, tracker.model.dof_names, tracker.model.keypoint_names))
                summaries.append(run_manifest(job.sequence, job.out_dir, n_s, inputs_manifest(job.sequence)))
                writers[-1].write_summary(summaries[-1])
            stage_ms = {k: [] for k in ("imaging", "blobs", "filter", "estimate")}
            states: list[dict[str, int]] = [{} for _ in batch]
            unconfident = [0] * len(batch)
            done = [0] * len(batch)
            interrupted = False
            for i in range(max(n)):
                if stop is not None and stop():
                    interrupted = True
                    break
                read = {id(seq): seq[i] for (_, seq, _), n_s in zip(batch, n) if i < n_s}
                frames = [read[id(seq)] if i < n_s else None for (_, seq, _), n_s in zip(batch, n)]
                pairs = [None if f is None else (f.left, f.right) for f in frames]
                results = bt.step(pairs, i)
                for s, r in enumerate(results):
                    if r is not None:
                        writers[s].write(r)
                        done[s] += 1
                        unconfident[s] += not r.confident
                        states[s][r.state] = states[s].get(r.state, 0) + 1
                if any(r is not None and r.state != "missing" for r in results):
                    for k, v in bt.timings_ms.items():
                        stage_ms[k].append(v)
            elapsed = time.perf_counter() - t_start
        finally:
            for w in writers:
                w.close()
        per_stage = {k: float(np.median(v)) if v else float("nan") for k, v in stage_ms.items()}
        throughput = sum(done) / elapsed if elapsed > 0 else float("nan")
        for s, (job, seq, tracker) in enumerate(batch):
            summary = summaries[s]
            summary.update({
                "ended_utc": utc_now(), "frames": done[s], "frames_done": done[s], "states": states[s],
                "finished": not interrupted, "interrupted": interrupted, "fps": throughput,
                "per_stage_ms": per_stage, "per_stage_note": f"batch of {len(batch)}: per frame of the whole batch",
                "tracking_fps": len(batch) * 1e3 / stage_sum if (stage_sum := sum(per_stage.values())) > 0
                else float("nan"),
                "frames_without_confident_estimate": int(unconfident[s]),
                "reinitialisations": tracker.reinitialisations, "colors": getattr(tracker, "color_note", None),
                "particles": cfg.filter.particles, "likelihood": cfg.cues.likelihood,
                "device": str(tracker.device), "fk": cfg.body.fk, "batch_size": len(batch), "wall_s": elapsed,
                "versions": software_versions(),
            })
            failure = None if interrupted else tracker.colour_search_failure(str(job.sequence))
            if failure is not None:
                summary["error"] = str(failure)
            writers[s].write_summary(summary)
            out[job] = summary if failure is None else failed_summary(job, failure, max_frames, log)
        if not quiet:
            names = ", ".join(sorted({j.name for j, _, _ in batch}))
            log(f"[batch {b + 1}/{len(batches)}] {len(batch)} runs ({names}): {max(n)} frames, "
                f"{throughput:.1f} sequence-frames/s")
        if interrupted:
            for seq in opened.values():
                seq.close()
            raise EvaluationInterrupted(len(out) - len(batch), len(jobs))
    for seq in opened.values():
        seq.close()
    return out
