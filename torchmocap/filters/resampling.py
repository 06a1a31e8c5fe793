"""Resampling of weighted particle sets. Resamplers return indices; gathering is separate.

Weights are given as log-weights ``log_w[..., N]`` (any leading batch axes, one independent
particle set per row), unnormalised. NaN log-weights count as -inf (weight 0); a row whose
weights are all 0 is treated as uniform. Randomness only through an explicit
``torch.Generator`` (on the weights' device). No host sync.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "normalized_weights",
    "effective_sample_size",
    "systematic_resample",
    "multinomial_resample",
    "gather_particles",
    "RESAMPLERS",
]


def _clean_log_weights(log_w: torch.Tensor) -> torch.Tensor:
    """NaN -> -inf, +inf -> the largest finite value, all-(-inf) rows -> uniform (0)."""
    big = torch.finfo(log_w.dtype).max
    log_w = torch.nan_to_num(log_w, nan=-math.inf, posinf=big, neginf=-math.inf)
    dead = log_w.amax(-1, keepdim=True) == -math.inf
    return torch.where(dead, torch.zeros((), dtype=log_w.dtype, device=log_w.device), log_w)


def normalized_weights(log_w: torch.Tensor) -> torch.Tensor:
    """Normalised weights pi_i = exp(log_w_i) / sum_j exp(log_w_j), ``[..., N]``, rows sum to 1."""
    return torch.softmax(_clean_log_weights(log_w), dim=-1)


def effective_sample_size(log_w: torch.Tensor) -> torch.Tensor:
    """Effective sample size (sum_i w_i)^2 / sum_i w_i^2, computed in log space.

    Args:
        log_w: ``[..., N]`` unnormalised log-weights.
    Returns:
        ``[...]`` in [1, N].

    >>> effective_sample_size(torch.log(torch.tensor([1.0, 1.0, 0.0, 0.0])))
    tensor(2.)
    """
    log_w = _clean_log_weights(log_w)
    # ESS = exp(2 logsumexp(log_w) - logsumexp(2 log_w))
    return torch.exp(2.0 * torch.logsumexp(log_w, -1) - torch.logsumexp(2.0 * log_w, -1))


def _cdf_dtype(device: torch.device) -> torch.dtype:
    # float64 keeps the cumulative sum exact enough for N up to millions; MPS has no float64.
    return torch.float32 if device.type == "mps" else torch.float64


def systematic_resample(
    log_w: torch.Tensor, generator: torch.Generator, num: int | None = None
) -> torch.Tensor:
    """Systematic resampling: one uniform offset per row, ``num`` evenly spaced positions.

    Positions u_k = (U + k) / num, k = 0..num-1, U ~ U[0, 1) per row; particle i is picked for
    every u_k in [c_{i-1}, c_i) with c the cumulative normalised weights. Particle i is picked
    floor(num pi_i) or ceil(num pi_i) times; a particle of weight 0 has an empty interval and is
    never picked (c is normalised by its last entry, so c_{N-1} = 1 > u_k exactly).

    Args:
        log_w: ``[..., N]`` unnormalised log-weights.
        generator: the random source (on log_w's device).
        num: number of indices per row (default N).
    Returns:
        ``[..., num]`` int64 indices into the last axis of log_w.
    """
    n = log_w.shape[-1]
    num = n if num is None else num
    dtype = _cdf_dtype(log_w.device)
    w = normalized_weights(log_w.to(dtype))
    cdf = torch.cumsum(w, dim=-1)
    cdf = (cdf / cdf[..., -1:]).contiguous()
    offset = torch.rand((*log_w.shape[:-1], 1), generator=generator, dtype=dtype, device=log_w.device)
    steps = torch.arange(num, dtype=dtype, device=log_w.device)
    # u_k = (U + k) / num, kept strictly below 1 against rounding
    positions = ((offset + steps) / num).clamp(max=1.0 - torch.finfo(dtype).eps)
    idx = torch.searchsorted(cdf, positions.contiguous(), right=True)
    return idx.clamp(max=n - 1)


def multinomial_resample(
    log_w: torch.Tensor, generator: torch.Generator, num: int | None = None
) -> torch.Tensor:
    """Multinomial resampling: ``num`` independent draws per row with probabilities pi.

    Args and returns as ``systematic_resample``. Never picks a particle of weight 0.
    """
    n = log_w.shape[-1]
    num = n if num is None else num
    w = normalized_weights(log_w.to(_cdf_dtype(log_w.device)))
    idx = torch.multinomial(w.reshape(-1, n), num, replacement=True, generator=generator)
    return idx.reshape(*log_w.shape[:-1], num)


def gather_particles(q: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Pick particles by index: ``q[..., N, D]``, ``idx[..., M]`` -> ``[..., M, D]``.

    >>> gather_particles(torch.tensor([[0.0, 0.0], [1.0, 1.0]]), torch.tensor([1, 1, 0]))
    tensor([[1., 1.],
            [1., 1.],
            [0., 0.]])
    """
    return torch.gather(q, -2, idx.unsqueeze(-1).expand(*idx.shape, q.shape[-1]))


RESAMPLERS = {"systematic": systematic_resample, "multinomial": multinomial_resample}
