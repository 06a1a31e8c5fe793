"""Eq. 2 and Eq. 6 on edge points given as ``grid_sample``'s grid (the tracker's fast path).

``body.EdgeGrid`` emits the model's edge points as ``[C, P, N, 2]`` normalised coordinates.
Here the spread gradient map is read there (bilinear, as ``sample_map``) and the validity of
each point (inside the image, ``-0.5 <= u <= W - 0.5`` and the same for v) is read by a second,
nearest-neighbour ``grid_sample`` of a map of ones: 1 inside, 0 outside (zero padding), the same
test as ``SilhouetteEdges``' mask without any elementwise pass over the points (the two
differ only for a point exactly on the border, where rounding decides). Lines behind a
camera sit far outside and count as invalid. The cues then take per-camera sums over the
points, as ``log_p_edge_sad`` / ``log_p_edge_ssd`` with ``masked_mean`` do, and return the
same values (``tests/cues/test_edge_grid.py``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .config import SAMPLE_MODES

__all__ = ["read_edge_grid", "log_p_edge_sad_grid", "log_p_edge_ssd_grid"]


def read_edge_grid(maps: torch.Tensor, grid: torch.Tensor, mode: str = "bilinear",
                   ones: torch.Tensor | None = None,
                   inside: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Map values and validity at grid points.

    Args:
        maps: ``[C, 1, H, W]`` one map per camera.
        grid: ``[C, P, N, 2]`` normalised coordinates (align_corners=False).
        mode: "bilinear" or "nearest", for the map values.
        ones: ``[C, 1, H, W]`` ones (optional: saves allocating it every call).
        inside: optional 0-d bool, True when every point is known to be inside the image
            (``EdgeGrid(..., with_inside=True)``): then no validity is read (on the CPU, where
            looking at it costs no device sync).
    Returns:
        ``(values [C, P, N], valid [C, P, N] or None)``; valid is 1.0 inside the image and 0.0
        outside, None when every point is inside; values are 0 outside.
    """
    if maps.dim() != 4 or maps.shape[1] != 1:
        raise ValueError(f"maps must have shape [C, 1, H, W], got {tuple(maps.shape)}")
    if grid.dim() != 4 or grid.shape[-1] != 2 or grid.shape[0] != maps.shape[0]:
        raise ValueError(f"grid must have shape [C, P, N, 2] with C = {maps.shape[0]}, got {tuple(grid.shape)}")
    if mode not in SAMPLE_MODES:
        raise ValueError(f"mode must be one of {SAMPLE_MODES}, got {mode!r}")
    grid = grid.to(maps.dtype)
    if ones is None:
        ones = torch.ones_like(maps)
    values = F.grid_sample(maps, grid, mode=mode, padding_mode="zeros", align_corners=False)[:, 0]
    if inside is not None and grid.device.type == "cpu" and bool(inside):
        return values, None
    valid = F.grid_sample(ones, grid, mode="nearest", padding_mode="zeros", align_corners=False)[:, 0]
    return values, valid


def _per_camera_means(x: torch.Tensor, valid: torch.Tensor | None, per_camera: bool,
                      empty_value: float) -> torch.Tensor:
    """Means of ``x [C, P, N]`` over the valid points (None: all): ``[N]`` summed over the
    cameras when ``per_camera``, else one pooled mean; ``empty_value`` where no point is valid."""
    if valid is None:
        mean = x.mean(1)  # [C, N]
        return mean.sum(0) if per_camera else mean.mean(0)
    total, count = (x * valid).sum(1), valid.sum(1)  # [C, N]
    if not per_camera:
        total, count = total.sum(0), count.sum(0)
    mean = torch.where(count > 0, total / count.clamp(min=1), torch.full((), empty_value, dtype=x.dtype, device=x.device))
    return mean.sum(0) if per_camera else mean


def log_p_edge_sad_grid(g: torch.Tensor, valid: torch.Tensor | None, sigma_g: float, per_camera: bool = True) -> torch.Tensor:
    """Eq. 6 (``log_p_edge_sad``) from ``read_edge_grid``'s ``g, valid [C, P, N]`` (valid None:
    all points valid) -> ``[N]``."""
    C = g.shape[0]
    # Eq. 6: 1 - (1/M_g) sum_m g_m, per camera and summed (or pooled)
    one_minus_mean = (C if per_camera else 1.0) - _per_camera_means(g, valid, per_camera, 0.0)
    return one_minus_mean * (-0.5 / sigma_g**2)


def log_p_edge_ssd_grid(g: torch.Tensor, valid: torch.Tensor | None, sigma_g: float, per_camera: bool = True) -> torch.Tensor:
    """Eq. 2 (``log_p_edge_ssd``) from ``read_edge_grid``'s ``g, valid [C, P, N]`` -> ``[N]``."""
    # Eq. 2: (1 - g_m)^2 summed over the valid points, divided by M_g
    return _per_camera_means((1.0 - g).square(), valid, per_camera, 1.0) * (-0.5 / sigma_g**2)
