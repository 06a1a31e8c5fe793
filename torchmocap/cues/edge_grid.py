"""Eq. 2 and Eq. 6 on edge points given as ``grid_sample`` grids (the tracker's fast path).

``body.EdgeGrid`` emits the model's edge points as grids ``[C, P_g, N, 2]`` of normalised
coordinates, one per group of parts. Here the spread gradient map is read there (bilinear, as
``sample_map``) and the validity of each point (inside the image, ``-0.5 <= u <= W - 0.5`` and
the same for v) is read by a second, nearest-neighbour ``grid_sample`` of a map of ones: 1
inside, 0 outside (zero padding), the same test as ``SilhouetteEdges``' mask without any
elementwise pass over the points (the two differ only for a point exactly on the border, where
rounding decides). Points far outside (behind a camera, or the grids' padding) read 0 and
count as invalid. When every point is known to be inside (``GridPoints.inside``, looked at on
the CPU only, where it costs no device sync) no validity is read at all. The cues then use
per-camera sums over the points, as ``log_p_edge_sad`` / ``log_p_edge_ssd`` with
``masked_mean`` do, and return the same values (``tests/cues/test_cue_edge_grid.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from torchmocap.cues.config import SAMPLE_MODES

__all__ = ["EdgeSums", "read_edge_sums", "log_p_edge_sad_grid", "log_p_edge_ssd_grid"]


@dataclass(frozen=True)
class EdgeSums:
    """Per-camera sums over the valid edge points of N particles.

    Attributes:
        total: ``[C, N]`` sum of the map values g.
        total_sq: ``[C, N]`` sum of g^2 (only when asked for, else None).
        count: ``[C, N]`` number of valid points, or a Python int when every point is valid.
    """

    total: torch.Tensor
    total_sq: torch.Tensor | None
    count: torch.Tensor | int


def read_edge_sums(maps: torch.Tensor, grids: list[torch.Tensor], mode: str = "bilinear",
                   ones: torch.Tensor | None = None, inside: torch.Tensor | None = None,
                   num_points: int | None = None, squares: bool = False) -> EdgeSums:
    """Read the maps at every grid's points and sum per camera and particle.

    Args:
        maps: ``[C, 1, H, W]`` one map per camera.
        grids: ``[C, P_g, N, 2]`` normalised coordinates (align_corners=False), one or more.
        mode: "bilinear" or "nearest", for the map values.
        ones: ``[C, 1, H, W]`` ones (optional: saves allocating it every call).
        inside: optional 0-d bool, True when every point is inside the image; then no
            validity is read (CPU only) and the count is ``num_points``.
        num_points: the real points per camera (needed with ``inside``; padding excluded).
        squares: also sum g^2 (Eq. 2).
    Returns:
        ``EdgeSums``.
    """
    if maps.dim() != 4 or maps.shape[1] != 1:
        raise ValueError(f"maps must have shape [C, 1, H, W], got {tuple(maps.shape)}")
    for grid in grids:
        if grid.dim() != 4 or grid.shape[-1] != 2 or grid.shape[0] != maps.shape[0]:
            raise ValueError(f"grids must have shape [C, P, N, 2] with C = {maps.shape[0]}, got {tuple(grid.shape)}")
    if mode not in SAMPLE_MODES:
        raise ValueError(f"mode must be one of {SAMPLE_MODES}, got {mode!r}")
    all_inside = inside is not None and maps.device.type == "cpu" and bool(inside)
    if all_inside and num_points is None:
        raise ValueError("read_edge_sums needs num_points when inside is given")
    if not all_inside and ones is None:
        ones = torch.ones_like(maps)
    total = total_sq = count = None
    for grid in grids:  # one or two groups of parts
        grid = grid.to(maps.dtype)
        g = F.grid_sample(maps, grid, mode=mode, padding_mode="zeros", align_corners=False)[:, 0]  # [C, P_g, N]
        if not all_inside:
            valid = F.grid_sample(ones, grid, mode="nearest", padding_mode="zeros", align_corners=False)[:, 0]
            g = g * valid  # 0 outside already but for the 1-px ring where bilinear reads part of a pixel
            c = valid.sum(1)
            count = c if count is None else count + c
        t = g.sum(1)
        total = t if total is None else total + t
        if squares:
            t2 = (g * g).sum(1)
            total_sq = t2 if total_sq is None else total_sq + t2
    return EdgeSums(total, total_sq, num_points if all_inside else count)


def _means(sums: torch.Tensor, count: torch.Tensor | int, per_camera: bool, empty_value: float) -> torch.Tensor:
    """``[C, N]`` sums over the valid points -> means ``[N]``, summed over the cameras when
    ``per_camera``, else one pooled mean; ``empty_value`` where no point is valid."""
    if isinstance(count, int):
        mean = sums / count if per_camera else sums.sum(0) / (count * sums.shape[0])
        return mean.sum(0) if per_camera else mean
    if not per_camera:
        sums, count = sums.sum(0), count.sum(0)
    mean = torch.where(count > 0, sums / count.clamp(min=1),
                       torch.full((), empty_value, dtype=sums.dtype, device=sums.device))
    return mean.sum(0) if per_camera else mean


def log_p_edge_sad_grid(sums: EdgeSums, sigma_g: float, per_camera: bool = True) -> torch.Tensor:
    """Eq. 6 (``log_p_edge_sad``) from ``read_edge_sums``' sums -> ``[N]``."""
    C = sums.total.shape[0]
    # Eq. 6: 1 - (1/M_g) sum_m g_m, per camera and summed (or pooled)
    one_minus_mean = (C if per_camera else 1.0) - _means(sums.total, sums.count, per_camera, 0.0)
    return one_minus_mean * (-0.5 / sigma_g**2)


def log_p_edge_ssd_grid(sums: EdgeSums, sigma_g: float, per_camera: bool = True) -> torch.Tensor:
    """Eq. 2 (``log_p_edge_ssd``) from ``read_edge_sums(..., squares=True)``' sums -> ``[N]``."""
    if sums.total_sq is None:
        raise ValueError("Eq. 2 needs the sums of squares: read_edge_sums(..., squares=True)")
    # Eq. 2: sum over the valid points of (1 - g)^2 = M - 2 sum g + sum g^2, divided by M
    count = sums.count
    sq = (count - 2 * sums.total + sums.total_sq) if isinstance(count, int) else \
        (count.to(sums.total.dtype) - 2 * sums.total + sums.total_sq)
    return _means(sq, count, per_camera, 1.0) * (-0.5 / sigma_g**2)
