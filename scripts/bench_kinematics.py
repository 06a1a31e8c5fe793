"""Time kinematics + silhouette edge generation for N particles (issue: foundation).

    python scripts/bench_kinematics.py [--particles 1000 10000] [--threads 1 2] [--repeats 30]

Median over repeats after warm-up, for the fused FK and pytorch-kinematics' own FK.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from torchmocap.body import BodyModel
from torchmocap.geometry.camera import StereoRig


def time_ms(fn, repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(samples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--spacing-px", type=float, default=1.0)
    args = ap.parse_args()
    rig = StereoRig.paper_default()
    print(f"{'N':>6} {'thr':>3} {'FK':>6} {'fused FK ms':>12} {'key points ms':>14} {'edges ms':>9} {'FK+edges ms':>12} {'points/cam':>10}")
    for fk in ("fused", "pk"):
        model = BodyModel(fk=fk)
        sampler = model.edge_sampler(rig, spacing_px=args.spacing_px)
        for n in args.particles:
            g = torch.Generator().manual_seed(0)
            q = model.rest_pose + 0.2 * torch.randn(n, model.D, generator=g) * (model.upper - model.lower).clamp(max=3)
            q = model.clamp(q)
            for threads in args.threads:
                torch.set_num_threads(threads)
                with torch.inference_mode():
                    t_fk = time_ms(lambda: model.link_poses(q), args.repeats)
                    poses = model.link_poses(q)
                    t_kp = time_ms(lambda: model.keypoints_from_links(poses), args.repeats)
                    t_edges = time_ms(lambda: sampler(poses), args.repeats)
                    t_all = time_ms(lambda: sampler(model.link_poses(q)), args.repeats)
                print(f"{n:>6} {threads:>3} {fk:>6} {t_fk:>12.2f} {t_kp:>14.2f} {t_edges:>9.2f} {t_all:>12.2f} {sampler.num_points:>10}")


if __name__ == "__main__":
    main()
