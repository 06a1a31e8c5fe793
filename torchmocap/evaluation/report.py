"""What an evaluation reports: each run measured from its written outputs, the aggregates over
runs and sequences, and the results files (``results.json``, ``results.csv``, ``results.md``,
the PNG plots; docs/formats.md §6).

Every number is computed from a run's written ``joints.csv`` / ``poses.csv`` (read by
:mod:`torchmocap.outputs.reader`) with :func:`torchmocap.metrics.summarise`, so serial and
batched runs are measured alike.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from torchmocap.metrics import per_frame_error_mm, summarise
from torchmocap.outputs import json_safe, read_joints, read_poses
from torchmocap.sources import open_sequence

__all__ = ["METRICS", "load_estimates", "measure_run", "aggregate", "format_tables", "write_results", "plot_results"]

METRICS = ("mpjpe_mm", "mpjpe_after_init_mm", "pck100", "elbow_angle_error_deg", "shoulder_angle_error_deg",
           "jitter_mm", "frames_to_init", "lost_frames_after_init", "fps")
"""Per-run scalars that are aggregated (mean and std over runs) per sequence and overall."""


# -------------------------------------------------------------------------- measures
def load_estimates(run_dir, joint_names, frames: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A run's written estimates on frames 0..frames-1: key points ``[frames, K, 3]`` (mm,
    joints.csv, for the K ``joint_names``), configurations ``[frames, D]`` (poses.csv) and the D
    DOF names (its header); NaN where a frame is absent."""
    run_dir = Path(run_dir)
    est = read_joints(run_dir / "joints.csv", np.arange(frames), joint_names)
    poses = read_poses(run_dir / "poses.csv")
    q = np.full((frames, len(poses.dof_names)), np.nan)
    keep = (poses.frames >= 0) & (poses.frames < frames)
    q[poses.frames[keep]] = poses.q[keep]
    return est, q, poses.dof_names


def measure_run(job, summary: dict) -> dict:
    """The record of one run (a :class:`~torchmocap.evaluation.jobs.RunJob` and its summary):
    ``metrics.summarise`` of its written outputs against the truth, the per-frame error (mm,
    2 decimals, None where undefined) and the run's settings."""
    with open_sequence(job.sequence) as seq:
        n = int(summary["frames"])
        truth = seq.truth_joints_mm[:n]
        names = list(seq.truth_joint_names)
        est, est_q, dofs = load_estimates(job.out_dir, names, n)
        poses = seq.truth_poses
        truth_q = poses[1][:n] if poses is not None and list(poses[0]) == dofs else None
    m = summarise(est, truth, names, est_q, truth_q, dofs)
    m["fps"] = float(summary["fps"])
    return {
        "sequence": job.name, "path": str(job.sequence), "run": job.run, "seed": job.seed, "frames": n,
        "metrics": m, "frame_error_mm": json_safe([round(float(v), 2) for v in per_frame_error_mm(est, truth)]),
        "per_stage_ms": summary.get("per_stage_ms"), "batch_size": summary.get("batch_size", 1),
        "reinitialisations": summary.get("reinitialisations"), "out_dir": str(job.out_dir),
        "error": summary.get("error") if summary.get("failed") else None,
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


# --------------------------------------------------------------------------- tables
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
                                    + [f"**{_pm(overall[k], s, d, overall['sequences'])}**"
                                       for k, _, s, d in _COLUMNS]) + " |")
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
            "per-run mean; (n/m): only n of m runs, or sequences, had a value). "
            "after init / jitter / lost frames / angles count from the first of 10 "
            "frames in a row under 80 mm; lost = frame MPJPE > 150 mm; fps = sequence frames per "
            "second of wall time, end to end (batched: the batch's throughput).")
    return ("## Accuracy per sequence\n\n" + "\n".join(lines) + "\n\n" + note
            + "\n\n## Error per joint (mm, mean over runs)\n\n" + "\n".join(jl) + "\n")


def write_results(results: dict, out: Path) -> None:
    """results.json (non-finite numbers null), results.csv (one row per run) and results.md."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(json_safe(results), indent=1))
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


# ---------------------------------------------------------------------------- plots
def _frame_errors(record: dict) -> np.ndarray:
    """``[T]`` a run record's per-frame error (mm), NaN where undefined."""
    return np.array([np.nan if v is None else v for v in record["frame_error_mm"]], dtype=float)


def plot_results(results: dict, out: Path) -> list[Path]:
    """Error over time per sequence (one line per run) and per-joint bars, as PNG (Agg)."""
    # matplotlib takes ~1 s to import and is needed only here (not with --no-plots)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    by_seq: dict[str, list[dict]] = {}
    for r in results["runs"]:
        by_seq.setdefault(r["sequence"], []).append(r)
    for name, rs in by_seq.items():
        fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
        for r in sorted(rs, key=lambda r: r["run"]):
            err = _frame_errors(r)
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
        finite = np.concatenate([_frame_errors(r) for r in rs])
        finite = finite[np.isfinite(finite)]  # a failed run has no error on any frame
        ax.set_ylim(0, max(200.0, min(600.0, float(finite.max()) * 1.05 if finite.size else 0.0)))
        ax.legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.0, 0.9))
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / f"error_over_time_{name.replace('/', '__')}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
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
