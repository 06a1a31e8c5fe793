#!/usr/bin/env python
"""Reproduce the paper's Section 3.2 one-dimensional cue study (Figs. 2-6).

    python scripts/cue_study_1d.py --out cue-study-out --seeds 100 --seed 0

Writes to --out: fig2_likelihoods.png, fig3_iterations.png, fig4_dx5.png, fig5_dx15.png,
fig6_dx80.png, results.md (the tables, also printed) and config.json (the resolved settings).

Defaults are the paper's values taken literally (N = 15, sigma_g = sigma_r = sqrt(5),
sigma_d = 0.1 px, omega = 3, k = 70) with our assumptions documented in
``torchmocap/evaluation/cue_study.py`` (unit noise 1 px, 5-tap spreading kernel with sigma 1
px, weighted mean estimate). "Reached the goal" = |estimate - goal| < --tol px for --hold consecutive
iterations; iterations needed = the first iteration of that run, 100 = not found within 100.
The starting point is x0 = goal - dx0 (the model lies left of the square), as in the paper's
Fig. 6 description (the model's right edge matches the square's left edge).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchmocap.evaluation.cue_study import (  # noqa: E402
    CUE_NAMES,
    LOG_LIKELIHOODS,
    CueStudyConfig,
    condensation_1d,
    iterations_to_goal,
    main_lobe_width,
    make_observation,
)

CUES = ("g", "r", "d")
COLORS = {"g": "tab:red", "r": "tab:blue", "d": "tab:green"}
CAP = 100  # "100 = not found within 100 iterations"
TABLE_DX = (0, 2, 5, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100)
TRAJ_DX = ((4, 5), (5, 15), (6, 80))  # (figure number, dx0)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="cue-study-out", help="output folder (default: cue-study-out/)")
    p.add_argument("--seeds", type=int, default=100, help="independent filter runs per setting")
    p.add_argument("--seed", type=int, default=0, help="seed of the torch.Generator")
    p.add_argument("--tol", type=float, default=1.0, help="goal tolerance (px)")
    p.add_argument("--hold", type=int, default=3, help="consecutive iterations within --tol")
    p.add_argument("--dx-max", type=int, default=100, help="largest starting distance (px)")
    p.add_argument("--dx-step", type=int, default=1, help="starting-distance step (px) of Fig. 3")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: the batches are small, and extra threads only "
                        "spin when the cores are shared)")
    d = CueStudyConfig()
    p.add_argument("--sigma-g", type=float, default=d.sigma_g, help="sigma_g of Eq. 2 (default sqrt 5)")
    p.add_argument("--sigma-r", type=float, default=d.sigma_r, help="sigma_r of Eq. 3 (default sqrt 5)")
    p.add_argument("--sigma-d", type=float, default=d.sigma_d, help="sigma_d of Eq. 5 in px (default 0.1)")
    p.add_argument("--omega", type=float, default=d.omega, help="noise amplification factor")
    p.add_argument("--noise-unit", type=float, default=d.noise_unit, help="unit noise std (px)")
    p.add_argument("--spread-sigma", type=float, default=d.spread_sigma, help="gradient spreading sigma (px)")
    p.add_argument("--spread-radius", type=int, default=d.spread_radius, help="spreading kernel half-width")
    return p.parse_args(argv)


def generator(seed: int, experiment: int, cue: str) -> torch.Generator:
    """One reproducible stream per (experiment, cue), derived from --seed."""
    return torch.Generator().manual_seed(seed * 1000 + 10 * experiment + CUES.index(cue))


def fig2(obs, cfg, out: Path) -> dict:
    x = torch.arange(cfg.goal - 150, cfg.goal + 150 + 1e-9, 0.05, dtype=torch.float64)
    logp = {c: LOG_LIKELIHOODS[c](obs, x, cfg) for c in CUES}
    p = {c: v.exp() for c, v in logp.items()}
    widths = {c: main_lobe_width(x, p[c], cfg.goal) for c in CUES}
    fig, axes = plt.subplots(3, 1, figsize=(9, 10))
    ax = axes[0]
    for c in CUES:
        ax.plot(x - cfg.goal, p[c], color=COLORS[c], label=f"{CUE_NAMES[c]}, min {float(p[c].min()):.3g}")
    ax.set_title("Likelihood p(z|x) as computed (unnormalised, peak 1 at the goal)")
    ax.set_ylabel("p(z|x)")
    ax.legend(fontsize=8, loc="center right")
    for ax, half, title in ((axes[1], 150, "±150 px"), (axes[2], 12, "zoom ±12 px")):
        m = (x - cfg.goal).abs() <= half
        for c in CUES:
            q = (p[c] - p[c].min()) / (p[c].max() - p[c].min())
            ax.plot((x - cfg.goal)[m], q[m], color=COLORS[c],
                    label=f"{CUE_NAMES[c]}, half-range width {widths[c]:.2f} px")
        ax.set_xlim(-half, half)
        ax.set_title(f"Rescaled (p - min) / (max - min), {title}")
        ax.set_ylabel("rescaled p")
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes[:2]:
        for s in (-1, 1):
            ax.axvline(s * cfg.k, color="gray", lw=0.5, ls=":")
    for ax in axes[:2]:
        ax.set_xlabel("x - goal (px)   (dotted: goal ± k, the edge-aliasing positions)", fontsize=8)
    axes[-1].set_xlabel("x - goal (px)")
    fig.suptitle("Fig. 2: comparison of the likelihood functions")
    fig.tight_layout()
    fig.savefig(out / "fig2_likelihoods.png", dpi=110)
    plt.close(fig)
    ratio = {c: float(p[c].max() / p[c].min()) for c in CUES}
    # strict local maxima on the grid (in log space: p_d underflows far from the goal)
    loc = {}
    for c in CUES:
        v = torch.round(logp[c] * 1e9) / 1e9  # ignore 1e-15 ripple of the prefix-sum form
        is_max = (v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:])
        loc[c] = (x[1:-1][is_max] - cfg.goal).tolist()
    return {"width": widths, "ratio": ratio, "local_max": loc,
            "pg_at_minus_k": float(p["g"][(x - (cfg.goal - cfg.k)).abs().argmin()])}


def fig3(obs, cfg, args, out: Path) -> dict:
    dxs = torch.arange(0, args.dx_max + 1, args.dx_step, dtype=torch.float64)
    s = args.seeds
    x0 = (cfg.goal - dxs).repeat_interleave(s)  # [D*S]
    n_iter = CAP + args.hold - 1
    res = {}
    for c in CUES:
        est = condensation_1d(obs, c, x0, n_iter, cfg, generator(args.seed, 3, c))
        it = iterations_to_goal(est, cfg.goal, args.tol, args.hold, CAP).view(len(dxs), s).double()
        res[c] = it
    fig, axes = plt.subplots(2, 1, figsize=(9, 8), sharex=True)
    for c in CUES:
        it = res[c]
        axes[0].plot(dxs, it.mean(1), color=COLORS[c], label=CUE_NAMES[c])
        sem = it.std(1) / math.sqrt(s)
        axes[0].fill_between(dxs, it.mean(1) - sem, it.mean(1) + sem, color=COLORS[c], alpha=0.25)
        axes[1].plot(dxs, 100 * (it >= CAP).double().mean(1), color=COLORS[c], label=CUE_NAMES[c])
    axes[0].set_ylabel("iterations to reach the goal (mean ± s.e.m.)")
    axes[0].set_ylim(0, 102)
    axes[0].set_title(f"Fig. 3: iterations needed ({s} seeds per Δx0; 100 = not found; "
                      f"reached = |est - goal| < {args.tol:g} px for {args.hold} iterations)", fontsize=9)
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("% runs not found within 100")
    axes[1].set_xlabel("Δx0 = goal - x0 (px)")
    axes[1].set_ylim(-2, 102)
    fig.tight_layout()
    fig.savefig(out / "fig3_iterations.png", dpi=110)
    plt.close(fig)
    return {"dx": dxs, "it": res}


def fig_traj(obs, cfg, args, out: Path, fig_no: int, dx0: float) -> dict:
    s = args.seeds
    x0 = torch.full((s,), cfg.goal - dx0, dtype=torch.float64)
    n_iter = CAP + args.hold - 1
    t = torch.arange(n_iter + 1)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.5), sharey=True)
    stats = {}
    for ax, c in zip(axes, CUES):
        est = condensation_1d(obs, c, x0, n_iter, cfg, generator(args.seed, fig_no, c))  # [T+1, S]
        off = est - cfg.goal
        mean, std = off.mean(1), off.std(1)
        ax.fill_between(t, mean - std, mean + std, color=COLORS[c], alpha=0.2, label="mean ± std")
        ax.plot(t, mean, color=COLORS[c], lw=2, label=f"mean of {s} seeds")
        ax.plot(t, off[:, 0], color="k", lw=0.8, ls="--", label="example run (seed 0)")
        ax.axhline(0, color="k", lw=0.5)
        ax.axhline(-cfg.k, color="gray", lw=0.5, ls=":", label="goal - k (p_g alias)")
        ax.set_title(CUE_NAMES[c])
        ax.set_xlabel("iteration")
        it = iterations_to_goal(est, cfg.goal, args.tol, args.hold, CAP)
        reached = it < CAP
        # "first tends to the wrong direction": before reaching (or within 100 iterations),
        # the estimate gets more than 3 px farther from the goal than it started
        away = torch.zeros(s, dtype=torch.bool)
        for b in range(s):  # small: only for the summary statistic, not the filter
            stop = int(it[b]) if reached[b] else CAP
            away[b] = bool(((est[: stop + 1, b] - cfg.goal).abs() > dx0 + 3).any())
        final = est[CAP]
        stats[c] = {
            "mean_it": float(it.double().mean()),
            "found": float(reached.double().mean()),
            "at_alias": float(((final - (cfg.goal - cfg.k)).abs() < 3).double().mean()),
            "at_goal": float(((final - cfg.goal).abs() < 3).double().mean()),
            "away_first": float(away.double().mean()),
            "away_first_and_found": float((away & reached).double().mean()),
            "mean_off_at": {int(i): float(mean[i]) for i in (0, 2, 5, 10, 20, 50, 100)},
            "final_std": float(std[CAP]),
        }
        ax.set_xlim(0, CAP)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel("estimate - goal (px)")
    fig.suptitle(f"Fig. {fig_no}: convergence for Δx0 = {dx0:g}")
    fig.tight_layout()
    fig.savefig(out / f"fig{fig_no}_dx{int(dx0)}.png", dpi=110)
    plt.close(fig)
    return stats


def tables(cfg, args, f2, f3, traj) -> str:
    lines = ["# 1-D cue study (paper Section 3.2)", ""]
    lines.append(f"Settings: N = {cfg.n_particles}, k = {cfg.k:g}, sigma_g = {cfg.sigma_g:.4g}, "
                 f"sigma_r = {cfg.sigma_r:.4g}, sigma_d = {cfg.sigma_d:g} px, noise std = omega * unit = "
                 f"{cfg.omega:g} * {cfg.noise_unit:g} px, spreading sigma {cfg.spread_sigma:g} px "
                 f"({2 * cfg.spread_radius + 1} taps); {args.seeds} seeds, --seed {args.seed}; reached = "
                 f"|est - goal| < {args.tol:g} px for {args.hold} consecutive iterations; 100 = not found.")
    lines += ["", "## Fig. 2: likelihood shapes", "",
              "| cue | half-range lobe width (px) | max/min over goal ± 150 px |", "|---|---|---|"]
    for c in CUES:
        lines.append(f"| {CUE_NAMES[c]} | {f2['width'][c]:.2f} | {f2['ratio'][c]:.4g} |")
    lines.append("")
    for c in CUES:
        lm = ", ".join(f"{v:+.2f}" for v in f2["local_max"][c])
        lines.append(f"- local maxima of {CUE_NAMES[c]} at x - goal = {lm} px")
    lines.append(f"- p_g(goal - k) = {f2['pg_at_minus_k']:.4f}")
    lines += ["", "## Fig. 3: mean iterations to reach the goal (% not found)", "",
              "| Δx0 (px) | " + " | ".join(CUE_NAMES[c] for c in CUES) + " |", "|---|---|---|---|"]
    dx = f3["dx"]
    for d in TABLE_DX:
        m = (dx == d).nonzero()
        if len(m) == 0:
            continue
        i = int(m[0])
        cells = []
        for c in CUES:
            it = f3["it"][c][i]
            cells.append(f"{float(it.mean()):.1f} ({100 * float((it >= CAP).double().mean()):.0f} %)")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    lines += ["", "## Figs. 4-6: runs from Δx0 = 5, 15, 80", "",
              "| Δx0 | cue | mean it. | found | final within 3 px of goal | final within 3 px of goal - k "
              "| moved > 3 px away first | mean est - goal at it. 0/2/5/10/20/50/100 |",
              "|---|---|---|---|---|---|---|---|"]
    for (fig_no, d), st in zip(TRAJ_DX, traj):
        for c in CUES:
            s = st[c]
            offs = "/".join(f"{v:.1f}" for v in s["mean_off_at"].values())
            lines.append(f"| {d} | {c} | {s['mean_it']:.1f} | {100 * s['found']:.0f} % | "
                         f"{100 * s['at_goal']:.0f} % | {100 * s['at_alias']:.0f} % | "
                         f"{100 * s['away_first']:.0f} % | {offs} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = CueStudyConfig(sigma_g=args.sigma_g, sigma_r=args.sigma_r, sigma_d=args.sigma_d,
                         omega=args.omega, noise_unit=args.noise_unit,
                         spread_sigma=args.spread_sigma, spread_radius=args.spread_radius)
    obs = make_observation(cfg)
    f2 = fig2(obs, cfg, out)
    f3 = fig3(obs, cfg, args, out)
    traj = [fig_traj(obs, cfg, args, out, n, d) for n, d in TRAJ_DX]
    text = tables(cfg, args, f2, f3, traj)
    (out / "results.md").write_text(text)
    (out / "config.json").write_text(json.dumps(
        {"config": dataclasses.asdict(cfg), "args": vars(args)}, indent=2))
    print(text)
    print(f"wrote {out}/ in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
