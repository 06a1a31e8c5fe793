"""Partitioned sampling (MacCormick & Isard 2000) over a state tensor.

When the likelihood factorises over groups of DOFs, L(q) = prod_k L_k(q), and factor k depends
only on the DOFs of partitions 1..k (e.g. root first, then each arm), one frame is done in K
stages: resample -> propagate partition k's DOFs only -> weigh by L_k. Each stage searches a
low-dimensional space, so far fewer particles are needed than for all D DOFs at once (the
paper names this as the next step, §7). With one partition holding every DOF this is exactly
Condensation (``condensation.step``).
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch

from torchmocap.filters.condensation import StepResult, _estimator
from torchmocap.filters.resampling import RESAMPLERS, gather_particles

__all__ = ["partitioned_step"]


def partitioned_step(
    q: torch.Tensor,
    log_w: torch.Tensor | None,
    partitions: Sequence[tuple[torch.Tensor, Callable[[torch.Tensor], torch.Tensor]]],
    sigma: torch.Tensor,
    lower: torch.Tensor | None,
    upper: torch.Tensor | None,
    generator: torch.Generator,
    *,
    amplification: float | torch.Tensor = 1.0,
    resampling: str = "systematic",
    estimate: str = "above_mean",
) -> StepResult:
    """One frame of partitioned sampling.

    Args:
        q: ``[..., N, D]`` particles; log_w: ``[..., N]`` their log-weights, or None (uniform).
        partitions: K pairs ``(dofs, log_factor_fn)``: ``dofs`` a long tensor of the DOF columns
            this stage propagates, ``log_factor_fn(q) -> [..., N]`` the log of factor L_k.
        sigma, lower, upper, amplification: as in ``condensation.propagate`` (``[D]``).
        generator, resampling, estimate: as in ``condensation.step``.
    Returns:
        ``StepResult`` whose ``log_w`` is the last factor (the weights of the final stage) and
        whose ``log_likelihood`` is the sum of all K factors of each final particle.
    """
    if not partitions:
        raise ValueError("partitioned_step needs at least one partition")
    if resampling not in RESAMPLERS:
        raise ValueError(f"resampling must be one of {tuple(RESAMPLERS)}, got {resampling!r}")
    est_fn = _estimator(estimate)
    total = None
    for dofs, log_factor_fn in partitions:
        if log_w is not None:
            idx = RESAMPLERS[resampling](log_w, generator)
            q = gather_particles(q, idx)
            if total is not None:
                total = torch.gather(total, -1, idx)
        mask = torch.zeros(q.shape[-1], dtype=q.dtype, device=q.device)
        mask[dofs] = 1.0
        noise = torch.randn(q.shape, generator=generator, dtype=q.dtype, device=q.device)
        q = torch.addcmul(q, noise, sigma * amplification * mask)
        if lower is not None or upper is not None:
            q = torch.clamp(q, min=lower, max=upper)
        log_w = log_factor_fn(q)
        total = log_w if total is None else total + log_w
    return StepResult(q, log_w, est_fn(q, log_w), total)

