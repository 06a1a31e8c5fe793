#!/usr/bin/env python
"""The paper's Table 1 on our code: per-stage times of one frame, N particles.

    python scripts/benchmark.py                       # N = 1000, 10000; 1 and 2 threads; CPU (+ CUDA)
    python scripts/benchmark.py --seq SEQ --frame 20 --particles 1000 --threads 2 --out bench.json

Stages (each timed on its own, on one real rendered frame: ``procedural:wave``, ``cluttered``,
320 x 240, or a frame of --seq):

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
- total = image line (configured backend) + one filter step, and fps = 1000 / total; the
  paper's 66 ms = 14 + 23 + 29 ms (image line, FK + projection, likelihood) at N = 1000.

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


def load_frame(args):
    """(sequence, frame) from --seq, or a rendered procedural:wave cluttered scene."""
    if args.seq:
        seq = open_sequence(args.seq)
        return seq, seq[min(args.frame, seq.num_frames - 1)], None
    from torchmocap.synth.scene import make_scene

    tmp = tempfile.TemporaryDirectory(prefix="torchmocap-bench-")
    path = Path(tmp.name) / "wave"
    make_scene("procedural:wave", "cluttered", (args.frame + 2) / 30.0, 0, path, width=320, height=240)
    seq = open_sequence(path)
    return seq, seq[args.frame], tmp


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
    blobs = tracker.blob_search.detector(tracker.image_line(_pair_tensor(seq, frame_index, tracker)).skin.cpu())
    return tracker.initialiser(blobs, None, gen)


def _pair_tensor(seq, i, tracker):
    f = seq[i]
    return torch.from_numpy(np.stack((f.left, f.right))).to(tracker.device).permute(0, 3, 1, 2)


def bench_config(args, cfg, seq, frame, device: str, threads: int, n: int) -> dict:
    """Every stage for one (device, threads, N)."""
    import cv2

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    cuda = device == "cuda"
    reps = args.repeats if n < 10000 else max(5, args.repeats // 2)
    cfg = replace_path(replace_path(cfg, "filter.particles", n), "compute.device", device)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    tracker.learn_colors_once(frame.left)  # the intervals the tracker would use on this sequence
    imaging = tracker.image_line.config
    pair_np = np.stack((frame.left, frame.right))  # [2, H, W, 3] uint8 RGB
    line_k, line_cv = ImageLine(imaging, backend="kornia"), ImageLine(imaging, backend="opencv")
    dev = tracker.device
    out: dict = {"device": device, "threads": threads, "particles": n, "fk": cfg.body.fk,
                 "likelihood": cfg.cues.likelihood, "backend": imaging.backend,
                 "compiled": bool(cfg.compute.compile and tracker.likelihood.use_fast_path)}
    with torch.inference_mode():
        out["line_kornia"] = timed(lambda: line_k(torch.from_numpy(pair_np).to(dev).permute(0, 3, 1, 2)),
                                   args.repeats, args.warmup, cuda)
        out["line_opencv"] = timed(lambda: line_cv(pair_np), args.repeats, args.warmup, False)
        maps = tracker.image_line(torch.from_numpy(pair_np).to(dev).permute(0, 3, 1, 2)) \
            if imaging.backend == "kornia" else tracker.image_line(pair_np)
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
    total = out[f"line_{imaging.backend}"]["median_ms"] + out["filter_step"]["median_ms"]
    out.update({
        "cameras": C, "points_per_camera": P, "total_ms": total, "fps": 1e3 / total,
        "total_with_blobs_ms": total + out["blobs"]["median_ms"],
        "us_per_evaluation": (out["fk_proj"]["median_ms"] + out["likelihood"]["median_ms"]) * 1e3 / n,
        "ns_per_point": out["likelihood"]["median_ms"] * 1e6 / (n * C * P),
        "ns_per_point_reads": out["map_reads"]["median_ms"] * 1e6 / (n * C * P),
    })
    return out


def format_table(rows: list[dict]) -> str:
    def cell(r, key):
        return f"{r[key]['median_ms']:.1f} ({r[key]['iqr_ms']:.1f})"

    head = ["device", "thr", "N", "line kornia", "line opencv", "blobs", "FK", "FK + proj", "likelihood",
            "filter step", "filter step (ref. path)", "total", "fps", "us/eval", "ns/pt", "ns/pt reads"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * (len(head) - 3)]
    lines.append("| paper, 3 GHz | 1 | 1000 | 14 | | | | 23 | 29 | | | 66 | 15 | 52 | |")
    lines.append(f"| PARSEC bodytrack | 2 (1) | | | | | | | | | | | | {PARSEC['us_per_eval_2thr']} | "
                 f"~{PARSEC['ns_per_point_2thr']:.0f} ({PARSEC['ns_per_point_1thr']}) | |")
    for r in rows:
        lines.append("| " + " | ".join([
            f"{r['device']}, FK {r['fk']}{' compiled' if r.get('compiled') else ''}", str(r["threads"]), str(r["particles"]), cell(r, "line_kornia"),
            cell(r, "line_opencv"),
            cell(r, "blobs"), cell(r, "fk_only"), cell(r, "fk_proj"), cell(r, "likelihood"), cell(r, "filter_step"),
            cell(r, "filter_step_reference"),
            f"{r['total_ms']:.1f}", f"{r['fps']:.1f}", f"{r['us_per_evaluation']:.2f}", f"{r['ns_per_point']:.1f}",
            f"{r['ns_per_point_reads']:.1f}"]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default=None, help="sequence folder (default: render procedural:wave cluttered)")
    ap.add_argument("--frame", type=int, default=15, help="frame index to time on")
    ap.add_argument("--config", default=None, help="YAML preset (default: configs/paper_plus.yaml, the defaults)")
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--devices", nargs="+", default=None, help="cpu and/or cuda (default: cpu, and cuda when available)")
    ap.add_argument("--fk", choices=("fused", "pk", "both"), default=None, help="FK to run (default: the config's)")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    devices = args.devices or (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])
    if "cuda" in devices and not torch.cuda.is_available():
        print("error: --devices cuda, but torch sees no CUDA device", file=sys.stderr)
        return 2
    cfg = load_config(args.config)
    fks = [cfg.body.fk] if args.fk is None else (["fused", "pk"] if args.fk == "both" else [args.fk])
    seq, frame, tmp = load_frame(args)
    load_before = os.getloadavg()
    print(f"frame {frame.index} of {seq.path.name} ({seq.rig.width}x{seq.rig.height}); load average "
          f"{load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}; {os.cpu_count()} cores; "
          f"torch {torch.__version__}; likelihood {cfg.cues.likelihood}", flush=True)
    rows = []
    for fk in fks:
        cfg_fk = replace_path(cfg, "body.fk", fk)
        for device in devices:
            for n in args.particles:
                for threads in ([1] if device == "cuda" else args.threads):
                    r = bench_config(args, cfg_fk, seq, frame, device, threads, n)
                    rows.append(r)
                    compiled = f", first call (compile) {r['first_call_s']:.1f} s" if r.get("compiled") else ""
                    print(f"  {device} {threads} thr N={n} FK {fk}: total {r['total_ms']:.1f} ms "
                          f"({r['fps']:.1f} fps), {r['us_per_evaluation']:.2f} us/eval{compiled}", flush=True)
    load_after = os.getloadavg()
    print()
    fk_text = {"fused": "fused FK built from the pytorch-kinematics chain (torchmocap.body.kinematics.FusedFK)",
               "pk": "pytorch-kinematics' own forward_kinematics_tensor"}
    print(f"Table 1 on this machine: median ms over repeats (IQR in parentheses); FK: "
          f"{'; '.join(fk_text[f] for f in fks)}; total = image line ({cfg.imaging.backend}) + filter step; "
          f"{rows[0]['cameras']} cameras x {rows[0]['points_per_camera']} edge points")
    print()
    print(format_table(rows))
    print()
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} ({os.cpu_count()} cores)")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "paper_ms": PAPER, "parsec": PARSEC, "rows": rows, "frame": frame.index, "sequence": str(seq.path),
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
