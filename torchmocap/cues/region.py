"""Region cue (Eq. 3 of the paper) and the interior samples of projected body parts.

Conventions as in ``edge.py``: pixels (u, v) with centres at integers, points ``[N, C, R, 2]``,
log-likelihoods ``[N]`` up to a constant. Region samples outside the image read 0 (no shirt
there), i.e. they count against the particle; mark them invalid to ignore them instead.
"""

from __future__ import annotations

import torch

from torchmocap.cues.edge import masked_mean, sample_map

__all__ = ["region_samples", "log_p_region"]


def region_samples(
    axis_a_uv: torch.Tensor,
    axis_b_uv: torch.Tensor,
    half_width_px: torch.Tensor,
    n_along: int,
    n_across: int,
) -> torch.Tensor:
    """Fill each projected body part, a quad around its 2-D axis, with a regular grid of samples.

    Part j is the rectangle with centre line a_j -> b_j and half width w_j: the samples are
    a + s (b - a) + t w n with n the unit normal of the axis, s at the centres of ``n_along``
    equal bins of [0, 1] and t at the centres of ``n_across`` equal bins of [-1, 1]. A
    degenerate axis (a = b) collapses its samples onto a (no NaN).

    Args:
        axis_a_uv: ``[N, C, J, 2]`` pixels, one end of each part's projected axis.
        axis_b_uv: ``[N, C, J, 2]`` pixels, the other end.
        half_width_px: ``[N, C, J]`` half width of each projected part (pixels).
        n_along, n_across: samples along and across each part (>= 1).
    Returns:
        ``[N, C, J * n_along * n_across, 2]`` pixels, part-major (the samples of part j are the
        j-th block of n_along * n_across), within a part along-major.

    >>> a = torch.zeros(1, 1, 1, 2); b = torch.tensor([[[[4.0, 0.0]]]])
    >>> region_samples(a, b, torch.ones(1, 1, 1), n_along=2, n_across=2)[0, 0]
    tensor([[ 1.0000, -0.5000],
            [ 1.0000,  0.5000],
            [ 3.0000, -0.5000],
            [ 3.0000,  0.5000]])
    """
    if axis_a_uv.shape != axis_b_uv.shape or axis_a_uv.shape[-1] != 2:
        raise ValueError(
            f"axis_a_uv and axis_b_uv must share a shape [N, C, J, 2], got "
            f"{tuple(axis_a_uv.shape)} and {tuple(axis_b_uv.shape)}"
        )
    if half_width_px.shape != axis_a_uv.shape[:-1]:
        raise ValueError(f"half_width_px must have shape {tuple(axis_a_uv.shape[:-1])}, got {tuple(half_width_px.shape)}")
    if n_along < 1 or n_across < 1:
        raise ValueError(f"n_along and n_across must be >= 1, got {n_along}, {n_across}")
    dtype, device = axis_a_uv.dtype, axis_a_uv.device
    s = (torch.arange(n_along, dtype=dtype, device=device) + 0.5) / n_along  # [A] in (0, 1)
    t = (2.0 * torch.arange(n_across, dtype=dtype, device=device) + 1.0) / n_across - 1.0  # [B] in (-1, 1)
    axis = axis_b_uv - axis_a_uv  # [N, C, J, 2]
    length = torch.linalg.vector_norm(axis, dim=-1, keepdim=True)
    unit = axis / length.clamp(min=1e-12)
    normal = torch.stack((-unit[..., 1], unit[..., 0]), dim=-1)  # [N, C, J, 2]
    across = normal * half_width_px.unsqueeze(-1)  # [N, C, J, 2]
    pts = (
        axis_a_uv[..., None, None, :]
        + s[:, None, None] * axis[..., None, None, :]
        + t[None, :, None] * across[..., None, None, :]
    )  # [N, C, J, A, B, 2]
    return pts.reshape(*axis_a_uv.shape[:-2], -1, 2)


def log_p_region(
    shirt_mask: torch.Tensor,
    region_uv: torch.Tensor,
    region_valid: torch.Tensor | None,
    sigma_r: float,
    mode: str = "bilinear",
    per_camera: bool = True,
) -> torch.Tensor:
    """Eq. 3: region cue on the foreground (shirt) segmentation.

    log p_r(z|s) = -1 / (2 sigma_r^2 M_r) * sum_m (1 - r_m)^2, with r_m the mask value at the
    m-th sample inside the projected body-part regions (see ``region_samples``).

    Args:
        shirt_mask: ``[C, 1, H, W]`` foreground mask, 1 = shirt, 0 = background.
        region_uv: ``[N, C, R, 2]`` interior sample pixels.
        region_valid: ``[N, C, R]`` bool (None: all valid).
        sigma_r: sigma_r (unitless).
        mode: "bilinear" or "nearest" reads of the mask.
        per_camera: per-camera normalisation and product (see ``edge.py``).
    Returns:
        ``[N]`` log-likelihoods (<= 0 for a mask in [0, 1]); a camera without valid samples
        counts as r = 0 everywhere.
    """
    r = sample_map(shirt_mask, region_uv, mode)
    # Eq. 3: (1 - r_m)^2 summed over the valid samples, divided by M_r
    mean_sq = masked_mean((1.0 - r).square(), region_valid, per_camera, empty_value=1.0)
    return mean_sq * (-0.5 / sigma_r**2)
