"""Distance cues: Eq. 5 (plain) and Eq. 9 (3-D head and hands, missing blobs allowed).

Positions are in millimetres in the left camera frame (docs/conventions.md). The model points
f_i(s) come from the forward kinematics (head, left hand, right hand); the blob positions c_i
from skin-colour segmentation and stereo triangulation, with a ``present`` flag per blob
instead of the paper's "c_i = 0 means missing" (a real point may be 0, a flag is unambiguous).

Normalisation of Eq. 9 versus Eq. 10. Eq. 9 divides the summed squared distances by the number
of present blobs, sum_i g(c_i); Eq. 10, said to be the product of Eq. 6 and Eq. 9, writes
sum_i d_i / g(c_i) instead, which is 0/0 for a missing blob and, read as "skip the missing
ones", an unnormalised sum. We implement Eq. 9 as written (a mean over the present blobs):
1. Eq. 10 is stated to be the product p'_g p'_d, and p'_d is defined by Eq. 9;
2. with the mean, the cue's sharpness (how strongly it pulls against the edge cue) does not
   jump by 3x when two blobs are lost to occlusion, and sigma_d keeps one meaning: the rms
   distance per blob;
3. with every blob present the two readings differ only by the constant factor 3 in the
   exponent, i.e. sigma_d(Eq. 10) = sigma_d(Eq. 9) * sqrt(3).
If no blob is present the cue is 0 for every particle (uninformative), as the paper intends
("this does not falsify the resulting probability distribution").
"""

from __future__ import annotations

import torch

__all__ = ["log_p_distance", "log_p_distance_missing"]


def log_p_distance(f_s: torch.Tensor, c: torch.Tensor, sigma_d: float) -> torch.Tensor:
    """Eq. 5: plain distance cue.

    log p_d(z|s) = -1 / (2 sigma_d^2) |f(s) - c|^2, the squared distance summed over all
    coordinates (and over K points when given several).

    Args:
        f_s: ``[N, dim_c]`` or ``[N, K, dim_c]`` model features f(s) per particle.
        c: observed vector, broadcastable to ``f_s`` (``[dim_c]``, ``[K, dim_c]``).
        sigma_d: sigma_d, in the units of c.
    Returns:
        ``[N]``.

    >>> log_p_distance(torch.tensor([[1.0, 2.0], [0.0, 0.0]]), torch.tensor([1.0, 0.0]), 1.0)
    tensor([-2.0000, -0.5000])
    """
    # Eq. 5: |f(s) - c|^2
    d_sq = (f_s - c).square().flatten(1).sum(1)
    return d_sq * (-0.5 / sigma_d**2)


def log_p_distance_missing(
    model_points_mm: torch.Tensor,
    blob_positions_mm: torch.Tensor,
    present: torch.Tensor,
    sigma_d_mm: float,
    depth_weight: float = 1.0,
) -> torch.Tensor:
    """Eq. 9: 3-D distance cue p'_d with missing blobs (mean over the present ones).

    log p'_d(z|s) = -1 / (2 sigma_d^2) * sum_i d_i(s, c_i) / sum_i g(c_i),
    d_i = |f_i(s) - c_i|^2 where blob i is present (Eq. 7), else 0; g(c_i) = present_i (Eq. 8).
    With ``depth_weight`` w < 1 the squared distance is dx^2 + dy^2 + w dz^2 (z: the left
    camera's optical axis), a Mahalanobis distance for blobs whose depth, triangulated from a
    short baseline, is far less certain than their image position; w = 1 is the paper's.

    Args:
        model_points_mm: ``[N, 3, 3]`` (or ``[..., N, K, 3]``) model head, left hand, right hand.
        blob_positions_mm: ``[3, 3]`` (or broadcastable, ``[..., 1, K, 3]``) blob positions in
            the same order; values of missing blobs are ignored (may be anything finite).
        present: ``[3]`` (or ``[..., 1, K]``) bool, which blobs were found.
        sigma_d_mm: sigma_d (mm).
        depth_weight: weight of the squared depth (z) difference, in (0, 1].
    Returns:
        ``[N]`` (or ``[..., N]``); exactly 0 where no blob is present.

    >>> f = torch.tensor([[[0.0, 0, 0], [10.0, 0, 0], [0.0, 0, 0]]])
    >>> c = torch.zeros(3, 3)
    >>> log_p_distance_missing(f, c, torch.tensor([True, True, False]), sigma_d_mm=10.0)
    tensor([-0.2500])
    """
    if model_points_mm.shape[-1] != 3 or model_points_mm.dim() < 3:
        raise ValueError(f"model_points_mm must have shape [N, K, 3], got {tuple(model_points_mm.shape)}")
    present = present.to(torch.bool)
    # Eq. 7: d_i(s, c_i) = |f_i(s) - c_i|^2 where c_i is present, 0 otherwise
    diff_sq = (model_points_mm - blob_positions_mm).square()  # [..., N, K, 3]
    if depth_weight == 1.0:
        d = diff_sq.sum(-1)  # [..., N, K]
    else:
        d = diff_sq[..., 0] + diff_sq[..., 1] + depth_weight * diff_sq[..., 2]
    d = torch.where(present, d, torch.zeros((), dtype=d.dtype, device=d.device))
    # Eq. 8: sum_i g(c_i), the number of present blobs (at least 1, so no blob gives 0 / 1 = 0)
    count = present.sum(-1).clamp(min=1).to(d.dtype)
    # Eq. 9: -1 / (2 sigma_d^2) * sum_i d_i / sum_i g(c_i)
    return d.sum(-1) / count * (-0.5 / sigma_d_mm**2)
