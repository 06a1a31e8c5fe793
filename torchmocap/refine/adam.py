"""Adam written out on tensors: no ``torch.optim``, so no host reads of a step counter.

Used by the per-frame refinement (``frame``, ``linear``) and the trajectory refinement.
"""

from __future__ import annotations

import math

import torch

__all__ = ["AdamSteps"]


class AdamSteps:
    """Adam on a tensor ``z`` (no ``torch.optim``: no host reads of a step counter).

    Args:
        z: the parameter (updated in place, no autograd history).
        lr: the learning rate (units of z).
    """

    def __init__(self, z: torch.Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.z, self.lr, self.betas, self.eps = z, lr, betas, eps
        self.m = torch.zeros_like(z)
        self.v = torch.zeros_like(z)
        self.t = 0

    @torch.no_grad()
    def step(self, grad: torch.Tensor) -> None:
        """``z -= lr m_hat / (sqrt(v_hat) + eps)`` with the bias corrections folded into two
        Python scalars (the same update, in 6 ATen calls: the per-frame refinement's steps are
        overhead-bound)."""
        b1, b2 = self.betas
        self.t += 1
        self.m.lerp_(grad, 1 - b1)  # b1 m + (1 - b1) g
        self.v.lerp_(grad * grad, 1 - b2)
        root = math.sqrt(1 - b2 ** self.t)  # m_hat / (sqrt(v_hat) + eps) = m / (sqrt(v) + eps root) * root / (1 - b1^t)
        self.z.addcdiv_(self.m, self.v.sqrt().add_(self.eps * root), value=-self.lr * root / (1 - b1 ** self.t))
