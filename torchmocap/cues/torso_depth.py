"""The torso depth cue: the model torso's depth against the shirt region's, as triangulated.

``blobs.shirt_depth.measure_shirt_depth`` measures the centre of the shirt region's lower-torso
band from the disparity of its silhouette, row by row; ``log_p_torso_depth`` compares a model
point (the tracker gives the torso axis point at the band's mid-height) with the measured depth,
with a sigma in pixels of disparity turned into mm at the measured depth
(``ShirtDepth.mm_per_px``). Pure torch.
"""

from __future__ import annotations

import torch

__all__ = ["log_p_torso_depth"]


def log_p_torso_depth(model_depth_mm: torch.Tensor, measured_depth_mm, sigma_mm) -> torch.Tensor:
    """The torso depth cue: ``-1/2 ((z_model - z_measured) / sigma)^2``.

    Args:
        model_depth_mm: ``[N]`` the model's torso point depth per particle (mm).
        measured_depth_mm, sigma_mm: floats, or tensors broadcastable to ``[N]`` (one
            measurement per row of particles); ``sigma_mm`` > 0.
    Returns:
        ``[N]`` log-likelihoods.
    """
    r = (model_depth_mm - measured_depth_mm) / sigma_mm
    return -0.5 * r * r
