#!/usr/bin/env python
"""Batched evaluation (BatchTracker, one filter over [S, N, D]) against one run at a time.

    python scripts/bench_batched_eval.py                          # renders 2 scenes, 4 runs each
    python scripts/bench_batched_eval.py SUITE --runs 3 --particles 1000 --max-frames 100 --out DIR

Tracks the same jobs (every sequence x seeds 0..R-1) twice, serially (``pipeline.track_sequence``,
one Tracker per run) and batched (``evaluation.jobs.run_batched``, up to --max-batch runs per batch),
and prints the wall time of each (--repeats times, in the order serial, batched, batched,
serial, ... so that a drifting machine load hits both alike), the speed-up, the per-stage
times, and the accuracy of both modes: mean MPJPE over the runs of each sequence with its standard error (std / sqrt(R)).
Same seeds do not give bit-identical particles in the two modes (a batch draws its noise from
one generator), so the two agree when their means differ by less than about
2 sqrt(se_serial^2 + se_batched^2); the script says whether they do.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.config import load_config, replace_path  # noqa: E402
from torchmocap.evaluation.jobs import expand_sequences, make_jobs, run_batched, run_serial  # noqa: E402
from torchmocap.evaluation.report import aggregate, measure_run  # noqa: E402


def render_default(root: Path, seconds: float, size) -> list[Path]:
    from torchmocap.synth.scene import make_scene

    out = []
    for motion, seed in (("wave", 3), ("turn", 3)):
        path = root / f"procedural_{motion}_clean"
        make_scene(f"procedural:{motion}", "clean", seconds, seed, path, width=size[0], height=size[1])
        out.append(path)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="*", help="sequences or suites (default: render procedural wave and turn)")
    ap.add_argument("--config", default=None)
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--max-batch", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=2.0, help="length of the rendered default scenes")
    ap.add_argument("--size", default="320x240", help="size of the rendered default scenes")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=2, help="timed repeats of each mode, in A B B A order")
    ap.add_argument("--out", default=None, help="folder for both modes' runs and bench_batched_eval.json")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    tmp = tempfile.TemporaryDirectory(prefix="torchmocap-bbe-")
    root = Path(args.out) if args.out else Path(tmp.name)
    if args.inputs:
        seqs = expand_sequences(args.inputs)
    else:
        w, h = (int(v) for v in args.size.lower().split("x"))
        print(f"rendering 2 scenes ({args.seconds:g} s, {w}x{h}) ...", flush=True)
        seqs = render_default(Path(tmp.name) / "scenes", args.seconds, (w, h))
    cfg = replace_path(load_config(args.config), "filter.particles", args.particles)
    cfg = replace_path(cfg, "compute.device", "cpu" if not torch.cuda.is_available() else cfg.compute.device)
    load0 = os.getloadavg()
    modes: dict = {}
    walls: dict = {"serial": [], "batched": []}
    for rep in range(args.repeats):
        # A B B A ...: a load that drifts during the measurement hits both modes alike
        for mode in (("serial", "batched") if rep % 2 == 0 else ("batched", "serial")):
            jobs, _ = make_jobs(seqs, args.runs, root / mode / f"rep{rep}")
            t0 = time.perf_counter()
            if mode == "serial":
                summaries = run_serial(jobs, cfg, args.max_frames)
            else:
                summaries = run_batched(jobs, cfg, args.max_frames, args.max_batch)
            wall = time.perf_counter() - t0
            walls[mode].append(wall)
            records = [measure_run(j, summaries[j]) for j in jobs]
            frames = sum(r["frames"] for r in records)
            print(f"{mode:>8} (repeat {rep}): {len(jobs)} runs, {frames} sequence-frames in {wall:.1f} s = "
                  f"{frames / wall:.1f} sequence-frames/s (batch size {summaries[jobs[0]].get('batch_size', 1)}), "
                  f"load {os.getloadavg()[0]:.2f}", flush=True)
            if mode not in modes:  # same seeds: a repeat reruns the same runs, only the time differs
                modes[mode] = {"sequence_frames": frames, "aggregate": aggregate(records),
                               "per_stage_ms": summaries[jobs[0]]["per_stage_ms"],
                               "batch_size": summaries[jobs[0]].get("batch_size", 1),
                               "mpjpe_per_run": {f"{r['sequence']}/{r['run']}": r["metrics"]["mpjpe_mm"] for r in records}}
    for mode in modes:
        modes[mode]["wall_s"] = walls[mode]
        modes[mode]["throughput_fps"] = modes[mode]["sequence_frames"] / float(np.mean(walls[mode]))
    load1 = os.getloadavg()
    speedup = sum(walls["serial"]) / sum(walls["batched"])
    pairs = [s_ / b_ for s_, b_ in zip(walls["serial"], walls["batched"])]
    print(f"\nspeed-up of batched over serial: {speedup:.2f}x (per repeat: {', '.join(f'{r:.2f}' for r in pairs)}; "
          f"N = {args.particles}, {torch.get_num_threads()} threads, load average {load0[0]:.2f} -> {load1[0]:.2f} "
          f"on {os.cpu_count()} cores)")
    for mode in modes:
        st = modes[mode]["per_stage_ms"]
        per = f"per frame of the batch of {modes[mode]['batch_size']}" if mode == "batched" else "per frame"
        print(f"  {mode:>8} stages ({per}): " + ", ".join(f"{k} {v:.1f} ms" for k, v in st.items()))
    print("\n| sequence | serial MPJPE mm (mean ± se) | batched MPJPE mm (mean ± se) | difference / combined se |")
    print("|---|---:|---:|---:|")
    agree = True
    for name in modes["serial"]["aggregate"]["sequences"]:
        stats = []
        for mode in ("serial", "batched"):
            e = modes[mode]["aggregate"]["sequences"][name]["mpjpe_mm"]
            stats.append((e["mean"], e["std"] / np.sqrt(max(e["n"], 1))))
        (ms, ss), (mb, sb) = stats
        z = abs(mb - ms) / np.hypot(ss, sb) if args.runs > 1 and np.hypot(ss, sb) > 0 else float("nan")
        agree &= not z >= 2.0
        print(f"| {name} | {ms:.1f} ± {ss:.1f} | {mb:.1f} ± {sb:.1f} | {z:.2f} |")
    o = {m: modes[m]["aggregate"]["overall"]["mpjpe_mm"] for m in modes}
    print(f"| **overall** | {o['serial']['mean']:.1f} | {o['batched']['mean']:.1f} | |")
    if args.runs < 2:
        print("\none run per sequence: no standard error, no statistical comparison (use --runs >= 2)")
    else:
        print("\nagree: every sequence's means lie within 2 combined standard errors" if agree else
              "\nDIFFER: some sequence's means lie more than 2 combined standard errors apart (rerun with more --runs)")
    if args.out:
        (root / "bench_batched_eval.json").write_text(json.dumps(
            {"speedup": speedup, "speedup_per_repeat": pairs, "particles": args.particles, "runs": args.runs,
             "threads": torch.get_num_threads(),
             "load_average": [load0, load1], "modes": modes}, indent=1, default=float))
        print(f"wrote {root / 'bench_batched_eval.json'}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
