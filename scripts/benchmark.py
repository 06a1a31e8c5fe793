#!/usr/bin/env python
"""What users run, timed: the real ``Tracker.step``, the command line end to end, and the
paper's Table 1 stage by stage.

    python scripts/benchmark.py                       # N = 1000, 10000; 1 and 2 threads; CPU (+ CUDA)
    python scripts/benchmark.py --seq SEQ --particles 1000 --threads 2 --overlay --out bench.json

Three parts (``--parts``, default all), on one sequence (--seq, else a rendered
``procedural:wave`` ``cluttered`` scene, 320 x 240, ``--seconds`` long):

1. ``step``: the real ``Tracker.step`` on the sequence's frames in order, every stage included
   (image line, blobs, the hand proposal, the filter, the estimate and its confidence): the
   frames are decoded first, the first ``--warmup-frames`` steps (colour learning, the start-up
   search, compilation) are not counted, then each step of a frame in state ``tracking`` is
   timed; median and IQR of the step, the medians of the stages the step reports
   (``timings_ms``) and the rest of the step ("other").
2. ``cli``: ``python -m torchmocap.track SEQ --out TMP --threads T --particles N --quiet``
   (``--overlay``: also with ``--overlay``) as a subprocess: frames from disk to files on disk.
   Printed: the process's wall time (start-up, imports and the tracker's construction
   included), frames / that time, and ``summary.json``'s ``fps`` (the tracking loop end to end:
   reading, tracking, writing, overlay) and ``tracking_fps``.
3. ``stages``: the paper's Table 1, each stage timed on its own on frame ``--frame`` of the
   sequence:

- image processing line for the stereo pair, kornia and OpenCV backends (both printed);
- skin blobs (components, stereo matching, triangulation, labelling; the paper counts them in
  its image line, we print them apart);
- N x forward kinematics and projection: link poses, blob points, silhouette edge points of
  both cameras (and the FK alone, the link poses);
- N likelihood evaluations on those edges: map sampling and cue maths (the configured cues,
  Eq. 10 by default) plus the upright prior;
- one filter step: resample, propagate, the hand-blob proposal (when configured), FK, projection,
  likelihood, estimate (with
  ``compute.compile``, as fast.yaml sets, the FK and edge points compiled: the first call's
  time, compile included, is printed); and the same step
  through the reference path (``cue_inputs`` + ``Likelihood``: ``[N, L, 4, 4]`` poses,
  ``[N, C, P, 2]`` pixels, boolean masks) that the fast path is tested against;
- "subset" = image line (the backend the tracker runs) + one filter step, and its fps = 1000 /
  subset: what the paper's 66 ms = 14 + 23 + 29 ms (image line, FK + projection, likelihood) at
  N = 1000 counts. It leaves out the blobs, the estimate and confidence, the I/O: parts 1 and 2
  are the figures of what users run.

With the tracker's fast path (the paper preset: Eq. 6 + Eq. 9, fused FK) the FK, FK + proj
and likelihood stages are its own, run in its chunks (``LikelihoodFactory.fast_chunk``): FK
particle last, edge points as ``grid_sample``'s grid (``body.EdgeGrid``), map and validity
reads (``cues.edge_grid``).

Per particle evaluation (us) = (FK + projection + likelihood) / N; per sampled edge point
(ns) = likelihood / (N x cameras x points per camera), and the same for the map reads
(``grid_sample``) alone. Reference: PARSEC bodytrack (Deutscher's annealed filter, 4 cameras):
about 4.75 us per evaluation with 2 cameras on 2 threads, ~3 ns per sampled point on 2 threads
and 5.5 ns on one.

Method: fixed seeds; every stage warmed up (``--warmup`` calls), then timed ``--repeats`` times
(half as many at N >= 10000, at least 5) with ``torch.cuda.synchronize()`` inside the timed
region on CUDA; median and interquartile range reported. OpenCV runs with as many threads as
torch. The machine's load average is printed before and after: on a shared machine the spread
(IQR) says how much to trust a median.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.config import load_config, replace_path  # noqa: E402
from torchmocap.cues import sample_map  # noqa: E402
from torchmocap.imaging import ImageLine  # noqa: E402
from torchmocap.sources import open_sequence  # noqa: E402
from torchmocap.tracking.tracker import Tracker  # noqa: E402
from torchmocap.tracking.likelihood import split_particles  # noqa: E402

PAPER = {"line_kornia": 14.0, "fk_proj": 23.0, "likelihood": 29.0, "total": 66.0}
"""Table 1 of the paper: N = 1000, 3 GHz CPU (one thread), ms."""
PARSEC = {"us_per_eval_2thr": 4.75, "ns_per_point_2thr": 3.0, "ns_per_point_1thr": 5.5}


def timed(fn, repeats: int, warmup: int, cuda: bool) -> dict:
    """Median and interquartile range (ms) of ``fn()`` after ``warmup`` calls."""
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    for _ in range(warmup):
        fn()
    sync()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        samples.append((time.perf_counter() - t0) * 1e3)
    q25, q50, q75 = np.percentile(samples, [25, 50, 75])
    return {"median_ms": float(q50), "iqr_ms": float(q75 - q25), "repeats": repeats}


def load_sequence(args):
    """(sequence folder, opened sequence, temporary folder or None): --seq, or a rendered
    ``procedural:wave`` ``cluttered`` scene of ``--seconds`` at 320 x 240."""
    if args.seq:
        return Path(args.seq), open_sequence(args.seq), None
    from torchmocap.synth.scene import make_scene

    tmp = tempfile.TemporaryDirectory(prefix="torchmocap-bench-")
    path = Path(tmp.name) / "wave"
    seconds = max(args.seconds, (args.frame + 2) / 30.0)
    print(f"rendering procedural:wave, cluttered, {seconds:g} s, 320 x 240 into {path} ...", flush=True)
    make_scene("procedural:wave", "cluttered", seconds, 0, path, width=320, height=240, progress=None)
    return path, open_sequence(path), tmp


def _sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def bench_step(args, cfg, seq, device: str, threads: int, n: int) -> dict:
    """The real ``Tracker.step`` over the sequence's frames (see the module docstring, part 1)."""
    import cv2

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    cfg = replace_path(replace_path(cfg, "filter.particles", n), "compute.device", device)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    count = seq.num_frames if args.step_frames is None else min(args.step_frames, seq.num_frames)
    frames = [seq[i] for i in range(count)]  # decoded before: the step alone is timed
    step_ms, other_ms, stages, states = [], [], {}, {}
    with torch.inference_mode():
        for k, f in enumerate(frames):
            _sync(device)
            t0 = time.perf_counter()
            r = tracker.step(f.left, f.right, f.index, f.time_s)
            _sync(device)
            dt = (time.perf_counter() - t0) * 1e3
            states[r.state] = states.get(r.state, 0) + 1
            if k >= args.warmup_frames and r.state == "tracking":
                step_ms.append(dt)
                other_ms.append(dt - sum(r.timings_ms.values()))  # outside the stages the step times
                for key, v in r.timings_ms.items():
                    stages.setdefault(key, []).append(v)
    if not step_ms:
        raise SystemExit(f"error: no frame after the first {args.warmup_frames} of {count} was tracked "
                         f"(states {states}): give a longer --seq or fewer --warmup-frames")
    q25, q50, q75 = np.percentile(step_ms, [25, 50, 75])
    stage_ms = {key: float(np.median(v)) for key, v in stages.items()}
    return {"device": device, "threads": threads, "particles": n, "frames_timed": len(step_ms), "states": states,
            "backend": tracker.image_line.backend, "step_ms": float(q50), "step_iqr_ms": float(q75 - q25),
            "step_mean_ms": float(np.mean(step_ms)), "fps": 1e3 / float(q50), "stage_ms": stage_ms,
            "other_ms": float(np.median(other_ms))}


def bench_cli(args, seq_dir: Path, device: str, threads: int, n: int, overlay: bool) -> dict:
    """``python -m torchmocap.track`` end to end in a subprocess (module docstring, part 2)."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="torchmocap-bench-cli-") as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "torchmocap.track", str(seq_dir), "--out", str(out), "--threads", str(threads),
               "--particles", str(n), "--device", device, "--quiet"]
        cmd += ["--config", args.config] if args.config else []
        cmd += ["--overlay"] if overlay else []
        cmd += ["--max-frames", str(args.cli_frames)] if args.cli_frames else []
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"error: {' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
    return {"device": device, "threads": threads, "particles": n, "overlay": overlay, "command": cmd[1:],
            "wall_s": wall, "frames": summary["frames"], "fps_process": summary["frames"] / wall,
            "fps": summary["fps"], "tracking_fps": summary["tracking_fps"], "stage_ms": summary["per_stage_ms"]}


def particles_near_truth(tracker: Tracker, seq, frame_index: int, n: int, gen: torch.Generator) -> torch.Tensor:
    """``[N, D]`` a tracking-like cloud: the true pose plus the tracker's noise (or, without truth
    poses, the tracker's initial particles)."""
    m = tracker.model
    poses = seq.truth_poses
    if poses is not None and list(poses[0]) == m.dof_names and np.isfinite(poses[1][frame_index]).all():
        q0 = torch.tensor(poses[1][frame_index], dtype=torch.float32)
        sigma = tracker.filter.sigma.cpu()
        q = q0 + sigma * torch.randn(n, m.D, generator=gen)
        return m.clamp(q.to(tracker.device))
    f = seq[frame_index]
    blobs = tracker.blob_search.detector(tracker.image_maps(np.stack((f.left, f.right))).skin.cpu())
    return tracker.initialiser(blobs, None, gen)


def bench_config(args, cfg, seq, frame, device: str, threads: int, n: int) -> dict:
    """Every stage for one (device, threads, N)."""
    import cv2

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    cuda = device == "cuda"
    reps = args.repeats if n < 10000 else max(5, args.repeats // 2)
    cfg = replace_path(replace_path(cfg, "filter.particles", n), "compute.device", device)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    tracker.learn_colors_once(frame.left, frame.right)  # the intervals the tracker would use on this sequence
    imaging = tracker.image_line.config
    backend = tracker.image_line.backend  # imaging.backend as the tracker resolved it on this device
    pair_np = np.stack((frame.left, frame.right))  # [2, H, W, 3] uint8 RGB
    line_k, line_cv = ImageLine(imaging, backend="kornia"), ImageLine(imaging, backend="opencv")
    dev = tracker.device
    out: dict = {"device": device, "threads": threads, "particles": n, "fk": cfg.body.fk,
                 "likelihood": cfg.cues.likelihood, "backend": backend,
                 "compiled": bool(cfg.compute.compile and tracker.likelihood.use_fast_path)}
    with torch.inference_mode():
        out["line_kornia"] = timed(lambda: line_k(torch.from_numpy(pair_np).to(dev).permute(0, 3, 1, 2)),
                                   args.repeats, args.warmup, cuda)
        out["line_opencv"] = timed(lambda: line_cv(pair_np), args.repeats, args.warmup, False)
        maps = tracker.image_maps(pair_np)
        maps = type(maps)(*(m.to(dev) for m in (maps.gradient, maps.shirt, maps.skin)))
        skin = maps.skin.cpu()
        out["blobs"] = timed(lambda: tracker.blob_search.detector(skin), args.repeats, args.warmup, False)
        blobs = tracker.blob_search.detector(skin)
        gen = torch.Generator().manual_seed(0)
        q = particles_near_truth(tracker, seq, frame.index, n, gen)
        model = tracker.model
        positions, present = blobs.positions_mm.to(dev), blobs.present.to(dev)

        if tracker.likelihood.use_fast_path:  # the tracker's own stages (LikelihoodFactory.fast_stages), in its chunks
            q_chunks = split_particles(q, tracker.likelihood.fast_chunk())
            project, read, score = tracker.likelihood.fast_stages(maps.gradient, positions, present)

            first = time.perf_counter()  # with compute.compile: the first call compiles
            project(q_chunks[0])
            out["first_call_s"] = time.perf_counter() - first

            def fk_only():
                return [tracker.likelihood.frames_fn(qc) for qc in q_chunks]

            def fk_proj():  # FK, face and hand points, edge points as grid_sample's grids
                return [project(qc) for qc in q_chunks]

            projected = fk_proj()

            def likelihood():  # map reads, Eq. 6 (or 2), Eq. 9, upright prior
                return [score(qc, read(pts), points) for qc, (pts, points) in zip(q_chunks, projected)]

            def map_reads():
                return [read(pts) for pts, _ in projected]
        else:
            def fk_only():
                return model.link_poses(q)

            def fk_proj():  # FK, face and hand points, silhouette edge points (reference path)
                return tracker.likelihood.cue_inputs(q, tracker.sampler, maps, positions, present)

            inputs = fk_proj()

            def likelihood():
                return tracker.likelihood.likelihood(inputs) + tracker.likelihood.log_prior(q)

            def map_reads():
                return sample_map(maps.gradient, inputs.edge_uv)

        out["fk_only"] = timed(fk_only, reps, args.warmup, cuda)
        out["fk_proj"] = timed(fk_proj, reps, args.warmup, cuda)
        out["likelihood"] = timed(likelihood, reps, args.warmup, cuda)
        out["map_reads"] = timed(map_reads, reps, args.warmup, cuda)
        fn = tracker.likelihood.make(maps, blobs)
        log_w = fn(q)
        step_gen = torch.Generator(device=dev).manual_seed(0)
        # the tracker's hand-blob proposal (tracker.hand_proposal_fraction), as in Tracker.step
        propose = None if tracker.hand_proposal is None else tracker.hand_proposal.for_blobs(blobs, step_gen)
        out["filter_step"] = timed(lambda: tracker.filter.step(q, log_w, fn, step_gen, propose=propose), reps,
                                   args.warmup, cuda)
        fast = tracker.likelihood.use_fast_path
        tracker.likelihood.use_fast_path = False  # the reference path (cue_inputs + Likelihood), same frame
        fn_ref = tracker.likelihood.make(maps, blobs)
        tracker.likelihood.use_fast_path = fast
        out["filter_step_reference"] = timed(lambda: tracker.filter.step(q, log_w, fn_ref, step_gen, propose=propose),
                                             reps, args.warmup, cuda)
    C, P = len(seq.rig.cameras), tracker.sampler.num_points
    total = out[f"line_{backend}"]["median_ms"] + out["filter_step"]["median_ms"]
    out.update({
        "cameras": C, "points_per_camera": P, "total_ms": total, "fps": 1e3 / total,
        "total_with_blobs_ms": total + out["blobs"]["median_ms"],
        "us_per_evaluation": (out["fk_proj"]["median_ms"] + out["likelihood"]["median_ms"]) * 1e3 / n,
        "ns_per_point": out["likelihood"]["median_ms"] * 1e6 / (n * C * P),
        "ns_per_point_reads": out["map_reads"]["median_ms"] * 1e6 / (n * C * P),
    })
    return out


def format_table(rows: list[dict]) -> str:
    """Part 3: the stage-by-stage table beside the paper's Table 1 (the "subset" column: image
    line + one filter step, what the paper's total counts)."""
    def cell(r, key):
        return f"{r[key]['median_ms']:.1f} ({r[key]['iqr_ms']:.1f})"

    head = ["device", "thr", "N", "line kornia", "line opencv", "blobs", "FK", "FK + proj", "likelihood",
            "filter step", "filter step (ref. path)", "subset: line + filter step", "subset fps", "us/eval",
            "ns/pt", "ns/pt reads"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * (len(head) - 3)]
    lines.append("| paper, 3 GHz | 1 | 1000 | 14 | | | | 23 | 29 | | | 66 | 15 | 52 | |")
    lines.append(f"| PARSEC bodytrack | 2 (1) | | | | | | | | | | | | {PARSEC['us_per_eval_2thr']} | "
                 f"~{PARSEC['ns_per_point_2thr']:.0f} ({PARSEC['ns_per_point_1thr']}) | |")
    for r in rows:
        lines.append("| " + " | ".join([
            f"{r['device']}, FK {r['fk']}{' compiled' if r.get('compiled') else ''}", str(r["threads"]),
            str(r["particles"]), cell(r, "line_kornia"), cell(r, "line_opencv"), cell(r, "blobs"), cell(r, "fk_only"),
            cell(r, "fk_proj"), cell(r, "likelihood"), cell(r, "filter_step"), cell(r, "filter_step_reference"),
            f"{r['total_ms']:.1f}", f"{r['fps']:.1f}", f"{r['us_per_evaluation']:.2f}", f"{r['ns_per_point']:.1f}",
            f"{r['ns_per_point_reads']:.1f}"]) + " |")
    return "\n".join(lines)


def format_step_table(rows: list[dict]) -> str:
    """Part 1: the real ``Tracker.step`` with its stages (medians, ms)."""
    keys = [k for k in ("imaging", "blobs", "filter", "estimate") if any(k in r["stage_ms"] for r in rows)]
    head = ["device", "thr", "N", "line", *keys, "other", "step (IQR)", "fps (1000 / step)", "frames timed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 4 + "---:|" * (len(head) - 4)]
    lines.append("| paper, 3 GHz | 1 | 1000 | IVT | 14 | | 23 + 29 | | | 66 | 15 | |")
    for r in rows:
        lines.append("| " + " | ".join([
            r["device"], str(r["threads"]), str(r["particles"]), r["backend"],
            *(f"{r['stage_ms'].get(k, float('nan')):.1f}" for k in keys), f"{r['other_ms']:.1f}",
            f"{r['step_ms']:.1f} ({r['step_iqr_ms']:.1f})", f"{r['fps']:.1f}", str(r["frames_timed"])]) + " |")
    return "\n".join(lines)


def format_cli_table(rows: list[dict]) -> str:
    """Part 2: the command line end to end."""
    head = ["device", "thr", "N", "overlay", "frames", "process wall (s)", "frames / process wall",
            "summary fps (end to end)", "tracking fps (stages)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 4 + "---:|" * (len(head) - 4)]
    for r in rows:
        lines.append("| " + " | ".join([
            r["device"], str(r["threads"]), str(r["particles"]), "yes" if r["overlay"] else "no", str(r["frames"]),
            f"{r['wall_s']:.1f}", f"{r['fps_process']:.1f}", f"{r['fps']:.1f}", f"{r['tracking_fps']:.1f}"]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default=None, help="sequence folder (default: render procedural:wave cluttered)")
    ap.add_argument("--seconds", type=float, default=4.0, help="length of the rendered scene without --seq")
    ap.add_argument("--parts", nargs="+", choices=("step", "cli", "stages"), default=["step", "cli", "stages"])
    ap.add_argument("--frame", type=int, default=15, help="stages: the frame index to time on")
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper_plus.yaml, the defaults)")
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--overlay", action="store_true", help="cli: also run each with --overlay")
    ap.add_argument("--devices", nargs="+", default=None,
                    help="cpu and/or cuda (default: cpu, and cuda when available)")
    ap.add_argument("--fk", choices=("fused", "pk", "both"), default=None,
                    help="stages: FK to run (default: the config's)")
    ap.add_argument("--step-frames", type=int, default=None, help="step: frames to step through (default: all)")
    ap.add_argument("--warmup-frames", type=int, default=25,
                    help="step: steps not timed at the start (colour learning, the start-up search, compilation)")
    ap.add_argument("--cli-frames", type=int, default=None, help="cli: --max-frames of the command (default: all)")
    ap.add_argument("--repeats", type=int, default=30, help="stages: timed calls of each stage")
    ap.add_argument("--warmup", type=int, default=5, help="stages: calls before the timed ones")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    devices = args.devices or (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])
    if "cuda" in devices and not torch.cuda.is_available():
        print("error: --devices cuda, but torch sees no CUDA device", file=sys.stderr)
        return 2
    cfg = load_config(args.config)
    fks = [cfg.body.fk] if args.fk is None else (["fused", "pk"] if args.fk == "both" else [args.fk])
    seq_dir, seq, tmp = load_sequence(args)
    load_before = os.getloadavg()
    print(f"{seq_dir.name}: {seq.num_frames} frames, {seq.rig.width}x{seq.rig.height}; load average "
          f"{load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}; {os.cpu_count()} cores; "
          f"torch {torch.__version__}; likelihood {cfg.cues.likelihood}", flush=True)
    runs = [(d, n, t) for d in devices for n in args.particles for t in ([1] if d == "cuda" else args.threads)]
    step_rows, cli_rows, rows = [], [], []
    if "step" in args.parts:
        for device, n, threads in runs:
            r = bench_step(args, cfg, seq, device, threads, n)
            step_rows.append(r)
            print(f"  Tracker.step {device} {threads} thr N={n}: {r['step_ms']:.1f} ms ({r['fps']:.1f} fps)",
                  flush=True)
    if "cli" in args.parts:
        for device, n, threads in runs:
            for overlay in ((False, True) if args.overlay else (False,)):
                r = bench_cli(args, seq_dir, device, threads, n, overlay)
                cli_rows.append(r)
                print(f"  track {device} {threads} thr N={n}{' --overlay' if overlay else ''}: {r['fps']:.1f} fps end "
                      f"to end ({r['wall_s']:.1f} s process)", flush=True)
    if "stages" in args.parts:
        frame = seq[min(args.frame, seq.num_frames - 1)]
        for fk in fks:
            cfg_fk = replace_path(cfg, "body.fk", fk)
            for device, n, threads in runs:
                r = bench_config(args, cfg_fk, seq, frame, device, threads, n)
                rows.append(r)
                compiled = f", first call (compile) {r['first_call_s']:.1f} s" if r.get("compiled") else ""
                print(f"  stages {device} {threads} thr N={n} FK {fk}: subset {r['total_ms']:.1f} ms "
                      f"({r['fps']:.1f} fps), {r['us_per_evaluation']:.2f} us/eval{compiled}", flush=True)
    load_after = os.getloadavg()
    if step_rows:
        print(f"\n1. Tracker.step, every stage (median ms of {step_rows[0]['frames_timed']} tracked frames after "
              f"{args.warmup_frames}; other: the step's time outside its timed stages):\n")
        print(format_step_table(step_rows))
    if cli_rows:
        print(f"\n2. python -m torchmocap.track {seq_dir.name} end to end (frames from disk to files on disk):\n")
        print(format_cli_table(cli_rows))
    if rows:
        fk_text = {"fused": "fused FK built from the pytorch-kinematics chain (torchmocap.body.kinematics.FusedFK)",
                   "pk": "pytorch-kinematics' own forward_kinematics_tensor"}
        print(f"\n3. Table 1 stage by stage, frame {min(args.frame, seq.num_frames - 1)}: median ms over repeats (IQR "
              f"in parentheses); FK: {'; '.join(fk_text[f] for f in fks)}; subset = image line ({rows[0]['backend']}) "
              f"+ one filter step (no blobs, estimate or I/O: not what users run, see 1 and 2); "
              f"{rows[0]['cameras']} cameras x {rows[0]['points_per_camera']} edge points\n")
        print(format_table(rows))
    print(f"\nload average before {load_before[0]:.2f}, after {load_after[0]:.2f} ({os.cpu_count()} cores)")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "paper_ms": PAPER, "parsec": PARSEC, "step": step_rows, "cli": cli_rows, "stages": rows,
            "frame": args.frame, "sequence": str(seq_dir),
            "image_size": [seq.rig.width, seq.rig.height], "load_average": [load_before, load_after],
            "machine": {"cores": os.cpu_count(), "processor": platform.processor(), "python": platform.python_version(),
                        "torch": torch.__version__, "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None},
        }, indent=1))
        print(f"wrote {args.out}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
