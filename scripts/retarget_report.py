"""Retarget every BVH in a folder onto the body model and tabulate the IK residual per joint.

    python scripts/retarget_report.py [FOLDER] [--fps 30] [--seconds S] [--kind upper17]

FOLDER defaults to $TORCHMOCAP_MOCAP_DIR or ``shared/data/mocap`` beside the checkout. Each
file: parse, map its skeleton family onto our key points, resample to ``--fps``, place it
2.5 m in front of the left camera, measure the subject, fit all frames at once by batched IK
(torchmocap.synth.ik.fit_body_model). Prints a markdown table of the mean residual (mm)
per key point and file; the arms' target is under 30 mm.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.synth.motion import load_motion  # noqa: E402

SHORT = {"pelvis": "pelv", "neck": "neck", "head": "head", "left_shoulder": "lSho", "left_elbow": "lElb",
         "left_wrist": "lWri", "left_hand": "lHnd", "right_shoulder": "rSho", "right_elbow": "rElb",
         "right_wrist": "rWri", "right_hand": "rHnd", "left_hip": "lHip", "left_knee": "lKne",
         "left_ankle": "lAnk", "right_hip": "rHip", "right_knee": "rKne", "right_ankle": "rAnk"}


def default_folder() -> Path:
    """$TORCHMOCAP_MOCAP_DIR, else the workspace's shared mocap folder beside the checkout
    (``../shared/data/mocap``: a default of this script only; the package never reads it)."""
    env = os.environ.get("TORCHMOCAP_MOCAP_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", type=Path, default=None)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=None, help="clip length (default: whole file)")
    ap.add_argument("--kind", default="upper17", choices=["upper17", "full25"])
    ap.add_argument("--max-iter", type=int, default=40)
    args = ap.parse_args(argv)
    folder = (args.folder or default_folder()).resolve()
    files = sorted(folder.glob("*.bvh"))
    if not files:
        print(f"no .bvh files in {folder}", file=sys.stderr)
        return 1
    rows, joints = [], None
    for f in files:
        t0 = time.perf_counter()
        try:
            m = load_motion(str(f), fps=args.fps, seconds=args.seconds, kind=args.kind, max_iter=args.max_iter)
        except Exception as exc:  # report and go on with the next file
            print(f"{f.name}: FAILED: {exc}", file=sys.stderr)
            continue
        dt = time.perf_counter() - t0
        joints = joints or list(m.fit_residual_mm)
        res = m.info["ik_residual_mm"].double().numpy()  # [T, K]
        arms = [i for i, n in enumerate(joints) if n.startswith(("left_", "right_"))
                and n.split("_")[1] in ("shoulder", "elbow", "wrist", "hand")]
        rows.append((f.name, m.info["family"], m.n_frames, m.info["stature_mm"], m.info["ik_iterations"], dt,
                     [m.fit_residual_mm[n] for n in joints], float(res[:, arms].mean()),
                     float(np.percentile(res[:, arms], 95))))
        print(f"{f.name}: {m.n_frames} frames in {dt:.1f} s", file=sys.stderr)
    if not rows:
        return 1
    head = ["file", "family", "T", "stature", "it", "s"] + [SHORT.get(n, n) for n in joints] + ["arms", "arms p95"]
    print(f"Mean IK residual per key point (mm); {args.kind}, {args.fps:g} fps, folder {folder}")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join(["---"] * len(head)) + "|")
    for name, fam, T, stat, it, dt, per, arms, p95 in rows:
        cells = [name, fam, str(T), f"{stat:.0f}", str(it), f"{dt:.1f}"] + [f"{v:.1f}" for v in per] + \
                [f"{arms:.1f}", f"{p95:.1f}"]
        print("| " + " | ".join(cells) + " |")
    all_per = np.array([r[6] for r in rows])
    mean_cells = ["mean", "", "", "", "", ""] + [f"{v:.1f}" for v in all_per.mean(0)] + \
                 [f"{np.mean([r[7] for r in rows]):.1f}", f"{np.mean([r[8] for r in rows]):.1f}"]
    print("| " + " | ".join(mean_cells) + " |")
    worst = max(r[7] for r in rows)
    print(f"\nworst file mean arm residual: {worst:.1f} mm (target < 30 mm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
