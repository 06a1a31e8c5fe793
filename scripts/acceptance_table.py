"""Track scenes x seeds in parallel worker processes and print the per-scene MPJPE table.

The tracker issue's acceptance table. Render the scenes first, e.g.

    for m in wave punch reach arm_circles turn; do
      python scripts/make_dataset.py --motion procedural:$m --scene cluttered --seconds 4 --seed 0 --out scenes/$m
    done
    for b in cmu_005_12 cmu_002_05 cmu_005_02 cmu_007_01 cmu_006_02; do
      python scripts/make_dataset.py --motion MOCAP/$b.bvh --scene cluttered --seconds 4 --seed 0 --out scenes/$b
    done                              # MOCAP: a folder of CMU BVH clips
    python scripts/acceptance_table.py --scenes scenes/* --seeds 0 1 2 --config configs/paper_plus.yaml --out runs/paper_plus

Each run uses one torch thread; ``--workers`` runs go side by side.
"""

from __future__ import annotations

import argparse
import collections
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def track_one(job):
    seq, seed, out, config, frames = job
    import torch

    torch.set_num_threads(1)
    from torchmocap.config import load_config, replace_path
    from torchmocap.pipeline import track_sequence

    cfg = replace_path(replace_path(load_config(config), "tracker.seed", seed), "compute.device", "cpu")
    m = track_sequence(seq, out, cfg, quiet=True, max_frames=frames)["metrics"]
    return Path(seq).name, seed, m["mpjpe_mm"], m["frames_to_init"], m["max_error_after_init_mm"], \
        m["lost_frames_after_init"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--config", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = [(s, k, f"{a.out}/{Path(s).name}_s{k}", a.config, a.frames) for s in a.scenes for k in a.seeds]
    by_scene = collections.defaultdict(list)
    with ProcessPoolExecutor(a.workers) as ex:
        for row in ex.map(track_one, jobs):
            by_scene[row[0]].append(row)
            print(*row, flush=True)
    print("| scene | MPJPE mm (mean of seeds) | per seed | frames to initialise (max) | max error after init mm | lost frames |")
    print("|---|---|---|---|---|---|")
    every = []
    for name, rows in by_scene.items():
        m = [r[2] for r in rows]
        every += m
        worst = max(r[4] for r in rows)
        print(f"| {name} | {sum(m) / len(m):.1f} | {', '.join(f'{x:.0f}' for x in m)} | {max(r[3] for r in rows)} | "
              f"{worst:.0f} | {sum(r[5] for r in rows)} |")
    print(f"| overall | {sum(every) / len(every):.1f} | | | | |")


if __name__ == "__main__":
    main()
