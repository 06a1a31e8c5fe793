"""One-dimensional cue study of the paper's Section 3.2 (Figs. 2-6).

A square of edge length ``k`` is tracked along a straight line; only its intersection with the
x axis matters, so the observation is one image row.

Conventions (written once, used everywhere below):

- Pixels: pixel ``i`` of the row has its centre at the coordinate ``x = i`` (pixel centres at
  integers, docs/conventions.md §3). The row is ``width`` pixels long. Values between pixel
  centres are read by linear interpolation, so every likelihood is a continuous function of the
  real-valued configuration ``x``.
- Observation: the square's midpoint is ``goal``; the foreground row is 1 at the pixels with
  ``|i - goal| <= k / 2`` (``k + 1`` pixels for an integer ``goal`` and an even ``k``) and 0
  elsewhere. The gradient of the binary foreground marks its two boundary pixels
  ``goal - k/2`` and ``goal + k/2`` (the foreground pixels with a background neighbour); the
  spikes are spread with a discrete Gaussian (``spread_sigma`` px, ``2 * spread_radius + 1``
  taps, the paper's 5x5 kernel in 1-D) and the spread map is remapped to [0, 1] by dividing by
  its maximum. ``c``, the observed midpoint used by ``p_d``, is the centroid of the foreground
  pixels (equal to ``goal`` here).
- Model for a configuration ``x``: its two edge points are ``x - k/2`` and ``x + k/2``
  (``M_g = 2``); its interior pixels are the ``M_r = k + 1`` points ``x - k/2 + j``,
  ``j = 0..k`` (1 px spacing, the same count as the observed foreground).
- Likelihoods are returned as log-likelihoods; weights are normalised with logsumexp. This is
  the same normalised weight as ``exp(.) / sum exp(.)`` but does not underflow: ``p_d`` with
  ``sigma_d = 0.1`` px is below the smallest float64 for ``|x - c| > 3.9`` px.
- Condensation, one iteration: pick N base samples with replacement by weight (the paper's
  resampling, ``PickBaseSample`` of the authors' IVT framework), add Gaussian noise of standard
  deviation ``omega * noise_unit`` px (``noise_unit = 1`` px: the paper gives only the
  amplification factor ``omega = 3``, so the unit noise is our assumption), then weigh. A
  proposal whose model would leave the image (``x`` outside ``[k/2, width - 1 - k/2]``) keeps
  its base position, as the authors' IVT framework does. The estimate is the weighted mean.
  All particles start at ``x0`` with equal weights.

Shapes: configurations ``x[*]`` (any leading shape; the filter uses ``[B, N]`` with B the
flattened batch of seeds and starting points), log-likelihoods ``[*]`` alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import torch

__all__ = [
    "CueStudyConfig",
    "Observation",
    "make_observation",
    "region_prefix_sums",
    "sample_row",
    "log_likelihood_g",
    "log_likelihood_r",
    "log_likelihood_d",
    "LOG_LIKELIHOODS",
    "CUE_NAMES",
    "condensation_1d",
    "iterations_to_goal",
    "main_lobe_width",
]


@dataclass(frozen=True)
class CueStudyConfig:
    """Settings of the 1-D simulation; defaults are the paper's Section 3.2 values."""

    k: float = 70.0
    """Edge length of the square (px)."""
    width: int = 600
    """Length of the observed image row (px)."""
    goal: float = 300.0
    """True midpoint of the square (px)."""
    n_particles: int = 15
    """N, particles per filter."""
    sigma_g: float = math.sqrt(5.0)
    """sigma_g of Eq. 2."""
    sigma_r: float = math.sqrt(5.0)
    """sigma_r of Eq. 3."""
    sigma_d: float = 0.1
    """sigma_d of Eq. 5 (px)."""
    omega: float = 3.0
    """Amplification factor of the propagation noise."""
    noise_unit: float = 1.0
    """Unit noise (px): propagation noise std = omega * noise_unit. Our assumption."""
    spread_sigma: float = 1.0
    """Standard deviation (px) of the Gaussian that spreads the gradient spikes."""
    spread_radius: int = 2
    """Half-width of the spreading kernel in taps (2 -> 5 taps)."""


@dataclass(frozen=True)
class Observation:
    """One observed image row and the maps derived from it (all float64)."""

    foreground: torch.Tensor = field(repr=False)
    """[W] binary foreground row (1 inside the square)."""
    gradient: torch.Tensor = field(repr=False)
    """[W] spread gradient map remapped to [0, 1]."""
    c: float
    """Observed midpoint (px): centroid of the foreground pixels."""
    _bg_prefix: tuple = field(repr=False)
    """Prefix sums used by the O(1)-per-particle form of Eq. 3 (see ``log_likelihood_r``)."""


def make_observation(cfg: CueStudyConfig) -> Observation:
    """Render the observed row, its spread gradient map and the observed midpoint."""
    i = torch.arange(cfg.width, dtype=torch.float64)
    fg = ((i - cfg.goal).abs() <= cfg.k / 2).to(torch.float64)
    # gradient of the binary foreground: foreground pixels with a background neighbour
    left = torch.cat([fg.new_zeros(1), fg[:-1]])
    right = torch.cat([fg[1:], fg.new_zeros(1)])
    spikes = fg * ((left < fg) | (right < fg)).to(torch.float64)
    t = torch.arange(-cfg.spread_radius, cfg.spread_radius + 1, dtype=torch.float64)
    kernel = torch.exp(-0.5 * (t / cfg.spread_sigma) ** 2)
    kernel = kernel / kernel.sum()
    spread = torch.nn.functional.conv1d(
        spikes.view(1, 1, -1), kernel.view(1, 1, -1), padding=cfg.spread_radius
    ).view(-1)
    gradient = spread / spread.max()
    c = float((fg * i).sum() / fg.sum())
    return Observation(fg, gradient, c, region_prefix_sums(fg))


def region_prefix_sums(foreground: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Prefix sums of ``b^2`` and ``b_i b_{i+1}`` for ``b = 1 - foreground[W]``.

    One padding pixel with ``b = 1`` (background) is appended past the row's end. Returns
    ``([W + 2], [W + 1])`` with ``P[n] = sum_{i < n}``.
    """
    b = torch.cat([1.0 - foreground, foreground.new_ones(1)])
    zero = b.new_zeros(1)
    p_bb = torch.cat([zero, torch.cumsum(b * b, 0)])
    p_cross = torch.cat([zero, torch.cumsum(b[:-1] * b[1:], 0)])
    return p_bb, p_cross


def sample_row(row: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """Linear interpolation of ``row[W]`` at real positions ``pos[*]`` (0 outside the row)."""
    w_len = row.shape[0]
    i0 = torch.floor(pos)
    frac = pos - i0
    i0 = i0.long()
    padded = torch.cat([row.new_zeros(1), row, row.new_zeros(1)])
    a = padded[(i0 + 1).clamp(0, w_len + 1)] * ((i0 >= 0) & (i0 < w_len))
    b = padded[(i0 + 2).clamp(0, w_len + 1)] * ((i0 + 1 >= 0) & (i0 + 1 < w_len))
    return (1.0 - frac) * a + frac * b


def log_likelihood_g(obs: Observation, x: torch.Tensor, cfg: CueStudyConfig) -> torch.Tensor:
    """Gradient cue, Eq. 2, at the model's two edge points: ``log p_g[*]`` for ``x[*]``."""
    half = cfg.k / 2
    g = sample_row(obs.gradient.to(x.dtype), torch.stack([x - half, x + half], dim=-1))
    m_g = 2
    # Eq. 2: p_g ∝ exp{ -1 / (2 sigma_g^2 M_g) * sum_m (1 - g_m)^2 }
    return -((1.0 - g) ** 2).sum(-1) / (2.0 * cfg.sigma_g**2 * m_g)


def log_likelihood_r(obs: Observation, x: torch.Tensor, cfg: CueStudyConfig) -> torch.Tensor:
    """Region cue, Eq. 3, over the model's ``k + 1`` interior pixels: ``log p_r[*]``.

    The ``M_r`` sample points share one fractional offset ``w``, so with ``b = 1 - r`` at the
    pixel centres, ``1 - r_m = (1 - w) b_i + w b_{i+1}`` and the SSD is
    ``(1-w)^2 S[b_i^2] + 2 w (1-w) S[b_i b_{i+1}] + w^2 S[b_{i+1}^2]`` with window sums S taken
    from prefix sums: exact (the tests check it against the direct sum) and O(1) per particle.
    Valid while the model stays inside the row, which the filter enforces.
    """
    p_bb, p_cross = (p.to(x.dtype) for p in obs._bg_prefix)
    n = int(round(cfg.k)) + 1  # M_r interior sample points
    start = x - cfg.k / 2
    i0f = torch.floor(start)
    w = start - i0f
    i0 = i0f.long().clamp(0, p_bb.shape[0] - n - 2)
    s_bb0 = p_bb[i0 + n] - p_bb[i0]  # sum_{j<n} b_{i0+j}^2
    s_bb1 = p_bb[i0 + n + 1] - p_bb[i0 + 1]  # sum_{j<n} b_{i0+j+1}^2
    s_x = p_cross[i0 + n] - p_cross[i0]  # sum_{j<n} b_{i0+j} b_{i0+j+1}
    ssd = (1 - w) ** 2 * s_bb0 + 2 * w * (1 - w) * s_x + w**2 * s_bb1
    # Eq. 3: p_r ∝ exp{ -1 / (2 sigma_r^2 M_r) * sum_m (1 - r_m)^2 }
    return -ssd / (2.0 * cfg.sigma_r**2 * n)


def log_likelihood_d(obs: Observation, x: torch.Tensor, cfg: CueStudyConfig) -> torch.Tensor:
    """Distance cue, Eq. 5, with f(s) = s and c the observed midpoint: ``log p_d[*]``."""
    # Eq. 5: p_d ∝ exp{ -1 / (2 sigma_d^2) * |f(s) - c|^2 }
    return -((x - obs.c) ** 2) / (2.0 * cfg.sigma_d**2)


LogLikelihood = Callable[[Observation, torch.Tensor, CueStudyConfig], torch.Tensor]
LOG_LIKELIHOODS: dict[str, LogLikelihood] = {
    "g": log_likelihood_g,
    "r": log_likelihood_r,
    "d": log_likelihood_d,
}
CUE_NAMES = {"g": "p_g (gradient, Eq. 2)", "r": "p_r (region, Eq. 3)", "d": "p_d (distance, Eq. 5)"}


def condensation_1d(
    obs: Observation,
    cue: str,
    x0: torch.Tensor,
    n_iter: int,
    cfg: CueStudyConfig,
    generator: torch.Generator,
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """Run B independent Condensation filters of N particles each for ``n_iter`` iterations.

    Args:
        obs: the observation (static over iterations).
        cue: "g", "r" or "d".
        x0: [B] starting configurations (px); all N particles of filter b start at x0[b].
        n_iter: number of iterations.
        cfg: settings (N, noise, sigmas).
        generator: the only source of randomness.

    Returns:
        [n_iter + 1, B] weighted-mean estimates; row 0 is x0.
    """
    loglik = LOG_LIKELIHOODS[cue]
    n = cfg.n_particles
    x0 = x0.to(dtype)
    s = x0[:, None].expand(-1, n).clone()  # [B, N] particles
    logw = torch.zeros_like(s)  # equal weights
    lo, hi = cfg.k / 2, cfg.width - 1 - cfg.k / 2
    est = [x0.clone()]
    for _ in range(n_iter):
        # resample: N base samples with replacement, probability ∝ weight (returns indices)
        cdf = torch.cumsum(torch.softmax(logw, dim=-1), dim=-1)
        u = torch.rand(s.shape, generator=generator, dtype=dtype)
        idx = torch.searchsorted(cdf, u * cdf[:, -1:]).clamp_max(n - 1)
        base = torch.gather(s, 1, idx)
        # propagate: Gaussian noise only, std = omega * unit noise
        prop = base + cfg.omega * cfg.noise_unit * torch.randn(s.shape, generator=generator, dtype=dtype)
        s = torch.where((prop >= lo) & (prop <= hi), prop, base)
        # weigh
        logw = loglik(obs, s, cfg)
        est.append((torch.softmax(logw, dim=-1) * s).sum(-1))
    return torch.stack(est)


def iterations_to_goal(
    est: torch.Tensor, goal: float, tol: float = 1.0, hold: int = 3, cap: int = 100
) -> torch.Tensor:
    """Iterations needed to reach the goal, per filter.

    "Reached at iteration t" means ``|est[t + h] - goal| < tol`` for h = 0..hold-1 (the
    estimate enters the tolerance and stays there for ``hold`` consecutive iterations).
    Returns [B] int64: the first such t, or ``cap`` where there is none with t < cap
    (the paper's "100 = not found"). ``est`` is [T + 1, B] with T >= cap + hold - 1 so that
    every t < cap can be confirmed.
    """
    inside = (est - goal).abs() < tol  # [T+1, B]
    t_len = inside.shape[0] - hold + 1
    ok = torch.ones_like(inside[:t_len])
    for h in range(hold):
        ok = ok & inside[h : h + t_len]
    ok = ok[:cap]
    t = torch.arange(ok.shape[0])[:, None].expand_as(ok)
    first = torch.where(ok, t, torch.full_like(t, cap)).min(0).values
    return first


def main_lobe_width(x: torch.Tensor, p: torch.Tensor, center: float) -> float:
    """Width (px) of the lobe of ``p[x]`` around ``center`` above half of its range.

    ``p`` is rescaled to [0, 1] by (p - min) / (max - min) over the sampled ``x``; the width is
    the length of the contiguous interval containing ``center`` where the rescaled value is at
    least 0.5 (resolution = sampling step of ``x``).
    """
    q = (p - p.min()) / (p.max() - p.min())
    i_c = int(torch.argmin((x - center).abs()))
    above = q >= 0.5
    lo = i_c
    while lo > 0 and above[lo - 1]:
        lo -= 1
    hi = i_c
    while hi < len(x) - 1 and above[hi + 1]:
        hi += 1
    return float(x[hi] - x[lo])
