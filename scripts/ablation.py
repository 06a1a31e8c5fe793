#!/usr/bin/env python
"""Cue ablation and particle-count sweep: MPJPE against N for each likelihood.

    python scripts/ablation.py --suite SUITE --particles 100 300 1000 3000 \\
        --likelihoods eq2 eq6 eq3 eq9 eq2+eq3 eq6+eq9 --runs 3 --out ablation

For every likelihood x N it runs ``torchmocap.evaluation.suite.evaluate`` on the suite (every
sequence with ground truth, seeds 0..R-1; --batched / --serial as in ``python -m torchmocap.evaluate``) into
OUT/<likelihood>/N<N>/, then writes OUT/ablation.md (tables), OUT/ablation.csv,
OUT/ablation.json and OUT/ablation.png (MPJPE and PCK@100 against N, log x axis, one line per
likelihood, whiskers: std over runs).

Edge-only likelihoods (eq1, eq2, eq6) and the region cue alone (eq3) have no cue that says
where the person is, so on their own they could not initialise from nothing; the tracker's
initialisation places the root from the shirt region or the face blob (``Tracker.
initial_particles``), so they still get a start near the person and the sweep measures how well
each cue keeps and refines the pose. eq9 alone sees only the head and hands.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.config import load_config, replace_path  # noqa: E402
from torchmocap.cues import parse_likelihood  # noqa: E402
from torchmocap.evaluation.suite import evaluate  # noqa: E402

KEYS = ("mpjpe_mm", "mpjpe_after_init_mm", "pck100", "frames_to_init", "lost_frames_after_init", "fps")


def _pm(stat, scale=1.0, decimals=1):
    m, s = stat["mean"], stat["std"]
    if m is None or not math.isfinite(m):
        return "–"
    return f"{m * scale:.{decimals}f} ± {s * scale:.{decimals}f}" if s is not None and math.isfinite(s) else f"{m * scale:.{decimals}f}"


def write_outputs(cells: dict, likelihoods, particles, out: Path, meta: dict) -> None:
    """ablation.json / .csv / .md / .png from ``cells[(likelihood, N)] = overall aggregate``."""
    (out / "ablation.json").write_text(json.dumps({"meta": meta, "cells": [
        {"likelihood": lik, "particles": n, **cells[(lik, n)]} for lik in likelihoods for n in particles
        if (lik, n) in cells]}, indent=1, default=lambda v: None))
    with open(out / "ablation.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["likelihood", "particles"] + [f"{k}_{s}" for k in KEYS for s in ("mean", "std")])
        for lik in likelihoods:
            for n in particles:
                if (lik, n) in cells:
                    c = cells[(lik, n)]
                    w.writerow([lik, n] + [c[k][s] for k in KEYS for s in ("mean", "std")])
    md = [f"# Cue ablation and particle sweep\n\n{meta['note']}\n"]
    for key, title, scale, dec in (("mpjpe_mm", "MPJPE (mm)", 1, 1), ("mpjpe_after_init_mm", "MPJPE after initialisation (mm)", 1, 1),
                                   ("pck100", "PCK@100 (%)", 100, 1), ("frames_to_init", "frames to initialise", 1, 1),
                                   ("lost_frames_after_init", "lost frames after initialisation", 1, 1),
                                   ("fps", "fps (sequence frames per second)", 1, 1)):
        md.append(f"\n## {title}: mean over sequences ± std over runs\n")
        md.append("| likelihood | " + " | ".join(f"N = {n}" for n in particles) + " |")
        md.append("|---|" + "---:|" * len(particles))
        for lik in likelihoods:
            md.append(f"| {lik} | " + " | ".join(_pm(cells[(lik, n)][key], scale, dec) if (lik, n) in cells else ""
                                                  for n in particles) + " |")
    (out / "ablation.md").write_text("\n".join(md) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    for lik in likelihoods:
        ns = [n for n in particles if (lik, n) in cells]
        for ax, key, scale in ((axes[0], "mpjpe_mm", 1.0), (axes[1], "pck100", 100.0)):
            m = np.array([np.nan if cells[(lik, n)][key]["mean"] is None else cells[(lik, n)][key]["mean"] for n in ns], float)
            s = np.array([np.nan if cells[(lik, n)][key]["std"] is None else cells[(lik, n)][key]["std"] for n in ns], float)
            ax.errorbar(ns, m * scale, yerr=s * scale, marker="o", ms=4, capsize=3, label=lik)
    for ax, label in ((axes[0], "MPJPE (mm)"), (axes[1], "PCK@100 (%)")):
        ax.set_xscale("log")
        ax.set_xticks(particles, [str(n) for n in particles])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set(xlabel="particles N", ylabel=label)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title("MPJPE against N (whiskers: std over runs)")
    axes[1].set_title("PCK@100 against N")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "ablation.png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", nargs="+", required=True, help="suite or sequence folders")
    ap.add_argument("--particles", type=int, nargs="+", default=[100, 300, 1000, 3000])
    ap.add_argument("--likelihoods", nargs="+", default=["eq2", "eq6", "eq3", "eq9", "eq2+eq3", "eq6+eq9"])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", required=True)
    ap.add_argument("--config", default=None)
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--batched", dest="batched", action="store_true", default=None,
                      help="runs in batched filters (default on CUDA)")
    mode.add_argument("--serial", dest="batched", action="store_false", help="one run at a time (default on the CPU)")
    ap.add_argument("--max-batch", type=int, default=8)
    ap.add_argument("--max-batch-particles", type=int, default=12000,
                    help="cap on S x N particles per batch (memory); the batch size is min(--max-batch, this / N)")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    for lik in args.likelihoods:
        try:
            parse_likelihood(lik)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = load_config(args.config)
    if args.device:
        base = replace_path(base, "compute.device", args.device)
    particles = sorted(args.particles)
    mode = {True: "batched", False: "serial", None: "batched on CUDA, serial on the CPU"}[args.batched]
    note = (f"{args.runs} runs per sequence, {mode}, "
            f"{'all' if args.max_frames is None else args.max_frames} frames per sequence, suite "
            f"{', '.join(args.suite)}. Edge-only and region-only likelihoods start from the tracker's "
            "initialisation (root placed from the shirt region or the face blob); they could not find "
            "the person on their own.")
    cells, t_all = {}, time.perf_counter()
    for lik in args.likelihoods:
        for n in particles:
            cfg = replace_path(replace_path(base, "cues.likelihood", lik), "filter.particles", n)
            folder = out / lik.replace("+", "_") / f"N{n}"
            t0 = time.perf_counter()
            res = evaluate(args.suite, folder, cfg, args.runs, batched=args.batched, max_frames=args.max_frames,
                           max_batch=max(1, min(args.max_batch, args.max_batch_particles // n)), plots=False, quiet=True)
            cells[(lik, n)] = {k: res["aggregate"]["overall"][k] for k in KEYS}
            m = cells[(lik, n)]["mpjpe_mm"]
            print(f"{lik:>8} N={n:<5}: MPJPE {_pm(m)} mm, PCK@100 {_pm(cells[(lik, n)]['pck100'], 100)} % "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
            write_outputs(cells, args.likelihoods, particles, out, {"note": note, "args": vars(args)})
    print(f"\n{len(cells)} cells in {time.perf_counter() - t_all:.0f} s\n")
    print((out / "ablation.md").read_text())
    print(f"wrote {out}/ablation.md, ablation.csv, ablation.json, ablation.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
