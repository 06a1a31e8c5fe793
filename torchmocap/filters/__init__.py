"""Generic particle filters over a state tensor ``q[N, D]`` (or ``[S, N, D]``).

Condensation and the annealed particle filter; resamplers return indices. Pure torch, knows
nothing of bodies: the likelihood is a callable ``q -> log-likelihoods``.
"""

from torchmocap.filters.condensation import (
    ESTIMATE_FNS,
    ParticleFilter,
    StepResult,
    anneal_beta,
    annealed_step,
    estimate_above_mean,
    estimate_weighted_mean,
    propagate,
    step,
)
from torchmocap.filters.config import ESTIMATORS, RESAMPLING, FilterConfig
from torchmocap.filters.resampling import (
    RESAMPLERS,
    effective_sample_size,
    gather_particles,
    multinomial_resample,
    normalized_weights,
    systematic_resample,
)

__all__ = [
    "ESTIMATE_FNS",
    "ESTIMATORS",
    "FilterConfig",
    "ParticleFilter",
    "RESAMPLERS",
    "RESAMPLING",
    "StepResult",
    "anneal_beta",
    "annealed_step",
    "effective_sample_size",
    "estimate_above_mean",
    "estimate_weighted_mean",
    "gather_particles",
    "multinomial_resample",
    "normalized_weights",
    "propagate",
    "step",
    "systematic_resample",
]

from torchmocap.filters.partitioned import partitioned_step  # noqa: E402

__all__ += ["partitioned_step"]
