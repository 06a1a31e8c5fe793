"""The refinement study (docs/refinement.md): filter alone, + per-frame refinement, + trajectory
refinement, smoothing only, and N = 200 + per-frame refinement against N = 1000 without, on
scenes of CMU clips the tracker was not tuned on.

    python scripts/refine_study.py --mocap-dir DIR --out OUT [--clips cmu_002_01,...] [--levels clean,cluttered]
    python scripts/refine_study.py --suite REPORT_SPLIT --levels clean --out OUT
    python scripts/refine_study.py --suite SUITE --sequences A,B --frame-timing --out OUT
    python scripts/refine_study.py --suite REPORT_SPLIT --levels clean --trajectory-variants --out OUT

``--frame-timing``: per-frame refinement only, its cost and gain. Each sequence is tracked once at
N = 1000 and every frame's estimate refined twice in the same loop, on the exact cost
(``refine.linearise: false``) and on the linearised geometry (the default), each timed alone
(CPU time of the calling thread and wall time, the refinement only: not the tracking, not the
image line the refiner runs again); prints and writes ``OUT/frame_timing.md`` (MPJPE filter /
exact / linearised, the medians of ms / frame).

``--trajectory-variants``: the trajectory refinement only, with other settings and evidence.
Each sequence is tracked once at N = 1000 and its trajectory refined with the defaults, with a
weaker prior and twice the steps (``prior_scale`` 10, 300 steps), on hand and face blobs found
again without the filter's estimate (the blob search without a last estimate, last blobs or
shirt anchor; its skin background as learned over the run), with both, and on the
edge cue alone (no blobs); also the defaults' MPJPE over the frames the filter has within 100 mm
and over the others. Writes ``OUT/trajectory_variants.md`` and ``.json``.

Each clip is rendered (``torchmocap.synth.scene.make_scene``, 320 x 240, ``--seconds``, seed
``--seed``) at the levels in turn (clip i at level i mod len(levels), or every level with
``--all-levels``), tracked once at N = 1000 (each frame's step timed, its estimate refined
in the same loop and timed beside it, the frame's evidence kept for the trajectory
refinement) and once at N = 200 with per-frame refinement. Writes ``OUT/table.md``,
``OUT/results.json`` and ``OUT/angles.png`` (the first clip's joint angles).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml
import torch

from torchmocap.config import TrackConfig, replace_path
from torchmocap.metrics import per_frame_error_mm, summarise
from torchmocap.refine import FrameEvidence, RefineSettings
from torchmocap.refine.offline import refine_estimates
from torchmocap.refine.online import FrameRefiner
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.synth.scene import make_scene, scene_is_current
from torchmocap.tracking import Tracker

CLIPS = "cmu_002_01,cmu_003_01,cmu_005_05,cmu_006_04,cmu_007_03,cmu_005_09,cmu_002_02"
"""Clips not used in tuning (those were 002_05, 005_02, 005_12, 006_02, 007_01 and the procedural motions)."""
METHODS = ("filter N=1000", "+ per-frame", "+ trajectory", "smoothing only", "N=200 + per-frame")


def track(seq, particles: int, refiner: FrameRefiner | None, keep_evidence: bool):
    """One pass: ``(q [F, D], refined q [F, D] or None, evidence list, step ms [F], refine ms [F])``."""
    cfg = replace_path(replace_path(TrackConfig(), "filter.particles", particles), "compute.device", "cpu")
    tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
    n, D = seq.num_frames, tracker.model.D
    q, q_ref = torch.full((n, D), float("nan")), torch.full((n, D), float("nan"))
    step_ms, refine_ms, evidence = np.full(n, np.nan), np.full(n, np.nan), []
    for frame in seq.frames(0, n):
        t0 = time.perf_counter()
        result = tracker.step(frame.left, frame.right, frame.index, frame.time_s)
        step_ms[frame.index] = (time.perf_counter() - t0) * 1e3
        q[frame.index] = result.q
        if keep_evidence:
            ok = result.has_estimate and not frame.missing
            evidence.append((tracker.image_maps(np.stack((frame.left, frame.right))), result.blobs) if ok else None)
        if refiner is not None:
            refined = refiner(tracker, frame.left, frame.right, result)
            q_ref[frame.index] = refined.q
            refine_ms[frame.index] = refined.timings_ms.get("refine", np.nan)
    return tracker, q, (q_ref if refiner is not None else None), evidence, step_ms, refine_ms


def measures(tracker, q: torch.Tensor, truth: np.ndarray) -> dict:
    with torch.no_grad():
        kp = tracker.model.keypoints(torch.nan_to_num(q)).numpy()
    kp[~torch.isfinite(q).all(-1).numpy()] = np.nan
    m = summarise(kp, truth, tracker.model.keypoint_names)
    return {"mpjpe_mm": m["mpjpe_mm"], "pck100": m["pck100"], "jitter_mm": m["jitter_mm"]}


def study_scene(seq_dir: Path, settings: RefineSettings) -> tuple[dict, dict]:
    seq = open_sequence(seq_dir)
    truth = seq.truth_joints_mm
    out, curves = {}, {}
    tracker, q, q_frame, evidence, step_ms, refine_ms = track(seq, 1000, FrameRefiner(settings), True)
    t0 = time.perf_counter()
    q_traj = refine_estimates(tracker, q, evidence, "trajectory", settings, seq.fps)
    traj_ms = (time.perf_counter() - t0) * 1e3 / len(q)
    t0 = time.perf_counter()
    q_smooth = refine_estimates(tracker, q, evidence, "smooth", settings, seq.fps)
    smooth_ms = (time.perf_counter() - t0) * 1e3 / len(q)
    filt = np.nanmedian(step_ms)
    ref = np.nanmedian(refine_ms)
    out["filter N=1000"] = {**measures(tracker, q, truth), "ms": filt}
    out["+ per-frame"] = {**measures(tracker, q_frame, truth), "ms": filt + ref, "refine_ms": ref}
    out["+ trajectory"] = {**measures(tracker, q_traj, truth), "ms": filt + traj_ms, "refine_ms": traj_ms}
    out["smoothing only"] = {**measures(tracker, q_smooth, truth), "ms": filt + smooth_ms, "refine_ms": smooth_ms}
    tracker200, _, q200, _, step200, refine200 = track(seq, 200, FrameRefiner(settings), False)
    ref200 = np.nanmedian(refine200)
    out["N=200 + per-frame"] = {**measures(tracker200, q200, truth), "ms": np.nanmedian(step200) + ref200,
                                "refine_ms": ref200}
    names = tracker.model.dof_names
    curves = {"dofs": names, "truth": seq.truth_poses[1].tolist(), "filter": q.tolist(), "trajectory": q_traj.tolist(),
              "fps": seq.fps}
    seq.close()
    return out, curves


TRAJECTORY_VARIANTS = ("defaults", "prior 10, 300 steps", "blobs without the estimate", "both", "edge cue only")


def trajectory_variants(seq_dir: Path, settings: RefineSettings) -> dict:
    """One tracking pass at N = 1000, its trajectory refined by each of ``TRAJECTORY_VARIANTS``
    (module docstring): MPJPE of the filter and of each; the defaults' split by the filter's
    per-frame error (under 100 mm or not)."""
    import dataclasses

    from torchmocap.blobs import BlobObservation

    seq = open_sequence(seq_dir)
    tracker, q, _, evidence, _, _ = track(seq, 1000, None, True)
    truth = seq.truth_joints_mm
    weak = dataclasses.replace(settings, prior_scale=10.0, trajectory_steps=300)
    unguided = [None if e is None else (e[0], tracker.blob_search.find(e[0], None, None, None, False))
                for e in evidence]
    no_blobs = [None if e is None else (e[0], BlobObservation.missing()) for e in evidence]
    runs = {"defaults": (evidence, settings), "prior 10, 300 steps": (evidence, weak),
            "blobs without the estimate": (unguided, settings), "both": (unguided, weak),
            "edge cue only": (no_blobs, settings)}
    out = {"filter": measures(tracker, q, truth)["mpjpe_mm"]}
    error = {}
    for name in TRAJECTORY_VARIANTS:
        ev, s = runs[name]
        refined = refine_estimates(tracker, q, ev, "trajectory", s, seq.fps)
        out[name] = measures(tracker, refined, truth)["mpjpe_mm"]
        error[name] = frame_error_mm(tracker, refined, truth)
    filt = frame_error_mm(tracker, q, truth)
    near = filt < 100.0  # NaN (no estimate) compares False
    far = np.isfinite(filt) & ~near
    out["frames near / far"] = [int(near.sum()), int(far.sum())]
    out["near: filter / defaults"] = [float(filt[near].mean()) if near.any() else float("nan"),
                                      float(error["defaults"][near].mean()) if near.any() else float("nan")]
    out["far: filter / defaults"] = [float(filt[far].mean()) if far.any() else float("nan"),
                                     float(error["defaults"][far].mean()) if far.any() else float("nan")]
    seq.close()
    return out


def frame_error_mm(tracker, q: torch.Tensor, truth: np.ndarray) -> np.ndarray:
    """``[F]`` each frame's mean key point error (mm), NaN where ``q`` has no estimate."""
    with torch.no_grad():
        kp = tracker.model.keypoints(torch.nan_to_num(q)).numpy()
    kp[~torch.isfinite(q).all(-1).numpy()] = np.nan
    return per_frame_error_mm(kp, truth)


def trajectory_variants_table(results: dict) -> str:
    rows = ["| sequence | filter | " + " | ".join(TRAJECTORY_VARIANTS) + " | near: filter / defaults (frames) | "
            "far: filter / defaults (frames) |", "|---|" + "---:|" * (len(TRAJECTORY_VARIANTS) + 3)]
    for name, r in list(results.items()) + [("mean", None)]:
        if r is None:
            mean = lambda k: float(np.nanmean([x[k] for x in results.values()]))  # noqa: E731
            cells = [mean("filter")] + [mean(v) for v in TRAJECTORY_VARIANTS]
            near, far = (np.array([x[k] for x in results.values()], dtype=float) for k in
                         ("near: filter / defaults", "far: filter / defaults"))
            counts = np.array([x["frames near / far"] for x in results.values()], dtype=float)
            pooled = lambda m, c: m[c > 0].T @ c[c > 0] / c.sum()  # noqa: E731  frame-weighted means
            tail = (f"{pooled(near, counts[:, 0])[0]:.1f} / {pooled(near, counts[:, 0])[1]:.1f} "
                    f"({int(counts[:, 0].sum())}) | {pooled(far, counts[:, 1])[0]:.1f} / "
                    f"{pooled(far, counts[:, 1])[1]:.1f} ({int(counts[:, 1].sum())})")
        else:
            cells = [r["filter"]] + [r[v] for v in TRAJECTORY_VARIANTS]
            n, f = r["frames near / far"]
            tail = (f"{r['near: filter / defaults'][0]:.1f} / {r['near: filter / defaults'][1]:.1f} ({n}) | "
                    f"{r['far: filter / defaults'][0]:.1f} / {r['far: filter / defaults'][1]:.1f} ({f})")
        rows.append(f"| {name} | " + " | ".join(f"{c:.1f}" for c in cells) + f" | {tail} |")
    return "\n".join(rows) + "\n\nMPJPE mm (mean over each sequence's frames with an estimate); near / far: the " \
        "frames the filter has within 100 mm or not (the last row: means over all such frames).\n"


def frame_timing(seq_dir: Path, settings: RefineSettings, particles: int = 1000) -> dict:
    """One tracking pass; each frame's estimate refined by the exact and the linearised per-frame
    refinement, timed side by side (module docstring): MPJPE and median ms / frame of each."""
    import dataclasses

    from torchmocap.refine import FrameCost, refine_poses
    from torchmocap.refine.frame import candidate_poses

    seq = open_sequence(seq_dir)
    cfg = replace_path(replace_path(TrackConfig(), "filter.particles", particles), "compute.device", "cpu")
    tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
    variants = {"exact": dataclasses.replace(settings, linearise=False),
                "linearised": dataclasses.replace(settings, linearise=True)}
    costs = {k: FrameCost(tracker.likelihood, tracker.model, v) for k, v in variants.items()}
    n, D = seq.num_frames, tracker.model.D
    q = {k: torch.full((n, D), float("nan")) for k in ("filter", *costs)}
    cpu_ms = {k: [] for k in costs}
    wall_ms = {k: [] for k in costs}
    for frame in seq.frames(0, n):
        result = tracker.step(frame.left, frame.right, frame.index, frame.time_s)
        q["filter"][frame.index] = result.q
        if frame.missing or not result.has_estimate:
            continue
        maps = tracker.image_maps(np.stack((frame.left, frame.right)))
        evidence = FrameEvidence.single(maps, result.blobs, tracker.device)
        estimate = result.q.to(tracker.device)
        st = tracker.state
        for name, cost in costs.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            q0 = candidate_poses(estimate, st.q, st.log_w, cost.settings.candidates)[None]
            refined, _ = refine_poses(cost, q0, evidence, estimate[None])
            q[name][frame.index] = refined[0].detach().cpu()  # the host read: inside the timing
            cpu_ms[name].append((time.thread_time() - c0) * 1e3)
            wall_ms[name].append((time.perf_counter() - t0) * 1e3)
    truth = seq.truth_joints_mm
    out = {k: measures(tracker, v, truth) for k, v in q.items()}
    for name in costs:
        out[name].update(cpu_ms=float(np.median(cpu_ms[name])), wall_ms=float(np.median(wall_ms[name])),
                         frames=len(cpu_ms[name]))
    seq.close()
    return out


def frame_timing_table(results: dict, threads: int) -> str:
    rows = [f"| sequence | MPJPE mm: filter / exact / linearised | ms / frame exact: CPU (wall) | "
            f"ms / frame linearised: CPU (wall) | CPU ratio |", "|---|---:|---:|---:|---:|"]
    for name, r in results.items():
        ex, li = r["exact"], r["linearised"]
        rows.append(f"| {name} | {r['filter']['mpjpe_mm']:.1f} / {ex['mpjpe_mm']:.1f} / {li['mpjpe_mm']:.1f} | "
                    f"{ex['cpu_ms']:.1f} ({ex['wall_ms']:.1f}) | {li['cpu_ms']:.2f} ({li['wall_ms']:.2f}) | "
                    f"{ex['cpu_ms'] / li['cpu_ms']:.1f} |")
    mean = lambda k, m: float(np.mean([r[k][m] for r in results.values()]))  # noqa: E731
    rows.append(f"| mean | {mean('filter', 'mpjpe_mm'):.1f} / {mean('exact', 'mpjpe_mm'):.1f} / "
                f"{mean('linearised', 'mpjpe_mm'):.1f} | {mean('exact', 'cpu_ms'):.1f} ({mean('exact', 'wall_ms'):.1f}) | "
                f"{mean('linearised', 'cpu_ms'):.2f} ({mean('linearised', 'wall_ms'):.2f}) | "
                f"{mean('exact', 'cpu_ms') / mean('linearised', 'cpu_ms'):.1f} |")
    return "\n".join(rows) + f"\n\nN = 1000, {threads} intra-op threads; medians over each sequence's frames with an estimate.\n"


def table(results: dict) -> str:
    rows = ["| method | MPJPE mm | PCK@100 % | jitter excess mm | ms / frame (refinement alone) |",
            "|---|---:|---:|---:|---:|"]
    for method in METHODS:
        per = [r[method] for r in results.values()]
        mean = {k: float(np.nanmean([p.get(k, np.nan) for p in per])) for k in ("mpjpe_mm", "pck100", "jitter_mm",
                                                                               "ms", "refine_ms")}
        extra = f" ({mean['refine_ms']:.1f})" if np.isfinite(mean["refine_ms"]) else ""
        rows.append(f"| {method} | {mean['mpjpe_mm']:.1f} | {100 * mean['pck100']:.1f} | {mean['jitter_mm']:.1f} | "
                    f"{mean['ms']:.1f}{extra} |")
    rows += ["", "| scene | " + " | ".join(METHODS) + " |", "|---|" + "---:|" * len(METHODS)]
    for scene, r in results.items():
        rows.append(f"| {scene} | " + " | ".join(f"{r[m]['mpjpe_mm']:.1f} / {r[m]['jitter_mm']:.1f}" for m in METHODS)
                    + " |")
    return "\n".join(rows) + "\n"


def plot(curves: dict, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dofs = ["right_shoulder_flex", "right_elbow", "left_shoulder_flex", "left_elbow"]
    t = np.arange(len(curves["truth"])) / curves["fps"]
    fig, axes = plt.subplots(len(dofs), 1, figsize=(8, 8), sharex=True)
    for ax, name in zip(axes, dofs):
        j = curves["dofs"].index(name)
        for key, style in (("truth", "k-"), ("filter", "C1-"), ("trajectory", "C0-")):
            ax.plot(t, np.degrees(np.asarray(curves[key], dtype=float)[:, j]), style, lw=1.2,
                    label={"truth": "truth", "filter": "filter alone", "trajectory": "+ trajectory refinement"}[key])
        ax.set_ylabel(f"{name} (deg)", fontsize=8)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def suite_study(ap, args, option: str, study, table, stem: str) -> int:
    """``study(seq_dir, RefineSettings())`` on each sequence of ``--suite`` chosen by ``--sequences``
    (else ``--levels``), timed; ``table(results)`` printed and written to ``OUT/STEM.md``, the
    results to ``OUT/STEM.json``."""
    if args.suite is None:
        ap.error(f"{option} needs --suite")
    index = yaml.safe_load((args.suite / "suite.yaml").read_text())["sequences"]
    names = args.sequences.split(",") if args.sequences else [e["name"] for e in index if e["level"] in
                                                                args.levels.split(",")]
    results = {}
    for name in names:
        t0 = time.perf_counter()
        results[name] = study(args.suite / name, RefineSettings())
        print(name, f"{time.perf_counter() - t0:.0f} s", flush=True)
    text = table(results)
    (args.out / f"{stem}.md").write_text(text)
    (args.out / f"{stem}.json").write_text(json.dumps(results, indent=1))
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mocap-dir", type=Path, default=None, help="folder of the CMU BVH clips (to render --clips)")
    ap.add_argument("--suite", type=Path, default=None,
                    help="study the sequences of this suite at --levels instead of rendering --clips (e.g. the "
                         "development suite's report split: scripts/make_suite.py --split report)")
    ap.add_argument("--clips", default=CLIPS, help="comma-separated clip names (files CLIP.bvh)")
    ap.add_argument("--levels", default="clean,cluttered")
    ap.add_argument("--all-levels", action="store_true", help="every clip at every level (default: alternate)")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=7, help="scene seed (the tuning used 0-2)")
    ap.add_argument("--scenes", type=Path, default=None, help="where scenes are rendered (default OUT/scenes)")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frame-timing", action="store_true",
                    help="per-frame refinement only: exact against linearised, cost and gain (module docstring)")
    ap.add_argument("--trajectory-variants", action="store_true",
                    help="trajectory refinement only, with other settings and evidence (module docstring)")
    ap.add_argument("--sequences", default=None, help="with --suite: only these comma-separated sequence names")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.frame_timing:
        return suite_study(ap, args, "--frame-timing", frame_timing,
                           lambda r: frame_timing_table(r, args.threads), "frame_timing")
    if args.trajectory_variants:
        return suite_study(ap, args, "--trajectory-variants", trajectory_variants, trajectory_variants_table,
                           "trajectory_variants")
    scenes_dir = args.scenes or args.out / "scenes"
    levels = args.levels.split(",")
    clips = args.clips.split(",")
    if args.suite is not None:
        index = yaml.safe_load((args.suite / "suite.yaml").read_text())["sequences"]
        jobs = [(None, e["name"]) for e in index if e["level"] in levels]
    elif args.mocap_dir is None:
        ap.error("give --mocap-dir (to render --clips) or --suite")
    else:
        jobs = [(c, lv) for c in clips for lv in levels] if args.all_levels else \
            [(c, levels[i % len(levels)]) for i, c in enumerate(clips)]
    settings = RefineSettings()
    results, first = {}, None
    for clip, level in jobs:
        if clip is None:  # a suite's sequence (level holds its name)
            seq_dir = args.suite / level
        else:
            spec = str(args.mocap_dir / f"{clip}.bvh")
            seq_dir = scenes_dir / f"{clip}_{level}"
            if not scene_is_current(seq_dir, spec, level, args.seconds, args.seed):
                make_scene(spec, level, args.seconds, args.seed, seq_dir)
        cached = args.out / "scenes_done" / f"{seq_dir.name}.json"  # a rerun skips the scenes done
        t0 = time.perf_counter()
        if cached.is_file():
            results[seq_dir.name], curves = json.loads(cached.read_text())
        else:
            try:
                results[seq_dir.name], curves = study_scene(seq_dir, settings)
            except SequenceError as exc:  # e.g. the shirt never in view: the scene is left out, and said so
                print(f"{seq_dir.name}: left out ({exc})", flush=True)
                continue
            cached.parent.mkdir(exist_ok=True)
            cached.write_text(json.dumps([results[seq_dir.name], curves]))
        first = first or (seq_dir.name, curves)
        print(seq_dir.name, f"{time.perf_counter() - t0:.0f} s",
              {m: round(r["mpjpe_mm"], 1) for m, r in results[seq_dir.name].items()}, flush=True)
    (args.out / "results.json").write_text(json.dumps({"results": results, "settings": settings.__dict__,
                                                       "threads": args.threads, "seed": args.seed}, indent=1))
    (args.out / "table.md").write_text(table(results))
    plot(first[1], args.out / "angles.png", f"{first[0]}: joint angles")
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
