"""``python -m torchmocap.evaluation.suite SEQ_OR_SUITE... --out OUT``: accuracy and speed against ground truth.

Expands every suite folder (one with ``suite.yaml``, or with sequence subfolders) into its
sequences, tracks every sequence that has ``truth/joints.csv`` R times with seeds 0..R-1, and
writes to OUT:

```
OUT/results.json    configuration, one record per run (metrics, per-frame error), per sequence
                    and overall aggregates (mean and std over runs)
OUT/results.csv     one row per run
OUT/results.md      the tables: per sequence and overall, and the error per joint
OUT/error_over_time_<sequence>.png   frame error of every run, with the 80 / 150 mm lines
OUT/per_joint.png   mean error per joint (bars: all sequences; dots: each sequence)
OUT/runs/<sequence>/run<r>/   the tracker's outputs of each run (poses.csv, joints.csv,
                    summary.json, config.yaml; DESIGN.md §5)
```

``--batched`` runs several sequences and seeds as one batched particle filter (``BatchTracker``,
state ``[S, N, D]``), as many at a time as share subject, calibration and fps (at most
``--max-batch``); ``--serial`` runs them one by one through ``track.track_sequence``. The
default is batched on CUDA and serial on the CPU: on the 2-core CPU machine batching measured
0.9-1.2x (the particle work grows with S x N and the per-sequence image line and blob search
cannot be shared), and a serial run's result depends only on its own seed, while a batched
run's particles also depend on which runs share its batch (one generator per batch).
Every number in the tables is computed from the written ``joints.csv`` / ``poses.csv`` by
``metrics.summarise``, so both modes are measured alike. fps is sequence frames per second of
wall time, end to end (reading images and writing outputs included); for a batch it is the
batch's throughput (all its frames over its wall time), so serial and batched compare directly.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import yaml

from torchmocap import __version__
from torchmocap.body import SubjectError
from torchmocap.geometry.camera import CalibrationError
from torchmocap.tracking.config import ConfigError, config_to_dict, replace_path, save_config
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.metrics import per_frame_error_mm, summarise

__all__ = ["RunJob", "expand_sequences", "make_jobs", "run_serial", "run_batched", "load_run", "aggregate",
           "evaluate", "format_tables", "write_results", "plot_results", "main", "METRICS"]

METRICS = ("mpjpe_mm", "mpjpe_after_init_mm", "pck100", "elbow_angle_error_deg", "shoulder_angle_error_deg",
           "jitter_mm", "frames_to_init", "lost_frames_after_init", "fps")
"""Per-run scalars that are aggregated (mean and std over runs) per sequence and overall."""


# ----------------------------------------------------------------------------- inputs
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
    """Jobs for every sequence with ground truth, seeds 0..runs-1; and the skipped sequences."""
    jobs, skipped = [], []
    for seq, name in zip(seqs, _names(seqs)):
        if not (seq / "truth" / "joints.csv").is_file():
            skipped.append(seq)
            continue
        for r in range(runs):
            jobs.append(RunJob(seq, name, r, r, out / "runs" / name.replace("/", "__") / f"run{r}"))
    return jobs, skipped


# ------------------------------------------------------------------------- tracking
def _job_config(cfg, job: RunJob):
    return replace_path(cfg, "tracker.seed", job.seed)


def run_serial(jobs: Sequence[RunJob], cfg, max_frames: int | None = None, quiet: bool = True,
               log: Callable = print) -> dict[RunJob, dict]:
    """Track each job one by one with ``track.track_sequence``; ``{job: summary}``."""
    from torchmocap.track import track_sequence

    out = {}
    for k, job in enumerate(jobs):
        t0 = time.perf_counter()
        summary = track_sequence(job.sequence, job.out_dir, _job_config(cfg, job), max_frames=max_frames, quiet=True)
        summary["wall_s"] = time.perf_counter() - t0
        summary["batch_size"] = 1
        out[job] = summary
        if not quiet:
            log(f"[{k + 1}/{len(jobs)}] {job.name} run {job.run}: {summary['frames']} frames, {summary['fps']:.1f} fps")
    return out


def run_batched(jobs: Sequence[RunJob], cfg, max_frames: int | None = None, max_batch: int = 8,
                quiet: bool = True, log: Callable = print) -> dict[RunJob, dict]:
    """Track the jobs in batches of up to ``max_batch`` (``BatchTracker``): jobs whose trackers
    share subject, calibration and fps go together. Writes the same per-run outputs as
    ``track_sequence``; ``{job: summary}``."""
    from torchmocap.tracking.batch import BatchTracker, batch_key
    from torchmocap.outputs.writer import RunWriter
    from torchmocap.tracking.tracker import Tracker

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
        bt = BatchTracker([t for _, _, t in batch])
        n = [s.num_frames if max_frames is None else min(max_frames, s.num_frames) for _, s, _ in batch]
        writers = []
        try:
            for job, seq, tracker in batch:
                job.out_dir.mkdir(parents=True, exist_ok=True)
                save_config(tracker.config, job.out_dir / "config.yaml")
                writers.append(RunWriter(job.out_dir, tracker.model.dof_names, tracker.model.keypoint_names))
            stage_ms = {k: [] for k in ("imaging", "blobs", "filter", "estimate")}
            unconfident = [0] * len(batch)
            for i in range(max(n)):
                read = {id(seq): seq[i] for (_, seq, _), n_s in zip(batch, n) if i < n_s}
                frames = [read[id(seq)] if i < n_s else None for (_, seq, _), n_s in zip(batch, n)]
                pairs = [None if f is None else (f.left, f.right) for f in frames]
                results = bt.step(pairs, i)
                for s, r in enumerate(results):
                    if r is not None:
                        writers[s].write(r)
                        unconfident[s] += not r.confident
                if any(r is not None and r.state != "missing" for r in results):
                    for k, v in bt.timings_ms.items():
                        stage_ms[k].append(v)
            elapsed = time.perf_counter() - t_start
        finally:
            for w in writers:
                w.close()
        per_stage = {k: float(np.median(v)) if v else float("nan") for k, v in stage_ms.items()}
        throughput = sum(n) / elapsed if elapsed > 0 else float("nan")
        for s, (job, seq, tracker) in enumerate(batch):
            summary = {
                "sequence": str(job.sequence), "frames": n[s], "fps": throughput,
                "per_stage_ms": per_stage, "per_stage_note": f"batch of {len(batch)}: per frame of the whole batch",
                "tracking_fps": len(batch) * 1e3 / sum(per_stage.values()),
                "frames_without_confident_estimate": int(unconfident[s]),
                "reinitialisations": tracker.reinitialisations, "colors": getattr(tracker, "color_note", None),
                "particles": cfg.filter.particles, "likelihood": cfg.cues.likelihood,
                "device": str(tracker.device), "fk": cfg.body.fk, "batch_size": len(batch), "wall_s": elapsed,
                "versions": _versions(),
            }
            writers[s].write_summary(summary)
            out[job] = summary
        if not quiet:
            names = ", ".join(sorted({j.name for j, _, _ in batch}))
            log(f"[batch {b + 1}/{len(batches)}] {len(batch)} runs ({names}): {max(n)} frames, "
                f"{throughput:.1f} sequence-frames/s")
    for seq in opened.values():
        seq.close()
    return out


def _versions() -> dict:
    return {"torchmocap": __version__, "torch": torch.__version__, "python": platform.python_version()}


# -------------------------------------------------------------------------- measures
def load_run(run_dir, joint_names, frames: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A run's written estimates: key points ``[T, K, 3]`` (joints.csv), configurations
    ``[T, D]`` (poses.csv; NaN where a frame is absent) and the DOF names (its header)."""
    run_dir = Path(run_dir)
    col = {n: i for i, n in enumerate(joint_names)}
    est = np.full((frames, len(joint_names), 3), np.nan)
    with open(run_dir / "joints.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            f, j = int(row["frame"]), col.get(row["joint"])
            if j is not None and 0 <= f < frames:
                est[f, j] = (float(row["x_mm"]), float(row["y_mm"]), float(row["z_mm"]))
    with open(run_dir / "poses.csv", newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        dofs = [h for h in header if h not in ("frame", "time_s", "confidence", "state")]
        cols = [header.index(n) for n in dofs]
        q = np.full((frames, len(dofs)), np.nan)
        for row in reader:
            f = int(row[0])
            if 0 <= f < frames:
                q[f] = [float(row[c]) for c in cols]
    return est, q, dofs


def measure_run(job: RunJob, summary: dict) -> dict:
    """The record of one run: ``metrics.summarise`` of its written outputs against the truth."""
    with open_sequence(job.sequence) as seq:
        n = int(summary["frames"])
        truth = seq.truth_joints_mm[:n]
        names = list(seq.truth_joint_names)
        est, est_q, dofs = load_run(job.out_dir, names, n)
        poses = seq.truth_poses
        truth_q = poses[1][:n] if poses is not None and list(poses[0]) == dofs else None
    m = summarise(est, truth, names, est_q, truth_q, dofs)
    m["fps"] = float(summary["fps"])
    return {
        "sequence": job.name, "path": str(job.sequence), "run": job.run, "seed": job.seed, "frames": n,
        "metrics": m, "frame_error_mm": [None if not math.isfinite(v) else round(float(v), 2)
                                         for v in per_frame_error_mm(est, truth)],
        "per_stage_ms": summary.get("per_stage_ms"), "batch_size": summary.get("batch_size", 1),
        "reinitialisations": summary.get("reinitialisations"), "out_dir": str(job.out_dir),
    }


def _mean_std(values) -> dict:
    v = np.array([np.nan if x is None else float(x) for x in values], dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"mean": float("nan"), "std": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0, "n": int(v.size)}


def aggregate(records: list[dict]) -> dict:
    """Per sequence (mean and std over its runs) and overall.

    Overall: each metric's mean is the mean over sequences of the per-sequence means; its std
    is the std over runs of the run's mean over the sequences (the spread a rerun of the whole
    evaluation would show). Per joint: the mean over runs (and over sequences, overall).
    """
    by_seq: dict[str, list[dict]] = {}
    for r in records:
        by_seq.setdefault(r["sequence"], []).append(r)
    sequences = {}
    for name, rs in by_seq.items():
        entry = {"runs": len(rs), "frames": rs[0]["frames"], "path": rs[0]["path"]}
        for key in METRICS:
            entry[key] = _mean_std([r["metrics"].get(key) for r in rs])
        joints = rs[0]["metrics"]["per_joint_mm"].keys()
        entry["per_joint_mm"] = {j: _mean_std([r["metrics"]["per_joint_mm"][j] for r in rs]) for j in joints}
        sequences[name] = entry
    overall: dict = {"sequences": len(sequences), "runs": len(records)}
    run_ids = sorted({r["run"] for r in records})
    for key in METRICS:
        seq_means = [e[key]["mean"] for e in sequences.values()]
        per_run = []
        for k in run_ids:
            vals = [r["metrics"].get(key) for r in records if r["run"] == k]
            vals = [v for v in vals if v is not None and math.isfinite(v)]
            per_run.append(float(np.mean(vals)) if vals else float("nan"))
        m = _mean_std(seq_means)
        s = _mean_std(per_run)
        overall[key] = {"mean": m["mean"], "std": s["std"], "n": m["n"]}
    joints = next(iter(sequences.values()))["per_joint_mm"].keys() if sequences else []
    overall["per_joint_mm"] = {j: _mean_std([e["per_joint_mm"][j]["mean"] for e in sequences.values()])
                               for j in joints}
    return {"sequences": sequences, "overall": overall}


# --------------------------------------------------------------------------- outputs
_COLUMNS = (  # (key, header, scale, decimals)
    ("mpjpe_mm", "MPJPE mm", 1.0, 1), ("mpjpe_after_init_mm", "after init mm", 1.0, 1),
    ("pck100", "PCK@100 %", 100.0, 1), ("elbow_angle_error_deg", "elbow deg", 1.0, 1),
    ("shoulder_angle_error_deg", "shoulder deg", 1.0, 1), ("jitter_mm", "jitter mm", 1.0, 2),
    ("frames_to_init", "init frame", 1.0, 1), ("lost_frames_after_init", "lost frames", 1.0, 1),
    ("fps", "fps", 1.0, 1),
)


def _pm(stat: dict, scale: float = 1.0, decimals: int = 1, of: int | None = None) -> str:
    """``mean ± std``; ``(n/of)`` when only n of ``of`` values were finite (e.g. runs that
    never initialised have no error after initialisation); ``–`` when none was."""
    mean, std = stat["mean"] * scale, stat["std"] * scale
    if not math.isfinite(mean):
        return "–"
    text = f"{mean:.{decimals}f} ± {std:.{decimals}f}" if math.isfinite(std) else f"{mean:.{decimals}f}"
    return text + (f" ({stat['n']}/{of})" if of is not None and stat.get("n", of) < of else "")


def format_tables(results: dict) -> str:
    """The markdown tables of ``results`` (per sequence + overall; error per joint)."""
    agg = results["aggregate"]
    seqs, overall = agg["sequences"], agg["overall"]
    head = ["sequence", "runs", "frames"] + [c[1] for c in _COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for name, e in seqs.items():
        lines.append("| " + " | ".join([name, str(e["runs"]), str(e["frames"])]
                                        + [_pm(e[k], s, d, e["runs"]) for k, _, s, d in _COLUMNS]) + " |")
    lines.append("| " + " | ".join(["**overall**", str(overall["runs"]), ""]
                                    + [f"**{_pm(overall[k], s, d, overall['sequences'])}**" for k, _, s, d in _COLUMNS]) + " |")
    joints = list(overall.get("per_joint_mm", {}))
    jl = ["| sequence | " + " | ".join(joints) + " |", "|---|" + "---:|" * len(joints)]
    for name, e in seqs.items():
        jl.append(f"| {name} | " + " | ".join(f"{e['per_joint_mm'][j]['mean']:.0f}" for j in joints) + " |")
    jl.append("| **overall** | " + " | ".join(f"**{overall['per_joint_mm'][j]['mean']:.0f}**" for j in joints) + " |")
    cfg = results["config"]
    note = (f"N = {cfg['filter']['particles']} particles, likelihood {cfg['cues']['likelihood']}, "
            f"{results['runs_per_sequence']} runs per sequence (seeds 0..{results['runs_per_sequence'] - 1}), "
            f"{results['mode']}, device {results['device']}, {results['threads']} threads. "
            "Values: mean ± std over runs (overall: mean over sequences ± std over runs of the "
            "per-run mean; (n/m): only n of m runs, or sequences, had a value). after init / jitter / lost frames / angles count from the first of 10 "
            "frames in a row under 80 mm; lost = frame MPJPE > 150 mm; fps = sequence frames per "
            "second of wall time, end to end (batched: the batch's throughput).")
    return ("## Accuracy per sequence\n\n" + "\n".join(lines) + "\n\n" + note
            + "\n\n## Error per joint (mm, mean over runs)\n\n" + "\n".join(jl) + "\n")


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def write_results(results: dict, out: Path) -> None:
    """results.json, results.csv (one row per run) and results.md."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(_clean(results), indent=1))
    records = results["runs"]
    joints = list(records[0]["metrics"]["per_joint_mm"]) if records else []
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sequence", "run", "seed", "frames", *METRICS, "max_error_after_init_mm", "batch_size",
                    *(f"{j}_mm" for j in joints)])
        for r in records:
            m = r["metrics"]

            def fmt(v):
                return "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.6g}"
            w.writerow([r["sequence"], r["run"], r["seed"], r["frames"], *(fmt(m.get(k)) for k in METRICS),
                        fmt(m.get("max_error_after_init_mm")), r["batch_size"],
                        *(fmt(m["per_joint_mm"][j]) for j in joints)])
    (out / "results.md").write_text("# torchmocap evaluation\n\n" + format_tables(results))


def plot_results(results: dict, out: Path) -> list[Path]:
    """Error over time per sequence (one line per run) and per-joint bars, as PNG (Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    by_seq: dict[str, list[dict]] = {}
    for r in results["runs"]:
        by_seq.setdefault(r["sequence"], []).append(r)
    fps_of = {}
    for name, rs in by_seq.items():
        fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
        for r in sorted(rs, key=lambda r: r["run"]):
            err = np.array([np.nan if v is None else v for v in r["frame_error_mm"]], dtype=float)
            line, = ax.plot(np.arange(len(err)), err, lw=1.2, label=f"run {r['run']} (seed {r['seed']}): "
                            f"{r['metrics']['mpjpe_mm']:.0f} mm")
            t0 = r["metrics"]["frames_to_init"]
            if t0 < len(err):
                ax.axvline(t0, color=line.get_color(), lw=0.8, ls=":")
        ax.axhline(80, color="0.5", lw=0.8, ls="--")
        ax.axhline(150, color="tab:red", lw=0.8, ls="--")
        ax.text(0.995, 80, " init < 80 mm", va="bottom", ha="right", fontsize=7, color="0.4",
                transform=ax.get_yaxis_transform())
        ax.text(0.995, 150, " lost > 150 mm", va="bottom", ha="right", fontsize=7, color="tab:red",
                transform=ax.get_yaxis_transform())
        ax.set(xlabel="frame", ylabel="MPJPE (mm)", title=f"{name}: error over time (dotted: initialised)")
        ax.set_ylim(0, max(200.0, min(600.0, np.nanmax([np.nanmax(np.array(
            [np.nan if v is None else v for v in r["frame_error_mm"]], dtype=float)) for r in rs]) * 1.05)))
        ax.legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.0, 0.9))
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / f"error_over_time_{name.replace('/', '__')}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
        fps_of[name] = rs
    agg = results["aggregate"]
    joints = list(agg["overall"].get("per_joint_mm", {}))
    if joints:
        fig, ax = plt.subplots(figsize=(9, 3.8), dpi=110)
        x = np.arange(len(joints))
        per_run = {}  # the per-run per-joint error averaged over sequences: the whiskers
        for r in results["runs"]:
            per_run.setdefault(r["run"], []).append([r["metrics"]["per_joint_mm"][j] for j in joints])
        runs = np.array([np.nanmean(np.array(v, dtype=float), axis=0) for v in per_run.values()])
        mean = np.array([agg["overall"]["per_joint_mm"][j]["mean"] for j in joints])
        err = runs.std(axis=0, ddof=1) if len(runs) > 1 else None
        ax.bar(x, mean, color="tab:blue", alpha=0.6, yerr=err, capsize=3, label="all sequences (± std over runs)")
        seqs = agg["sequences"]
        named = len(seqs) <= 8  # beyond that a legend of names would cover the plot
        for k, (name, e) in enumerate(seqs.items()):
            dx = (k - (len(seqs) - 1) / 2) * min(0.6 / max(len(seqs), 1), 0.12)
            style = dict(label=name) if named else dict(color="0.35", alpha=0.5,
                                                        label="each sequence" if k == 0 else None)
            ax.plot(x + dx, [e["per_joint_mm"][j]["mean"] for j in joints], "o", ms=3.5, **style)
        ax.set_xticks(x, [j.replace("_", "\n") for j in joints], fontsize=8)
        ax.set(ylabel="mean error (mm)", title=f"error per joint ({len(seqs)} sequences)")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = out / "per_joint.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written


# --------------------------------------------------------------------------- driver
def evaluate(paths: Sequence, out, cfg, runs: int = 3, batched: bool | None = None, max_frames: int | None = None,
             max_batch: int = 8, plots: bool = True, quiet: bool = True, log: Callable = print) -> dict:
    """Evaluate ``cfg`` on the sequences of ``paths``; writes OUT (see the module docstring).

    ``batched``: True (``run_batched``), False (``run_serial``), None: batched on CUDA only.

    Returns:
        the results dict (as in results.json): ``config``, ``runs`` (one record per run, see
        ``measure_run``), ``aggregate`` (``aggregate``), ``wall_s`` and the settings.
    """
    from torchmocap.tracking.tracker import resolve_device

    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    out = Path(out)
    seqs = expand_sequences(paths)
    jobs, skipped = make_jobs(seqs, runs, out)
    for s in skipped:
        log(f"skipping {s}: no truth/joints.csv")
    if not jobs:
        raise SequenceError("no sequence with ground truth (truth/joints.csv) to evaluate")
    if batched is None:  # the default: batched where it pays (see the module docstring)
        batched = resolve_device(cfg.tracker.device).type == "cuda"
    if batched and cfg.tracker.partitioned:
        log("note: partitioned sampling is not batched; running serially")
        batched = False
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    t0 = time.perf_counter()
    if batched:
        summaries = run_batched(jobs, cfg, max_frames, max_batch, quiet=quiet, log=log)
    else:
        summaries = run_serial(jobs, cfg, max_frames, quiet=quiet, log=log)
    wall = time.perf_counter() - t0
    records = [measure_run(job, summaries[job]) for job in jobs]
    results = {
        "config": config_to_dict(cfg), "mode": "batched" if batched else "serial", "runs_per_sequence": runs,
        "max_frames": max_frames, "max_batch": max_batch if batched else 1, "device": str(resolve_device(cfg.tracker.device)),
        "threads": torch.get_num_threads(), "wall_s": wall, "versions": _versions(),
        "skipped": [str(s) for s in skipped], "runs": records, "aggregate": aggregate(records),
    }
    write_results(results, out)
    if plots:
        results["plots"] = [str(p) for p in plot_results(results, out)]
    return results


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.evaluation.suite", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="+", metavar="SEQ_OR_SUITE", help="sequence folders and/or suite folders")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper.yaml settings)")
    ap.add_argument("--runs", type=int, default=3, help="runs per sequence, seeds 0..R-1 (default 3)")
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None)
    ap.add_argument("--particles", type=int, default=None, help="number of particles N")
    ap.add_argument("--likelihood", default=None, help="override cues.likelihood, e.g. eq6+eq9, eq2+eq3")
    ap.add_argument("--max-frames", type=int, default=None, help="track only the first K frames of each sequence")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--batched", dest="batched", action="store_true", default=None,
                      help="several sequences and seeds in one batched filter (default on CUDA)")
    mode.add_argument("--serial", dest="batched", action="store_false",
                      help="one run at a time with track_sequence (default on the CPU)")
    ap.add_argument("--max-batch", type=int, default=8, help="most runs per batch (memory: S x N particles)")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def resolve_config(args):
    """The configuration from --config and the overrides (as ``track.resolve_config``)."""
    from torchmocap.track import resolve_config as track_resolve

    ns = argparse.Namespace(config=args.config, particles=args.particles, device=args.device, seed=None,
                            likelihood=args.likelihood)
    return track_resolve(ns)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        if args.runs < 1 or args.max_batch < 1 or (args.max_frames is not None and args.max_frames < 1):
            raise ConfigError("--runs, --max-batch and --max-frames must be >= 1")
        cfg = resolve_config(args)
        results = evaluate(args.inputs, args.out, cfg, args.runs, args.batched, args.max_frames, args.max_batch,
                           plots=not args.no_plots, quiet=args.quiet)
    except (ConfigError, SequenceError, CalibrationError, SubjectError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_tables(results))
    print(f"{len(results['runs'])} runs in {results['wall_s']:.1f} s ({results['mode']}); "
          f"results in {args.out}/ (results.md, results.json, results.csv, *.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
