"""Is it the likelihood or the search? The cost of the filter's estimate and of the true pose,
term by term, on every frame of a sequence with ground truth.

    python scripts/cost_at_truth.py SEQ [--config C] [--seed S] [--particles N] [--out costs.csv]

Tracks SEQ once (``python -m torchmocap.track``'s tracker, the configuration's cues), keeps each
frame's maps and blobs, and scores the estimate and the true pose (``truth/poses.csv``, in the
tracker's DOFs) by the refinement's ``FrameCost`` likelihood, split into the edge cue (Eq. 2 / 6),
the distance cue (Eq. 9, the hands matched as ``cues.hand_matching`` says) and the priors. On the
frames the estimate is off by more than ``--off-mm`` it prints where the truth is cheaper and
the median of each term: a cheaper truth is a search failure (the cloud did not reach it), a
dearer one a likelihood that prefers the wrong pose, and the term that prefers it says which cue
(docs/experiments.md §13 used it to find the hand labels that held a run the wrong way round).
Writes one CSV row a frame with ``--out``.
"""

from __future__ import annotations

import argparse
import csv

import numpy as np
import torch

from torchmocap.config import load_config, replace_path
from torchmocap.cues.config import parse_likelihood
from torchmocap.refine import FrameCost, FrameEvidence, RefineSettings
from torchmocap.sources import open_sequence
from torchmocap.tracking import Tracker

TERMS = ("edges", "blobs", "prior")


def term_costs(tracker: Tracker, q: torch.Tensor, evidence: FrameEvidence) -> dict:
    """``q [F, B, D]`` on F frames -> ``{"total", "edges", "blobs", "prior"}``, each ``[F, B]``:
    the negative log-likelihood of the tracker's configured cues and each part alone (the edge
    and region terms, and the distance term, from trackers configured with those cues only, their
    priors removed; zeros for a part the configuration does not use)."""
    F, B, D = q.shape
    with torch.no_grad():
        prior = -tracker.likelihood.log_prior(q.reshape(F * B, D)).view(F, B)
        total = -FrameCost(tracker.likelihood, tracker.model, RefineSettings()).log_likelihood(q, evidence)

    def nll(terms: list[str]) -> torch.Tensor:  # the terms alone, without the priors
        if not terms:
            return torch.zeros_like(total)
        cfg = replace_path(tracker.config, "cues.likelihood", "+".join(terms))
        one = Tracker(cfg, tracker.rig, tracker.model.subject, tracker.fps)
        with torch.no_grad():
            return -FrameCost(one.likelihood, one.model, RefineSettings()).log_likelihood(q, evidence) - prior

    terms = sorted(parse_likelihood(tracker.config.cues.likelihood))
    return {"total": total, "edges": nll([t for t in terms if t != "eq9"]),
            "blobs": nll([t for t in terms if t == "eq9"]), "prior": prior}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq")
    ap.add_argument("--config")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int)
    ap.add_argument("--off-mm", type=float, default=100.0)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    seq = open_sequence(args.seq)
    if seq.truth_poses is None:
        raise SystemExit(f"{args.seq}: no truth/poses.csv: the cost at the truth needs the true poses")
    cfg = replace_path(replace_path(load_config(args.config), "tracker.seed", args.seed), "compute.device", "cpu")
    if args.particles:
        cfg = replace_path(cfg, "filter.particles", args.particles)
    tracker = Tracker(cfg, seq.rig, seq.subject, fps=seq.fps)
    truth_q = torch.as_tensor(seq.truth_poses[1], dtype=torch.float32)
    rows, estimates, found = [], [], []
    for frame in seq.frames():
        result = tracker.step(frame.left, frame.right, frame.index, frame.time_s)
        if frame.missing or not result.has_estimate:
            continue
        rows.append(frame.index)
        estimates.append(result.q)
        found.append((tracker.image_maps(np.stack((frame.left, frame.right))), result.blobs))
    if not rows:
        raise SystemExit(f"{args.seq}: the tracker gave no estimate on any frame")
    evidence = FrameEvidence.stack(found)
    q = torch.stack((torch.stack(estimates), truth_q[rows]), 1)  # [F, 2, D]: estimate, truth
    costs = {k: v.numpy() for k, v in term_costs(tracker, q, evidence).items()}
    with torch.no_grad():
        kp = tracker.model.keypoints(q[:, 0]).numpy()
    error = np.linalg.norm(kp - seq.truth_joints_mm[rows], axis=-1).mean(-1)
    off = error > args.off_mm
    print(f"{len(rows)} frames with an estimate, median error {np.median(error):.1f} mm; "
          f"{int(off.sum())} over {args.off_mm:g} mm")
    if off.any():
        cheaper = int((costs["total"][off, 1] < costs["total"][off, 0]).sum())
        print(f"  there the truth is cheaper on {cheaper} of {int(off.sum())} (a search failure), dearer on the rest")
        for k in ("total", *TERMS):
            est, tru = np.median(costs[k][off], 0)
            print(f"  {k:6s} median nats: estimate {est:7.2f}, truth {tru:7.2f}")
    if args.out:
        with open(args.out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "error_mm", *(f"{k}_{who}" for k in ("total", *TERMS) for who in ("estimate", "truth"))])
            for i, f in enumerate(rows):
                w.writerow([f, f"{error[i]:.2f}", *(f"{costs[k][i, j]:.4f}" for k in ("total", *TERMS) for j in (0, 1))])


if __name__ == "__main__":
    main()
