"""Offline refinement of a whole run: trajectory optimisation and the pure smoother.

Both work on the run's estimates ``q [F, D]`` (NaN rows: frames without an estimate, state
``searching`` or ``missing``) with a temporal smoothness term on the acceleration (second
differences; angles and the root translation with their own sigmas, ``RefineSettings``):

- ``smooth_trajectory``: smoothness + closeness to the estimates, no images. A quadratic, solved
  exactly per DOF (a symmetric pentadiagonal system, ``scipy.linalg.solveh_banded``, float64).
- ``refine_trajectory``: the sum of the per-frame refinement costs (``FrameCost``: the frames'
  stored image evidence, the prior towards each estimate, the joint limits) + smoothness, all
  frames as one ``[F, D]`` tensor, optimised jointly by Adam from the smoother's solution.

Frames without an estimate carry no closeness, prior or image term: the smoothness alone fills
them (between estimates, the least-acceleration curve; before the first and after the last,
straight lines), and ``valid`` says which rows were estimates (callers write the others as
they were: no estimate).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.linalg import solveh_banded

from torchmocap.refine.cost import FrameCost, FrameEvidence, RefineSettings
from torchmocap.refine.frame import AdamSteps

__all__ = ["accel_sigma", "smoothness_cost", "smooth_trajectory", "refine_trajectory"]


def accel_sigma(is_angle: torch.Tensor, settings: RefineSettings, fps: float) -> torch.Tensor:
    """``[D]`` the sigma of each DOF's second difference per frame at ``fps`` (the settings' are
    for 30 fps; a second difference scales with the frame time squared)."""
    s = settings
    return torch.where(is_angle, s.accel_sigma_rad, s.accel_sigma_mm).to(torch.float64) * (30.0 / fps) ** 2


def smoothness_cost(q: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """``q [F, D]``, ``sigma [D]`` -> the scalar 1/2 sum |(q[f+1] - 2 q[f] + q[f-1]) / sigma|^2."""
    acc = q[2:] - 2 * q[1:-1] + q[:-2]
    return 0.5 * (acc / sigma.to(q)).square().sum()


def smooth_trajectory(q: np.ndarray, noise_sigma: np.ndarray, accel: np.ndarray, closeness: float = 1.0) -> np.ndarray:
    """The pure smoother: ``argmin_x sum_f valid_f |(x_f - q_f) / (closeness * noise)|^2 / 2 +
    smoothness(x)``, per DOF.

    Args:
        q: ``[F, D]`` the estimates; NaN rows have no estimate (no closeness term).
        noise_sigma: ``[D]`` each DOF's motion noise (rad or mm).
        accel: ``[D]`` the sigma of each DOF's second difference (``accel_sigma``).
        closeness: the closeness sigma, in units of ``noise_sigma``.
    Returns:
        ``[F, D]`` float64, every row filled (fewer than 2 estimates: ``q`` unchanged).
    """
    q = np.asarray(q, dtype=np.float64)
    F, D = q.shape
    valid = np.isfinite(q).all(axis=1)
    if valid.sum() < 2 or F < 3:
        return q.copy()
    bands0 = _second_difference_bands(F)
    out = np.empty_like(q)
    target = np.where(valid[:, None], q, 0.0)
    for d in range(D):  # D (17) independent banded solves of O(F)
        w = valid / (closeness * noise_sigma[d]) ** 2
        bands = bands0 / accel[d] ** 2
        bands[2] = bands[2] + w
        out[:, d] = solveh_banded(bands, w * target[:, d])
    return out


def _second_difference_bands(F: int) -> np.ndarray:
    """The upper bands ``[3, F]`` (``solveh_banded``'s layout: row 2 - u holds superdiagonal u)
    of D2^T D2, D2 the ``[F - 2, F]`` second-difference operator (rows 1, -2, 1)."""
    c = (1.0, -2.0, 1.0)
    i = np.arange(F - 2)
    bands = np.zeros((3, F))
    for k in range(3):
        np.add.at(bands[2], i + k, c[k] * c[k])
    for k in range(2):
        np.add.at(bands[1], i + k + 1, c[k] * c[k + 1])
    np.add.at(bands[0], i + 2, c[0] * c[2])
    return bands


def refine_trajectory(cost: FrameCost, q: torch.Tensor, evidence: FrameEvidence, fps: float,
                      steps: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Trajectory refinement of the estimates ``q [F, D]`` on their frames' ``evidence`` (F frames).

    Returns:
        ``(q [F, D], valid [F])``: the refined trajectory (rows without an estimate filled by
        the smoothness, see the module docstring) and which rows had an estimate.
    """
    s = cost.settings
    steps = s.trajectory_steps if steps is None else steps
    model = cost.model
    valid = torch.isfinite(q).all(-1)
    noise = model.noise_sigma.to(q)
    accel = accel_sigma(model.is_angle.cpu(), s, fps).to(q)
    start = torch.from_numpy(smooth_trajectory(q.cpu().numpy(), noise.cpu().double().numpy(),
                                               accel.cpu().double().numpy(), s.smooth_closeness)).to(q)
    rows = valid.nonzero()[:, 0]  # once, before the loop
    seen = evidence.select(rows)
    prior = q[rows]
    z = torch.zeros_like(start)
    adam = AdamSteps(z, s.step_sigmas)
    best_q, best_c = start.clone(), torch.full((), float("inf"), dtype=q.dtype, device=q.device)
    for _ in range(steps + 1):
        zg = z.detach().requires_grad_(True)
        x = start + zg * noise
        c = cost(x[rows][:, None], seen, prior).sum() + smoothness_cost(x, accel)
        with torch.no_grad():
            better = c < best_c
            best_c = torch.where(better, c, best_c)
            best_q = torch.where(better, x, best_q)
        if adam.t == steps:
            break
        (grad,) = torch.autograd.grad(c, zg)
        adam.step(grad)
    return best_q, valid
