"""Condensation (sampling importance resampling) and annealed particle filters over a state tensor.

A particle set is ``q[N, D]`` (N particles of D degrees of freedom) with log-weights
``log_w[N]``, or ``q[S, N, D]`` / ``log_w[S, N]`` for S independent filters run together
(several sequences); any number of leading axes works. Rows never mix: resampling, estimates
and the annealing exponents are per row. The filter knows nothing of bodies: the likelihood is
a callable ``log_likelihood_fn(q[..., N, D]) -> [..., N]`` (log-likelihoods up to a constant).

One frame of plain Condensation (Isard & Blake 1998), as in the paper:
    resample by the previous weights -> propagate (Gaussian noise per DOF, clamp to limits)
    -> weigh with the likelihood -> estimate.
The annealed variant (Deutscher, Blake & Reid 2000) repeats this for M layers per frame, with
weights L^beta_m whose exponents make the effective sample size alpha N, and with the noise
shrinking from layer to layer.

Randomness only through an explicit ``torch.Generator``; no ``.item()`` or other host sync.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import torch

from torchmocap.filters.config import FilterConfig
from torchmocap.filters.resampling import RESAMPLERS, _clean_log_weights, gather_particles, normalized_weights

__all__ = [
    "StepResult",
    "ParticleFilter",
    "propagate",
    "estimate_weighted_mean",
    "estimate_above_mean",
    "ESTIMATE_FNS",
    "anneal_beta",
    "step",
    "annealed_step",
]

LogLikelihoodFn = Callable[[torch.Tensor], torch.Tensor]
ProposalFn = Callable[[torch.Tensor], torch.Tensor]


class StepResult(NamedTuple):
    """What one filter step returns (same arity for every variant)."""

    q: torch.Tensor
    """``[..., N, D]`` the new particles."""
    log_w: torch.Tensor
    """``[..., N]`` their log-weights (plain: the log-likelihoods; annealed: beta_M times them),
    the input of the next step's resampling."""
    estimate: torch.Tensor
    """``[..., D]`` the state estimate."""
    log_likelihood: torch.Tensor
    """``[..., N]`` the raw log-likelihoods of the new particles (beta = 1)."""


def propagate(
    q: torch.Tensor,
    sigma: torch.Tensor,
    amplification: float | torch.Tensor,
    lower: torch.Tensor | None,
    upper: torch.Tensor | None,
    generator: torch.Generator,
) -> torch.Tensor:
    """Update step: q' = clamp(q + omega sigma * n, lower, upper), n ~ N(0, I) per particle and DOF.

    Args:
        q: ``[..., N, D]`` particles.
        sigma: ``[D]`` noise standard deviation per DOF (units of each DOF).
        amplification: omega, a float or a tensor broadcastable to ``q`` (e.g. ``[S, 1, 1]``).
        lower, upper: ``[D]`` joint limits (None: unbounded; infinite entries allowed).
        generator: random source on q's device.
    Returns:
        ``[..., N, D]``.
    """
    noise = torch.randn(q.shape, generator=generator, dtype=q.dtype, device=q.device)
    q_new = torch.addcmul(q, noise, sigma * amplification)
    if lower is not None or upper is not None:
        q_new = torch.clamp(q_new, min=lower, max=upper)
    return q_new


def estimate_weighted_mean(q: torch.Tensor, log_w: torch.Tensor) -> torch.Tensor:
    """Weighted mean sum_i pi_i q_i: ``q[..., N, D]``, ``log_w[..., N]`` -> ``[..., D]``.

    >>> estimate_weighted_mean(torch.tensor([[0.0], [4.0]]), torch.log(torch.tensor([3.0, 1.0])))
    tensor([1.])
    """
    w = normalized_weights(log_w).to(q.dtype)
    return (w.unsqueeze(-2) @ q).squeeze(-2)


def estimate_above_mean(q: torch.Tensor, log_w: torch.Tensor) -> torch.Tensor:
    """Plain mean of the particles whose weight is above the mean weight (pi_i > 1/N).

    The estimate of the authors' IVT particle filter framework (``GetConfiguration``); if no
    weight is above the mean (all equal), the mean of all particles.

    Args:
        q: ``[..., N, D]``; log_w: ``[..., N]``.
    Returns:
        ``[..., D]``.

    >>> q = torch.tensor([[0.0], [2.0], [10.0]])
    >>> estimate_above_mean(q, torch.log(torch.tensor([0.4, 0.4, 0.2])))
    tensor([1.])
    """
    w = normalized_weights(log_w)
    above = w > w.mean(-1, keepdim=True)
    none_above = ~above.any(-1, keepdim=True)
    mask = (above | none_above).to(q.dtype)
    return (mask.unsqueeze(-2) @ q).squeeze(-2) / mask.sum(-1, keepdim=True)


ESTIMATE_FNS = {"above_mean": estimate_above_mean, "weighted_mean": estimate_weighted_mean}


def _ess_ratio(log_l: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """ESS(beta L) / N for a grid of betas: ``log_l[..., N]``, ``beta[..., G]`` -> ``[..., G]``."""
    lw = beta.unsqueeze(-1) * log_l.unsqueeze(-2)  # [..., G, N]
    log_ess = 2.0 * torch.logsumexp(lw, -1) - torch.logsumexp(2.0 * lw, -1)
    return torch.exp(log_ess) / log_l.shape[-1]


def anneal_beta(log_l: torch.Tensor, alpha: float, grid: int = 32, refinements: int = 2) -> torch.Tensor:
    """The annealing exponent beta >= 0 whose weights L^beta have survival rate alpha.

    Deutscher et al.'s survival rate is ESS / N with ESS = 1 / sum_i pi_i^2; it falls from 1 at
    beta = 0 toward (number of maxima) / N as beta grows. beta is found by vectorised grid
    searches over log beta (a coarse grid, then ``refinements`` grids between the bracketing
    nodes of the previous one), relative to the spread of the log-likelihoods so that the scale
    of L does not matter: beta (max L - min L) in [1e-6, 1e6]. With 32 nodes and 2 refinements
    the resolution is 27.6 / 31^3 = 0.1 % in beta; no host sync.

    Args:
        log_l: ``[..., N]`` log-likelihoods (-inf allowed; NaN counts as -inf).
        alpha: target survival rate in (0, 1].
        grid: nodes per search; refinements: searches after the coarse one.
    Returns:
        ``[...]`` the largest grid beta with ESS / N >= alpha (the smallest node if none).
    """
    log_l = _clean_log_weights(log_l)
    finite = torch.isfinite(log_l)
    hi = torch.where(finite, log_l, -math.inf).amax(-1)
    lo = torch.where(finite, log_l, math.inf).amin(-1)
    spread = hi - lo
    spread = torch.where(torch.isfinite(spread) & (spread > 0), spread, torch.ones_like(spread))
    log_spread = torch.log(spread).unsqueeze(-1)  # [..., 1]
    nodes = torch.linspace(math.log(1e-6), math.log(1e6), grid, dtype=log_l.dtype, device=log_l.device)
    log_beta = (nodes - log_spread).expand(*log_l.shape[:-1], grid)  # [..., G]

    def last_ok(log_b: torch.Tensor) -> torch.Tensor:
        ok = _ess_ratio(log_l, torch.exp(log_b)) >= alpha
        # ESS falls with beta: the number of leading True is the bracket (robust to noise after it)
        return ok.to(torch.int64).cumprod(-1).sum(-1, keepdim=True) - 1  # [..., 1] in -1..G-1

    # coarse grid, then grids between the bracketing nodes of the previous pass
    nodes_b = log_beta
    frac = torch.linspace(0.0, 1.0, grid, dtype=log_l.dtype, device=log_l.device)
    for _ in range(refinements):
        k = last_ok(nodes_b)
        a = torch.gather(nodes_b, -1, k.clamp(min=0))
        b = torch.gather(nodes_b, -1, (k + 1).clamp(max=grid - 1))
        b = torch.where(k < 0, a, b)
        nodes_b = a + (b - a) * frac  # [..., G]
    k = last_ok(nodes_b)
    return torch.exp(torch.gather(nodes_b, -1, k.clamp(min=0))).squeeze(-1)


def _resample(q: torch.Tensor, log_w: torch.Tensor, generator: torch.Generator, resampling: str) -> torch.Tensor:
    if resampling not in RESAMPLERS:
        raise ValueError(f"resampling must be one of {tuple(RESAMPLERS)}, got {resampling!r}")
    return gather_particles(q, RESAMPLERS[resampling](log_w, generator))


def _estimator(estimate: str):
    if estimate not in ESTIMATE_FNS:
        raise ValueError(f"estimate must be one of {tuple(ESTIMATE_FNS)}, got {estimate!r}")
    return ESTIMATE_FNS[estimate]


def step(
    q: torch.Tensor,
    log_w: torch.Tensor | None,
    log_likelihood_fn: LogLikelihoodFn,
    sigma: torch.Tensor,
    lower: torch.Tensor | None,
    upper: torch.Tensor | None,
    generator: torch.Generator,
    *,
    amplification: float | torch.Tensor = 1.0,
    resampling: str = "systematic",
    estimate: str = "above_mean",
    propose: ProposalFn | None = None,
) -> StepResult:
    """One frame of Condensation: resample -> propagate -> (propose) -> weigh -> estimate.

    Args:
        q: ``[..., N, D]`` particles of the previous frame.
        log_w: ``[..., N]`` their log-weights, or None (uniform: no resampling, e.g. the first
            frame after drawing the particles from an initial distribution).
        log_likelihood_fn: ``q[..., N, D] -> [..., N]`` log p(z|s).
        sigma, lower, upper, amplification: see ``propagate``.
        generator: the random source.
        resampling: "systematic" or "multinomial"; estimate: "above_mean" or "weighted_mean".
        propose: ``q[..., N, D] -> q[..., N, D]``, applied to the propagated particles before
            they are weighed: a data-driven proposal that moves some of them to where the
            observations point (importance sampling in the spirit of ICondensation, Isard &
            Blake 1998, without its weight correction: the moved particles are weighed by the
            likelihood alone). Its output must lie within the limits.
    Returns:
        ``StepResult(q, log_w, estimate, log_likelihood)`` with log_w = log_likelihood.
    """
    est_fn = _estimator(estimate)
    if log_w is not None:
        q = _resample(q, log_w, generator, resampling)
    q = propagate(q, sigma, amplification, lower, upper, generator)
    if propose is not None:
        q = propose(q)
    log_l = log_likelihood_fn(q)
    return StepResult(q, log_l, est_fn(q, log_l), log_l)


def annealed_step(
    q: torch.Tensor,
    log_w: torch.Tensor | None,
    log_likelihood_fn: LogLikelihoodFn,
    sigma: torch.Tensor,
    lower: torch.Tensor | None,
    upper: torch.Tensor | None,
    generator: torch.Generator,
    *,
    layers: int,
    alpha: float = 0.5,
    betas: Sequence[float] | None = None,
    amplification: float | torch.Tensor = 1.0,
    noise_decay: float | None = None,
    resampling: str = "systematic",
    estimate: str = "above_mean",
    propose: ProposalFn | None = None,
) -> StepResult:
    """One frame of the annealed particle filter (Deutscher, Blake & Reid 2000).

    For layer m = 0 .. M-1 (0 = broadest): resample by the current weights (at m = 0 the
    previous frame's, skipped if None) -> propagate with sigma * amplification * noise_decay^m
    -> L = log_likelihood_fn(q) -> log_w = beta_m L, beta_m = ``betas[m]`` if given, else
    chosen so that ESS / N = alpha (``anneal_beta``). The estimate uses the last layer's weights.
    ``layers=1, betas=[1.0]`` is exactly ``step``.

    Args:
        layers: M >= 1.
        alpha: survival rate when ``betas`` is None.
        betas: M exponents (Python floats), or None.
        noise_decay: per-layer factor on the noise (None: sqrt(alpha), Deutscher's covariance
            scaled by alpha per layer).
        propose: as in ``step``, applied in the first (broadest) layer only.
        Others as in ``step``.
    Returns:
        ``StepResult``: log_w = beta_M L of the last layer, log_likelihood = its L.
    """
    if layers < 1:
        raise ValueError(f"layers must be >= 1, got {layers}")
    if betas is not None and len(betas) != layers:
        raise ValueError(f"betas must have one entry per layer ({layers}), got {len(betas)}")
    if not 0 < alpha <= 1:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    est_fn = _estimator(estimate)
    decay = math.sqrt(alpha) if noise_decay is None else noise_decay
    log_l = None
    for m in range(layers):
        if log_w is not None:
            q = _resample(q, log_w, generator, resampling)
        q = propagate(q, sigma, amplification * decay**m, lower, upper, generator)
        if propose is not None and m == 0:
            q = propose(q)
        log_l = log_likelihood_fn(q)
        if betas is not None:
            log_w = log_l * betas[m]
        else:
            # Deutscher et al.: beta_m such that the survival rate D / N = alpha
            beta = anneal_beta(log_l.detach(), alpha)
            log_w = log_l * beta.unsqueeze(-1)
    assert log_l is not None and log_w is not None
    return StepResult(q, log_w, est_fn(q, log_w), log_l)


@dataclass(frozen=True)
class ParticleFilter:
    """A configured filter: stores the settings and the per-DOF noise and limits, holds no state.

    ``annealing_layers == 1`` runs plain Condensation (``step``), more runs ``annealed_step``
    with adaptive exponents (survival rate ``cfg.survival_rate``).

    Args:
        cfg: the filter settings.
        sigma: ``[D]`` noise per DOF; lower, upper: ``[D]`` limits (or None).
    """

    cfg: FilterConfig
    sigma: torch.Tensor
    lower: torch.Tensor | None = None
    upper: torch.Tensor | None = None

    def propagate(self, q: torch.Tensor, generator: torch.Generator, amplification: float | torch.Tensor | None = None) -> torch.Tensor:
        """``propagate`` with the stored sigma, limits and (by default) amplification."""
        amp = self.cfg.amplification if amplification is None else amplification
        return propagate(q, self.sigma, amp, self.lower, self.upper, generator)

    def step(
        self,
        q: torch.Tensor,
        log_w: torch.Tensor | None,
        log_likelihood_fn: LogLikelihoodFn,
        generator: torch.Generator,
        amplification: float | torch.Tensor | None = None,
        propose: ProposalFn | None = None,
    ) -> StepResult:
        """One frame: ``step`` or ``annealed_step`` per the config (``propose``: see ``step``)."""
        cfg = self.cfg
        amp = cfg.amplification if amplification is None else amplification
        if cfg.annealing_layers == 1:
            return step(
                q, log_w, log_likelihood_fn, self.sigma, self.lower, self.upper, generator,
                amplification=amp, resampling=cfg.resampling, estimate=cfg.estimate, propose=propose,
            )
        return annealed_step(
            q, log_w, log_likelihood_fn, self.sigma, self.lower, self.upper, generator,
            layers=cfg.annealing_layers, alpha=cfg.survival_rate, amplification=amp,
            noise_decay=cfg.noise_decay, resampling=cfg.resampling, estimate=cfg.estimate, propose=propose,
        )
