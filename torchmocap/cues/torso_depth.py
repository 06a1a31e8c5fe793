"""The torso depth cue: the model torso's depth against the shirt region's, as triangulated.

``blobs.shirt_depth.measure_shirt_depth`` measures the centre of the shirt region's lower-torso
band from the disparity of its silhouette, row by row; ``log_p_torso_depth`` compares a model
point (the tracker gives the torso axis point at the band's mid-height) with the measured depth,
with a sigma in pixels of disparity turned into mm at the measured depth
(``ShirtDepth.mm_per_px``). Pure torch.
"""

from __future__ import annotations

import math

import torch

__all__ = ["log_p_torso_depth"]


def log_p_torso_depth(model_depth_mm: torch.Tensor, measured_depth_mm, sigma_mm,
                      outlier_nats: float = 0.0) -> torch.Tensor:
    """The torso depth cue: ``-1/2 r^2`` with ``r = (z_model - z_measured) / sigma``; with
    ``outlier_nats`` c > 0, the Gaussian mixed with a floor for a measurement that is not the
    torso's (a shirt region merged with clutter of its colour): ``log((e^(-r^2/2) + e^-c) /
    (1 + e^-c))``, 0 at r = 0 and never below -c - log(1 + e^-c), so one wrong band costs a pose
    at most about c nats.

    Args:
        model_depth_mm: ``[N]`` the model's torso point depth per particle (mm).
        measured_depth_mm, sigma_mm: floats, or tensors broadcastable to ``[N]`` (one
            measurement per row of particles); ``sigma_mm`` > 0.
        outlier_nats: c (0: the plain Gaussian).
    Returns:
        ``[N]`` log-likelihoods.
    """
    r = (model_depth_mm - measured_depth_mm) / sigma_mm
    if outlier_nats <= 0:
        return -0.5 * r * r
    floor = torch.full_like(r, -float(outlier_nats))
    return torch.logaddexp(-0.5 * r * r, floor) - math.log1p(math.exp(-float(outlier_nats)))
