"""Per-frame refinement: a few Adam steps on the refinement cost from the filter's estimate.

``refine_poses(cost, q0 [F, B, D], evidence, q_prior [F, D])`` refines B starting poses on each
of F frames at once (the estimate and the filter's best particles) and returns, per frame, the
pose of lowest cost met on the way (the starting poses included, so the cost never rises).
The optimiser is Adam written out on tensors, in each DOF's motion-noise units (a step of
``step_sigmas`` noise sigmas at most): no host synchronisation inside the loop (no ``.item()``,
no branching on tensor values), the same code on CPU and GPU, in the dtype of ``q0``. On the CPU
a small batch (``ONE_THREAD_ROWS`` poses or fewer: the per-frame case) runs on one intra-op
thread: its operations are far too small to share, and with two threads every one of the few
hundred operations a step waits at an OpenMP barrier, which on a busy machine cost more than the
work (the refinement of one frame ran 2-4x slower). With ``refine.linearise`` (the default, and
the likelihood on the fast path) the steps run on the geometry linearised once a frame
(``linear.refine_linearised``: ~7x less CPU time a frame at the same results); otherwise every
step goes through the exact cost (``_refine``).
"""

from __future__ import annotations

import contextlib

import torch

from torchmocap.refine.adam import AdamSteps
from torchmocap.refine.cost import FrameCost, FrameEvidence
from torchmocap.refine.linear import refine_linearised

__all__ = ["AdamSteps", "ONE_THREAD_ROWS", "refine_poses", "candidate_poses"]

ONE_THREAD_ROWS = 64
"""Batches of at most this many poses (F x B) are refined on one CPU thread (module docstring)."""


@contextlib.contextmanager
def _one_cpu_thread(q: torch.Tensor):
    """One intra-op thread while refining the small CPU batch ``q [F, B, D]`` (else nothing)."""
    threads = torch.get_num_threads()
    small = q.device.type == "cpu" and q.shape[0] * q.shape[1] <= ONE_THREAD_ROWS and threads > 1
    if small:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if small:
            torch.set_num_threads(threads)


def candidate_poses(estimate: torch.Tensor, particles: torch.Tensor | None, log_w: torch.Tensor | None,
                    count: int) -> torch.Tensor:
    """``[B, D]`` starting poses: the estimate ``[D]`` and the ``count - 1`` particles
    ``[N, D]`` of highest log-weight ``log_w [N]`` (fewer when the filter has fewer)."""
    if count <= 1 or particles is None or log_w is None:
        return estimate[None]
    k = min(count - 1, particles.shape[0])
    best = log_w.topk(k).indices
    return torch.cat((estimate[None], particles[best].to(estimate)))


def refine_poses(cost: FrameCost, q0: torch.Tensor, evidence: FrameEvidence, q_prior: torch.Tensor | None,
                 steps: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Refine ``q0 [F, B, D]`` on F frames (``evidence``), towards ``q_prior [F, D]``.

    Returns:
        ``(q [F, D], cost [F])``: per frame, the pose of lowest cost among all B rows and all
        iterates (the starting poses included), and its cost.
    """
    steps = cost.settings.steps if steps is None else steps
    with _one_cpu_thread(q0):
        if cost.settings.linearise and cost.grid is not None:  # the default: refine.linearise
            return refine_linearised(cost, q0, evidence, q_prior, steps)
        return _refine(cost, q0, evidence, q_prior, steps)


def _refine(cost: FrameCost, q0: torch.Tensor, evidence: FrameEvidence, q_prior: torch.Tensor | None,
            steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``refine_poses``' loop."""
    F, B, D = q0.shape
    scale = cost.model.noise_sigma.to(q0)  # [D]: rad or mm per unit of z
    q0 = q0.detach()
    z = torch.zeros_like(q0)
    adam = AdamSteps(z, cost.settings.step_sigmas)
    best_q = q0.clone()
    best_c = torch.full((F, B), float("inf"), dtype=q0.dtype, device=q0.device)
    for t in range(steps + 1):
        last = t == steps  # the last iterate: scored without gradients, not stepped (a Python counter)
        with torch.set_grad_enabled(not last):
            zg = z.detach().requires_grad_(not last)
            q = q0 + zg * scale
            c = cost(q, evidence, q_prior)  # [F, B]
        with torch.no_grad():
            better = c < best_c
            best_c = torch.where(better, c, best_c)
            best_q = torch.where(better[..., None], q, best_q)
        if last:
            break
        (grad,) = torch.autograd.grad(c.sum(), zg)
        adam.step(grad)
    row = best_c.argmin(-1)  # [F]
    pick = torch.arange(F, device=q0.device)
    return best_q[pick, row], best_c[pick, row]
