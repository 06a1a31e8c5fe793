"""Where the shirt is: a rough 3D torso position from the stereo shirt masks (for initialising).

Skin-coloured clutter (wood, beige walls, posters) can swallow the face blob, but the shirt is
the one large region of its colour: its largest connected component in each image gives the
torso's image column and its top and bottom rows, and the disparity of the torso column between
the two images gives its depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

__all__ = ["ShirtAnchor", "find_shirt"]


@dataclass(frozen=True)
class ShirtAnchor:
    """The shirt's torso in the left camera frame (mm): its centre column at the top and bottom
    rows of the shirt region, at the depth of the shirt's front surface."""

    top_mm: torch.Tensor
    """``[3]`` point at the top of the shirt region (about the shoulders)."""
    bottom_mm: torch.Tensor
    """``[3]`` point at the bottom of the shirt region (about the pelvis)."""
    depth_mm: float


def _torso_column(mask: np.ndarray, min_area: int):
    """Largest component of a binary mask -> (centre column of its middle rows, top, bottom)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < min_area:
        return None
    top = stats[k, cv2.CC_STAT_TOP]
    bottom = top + stats[k, cv2.CC_STAT_HEIGHT] - 1
    lo, hi = top + (bottom - top) // 3, bottom  # below the shoulders: the torso, not the arms
    ys, xs = np.nonzero(labels[lo:hi + 1] == k)
    # the median column of the torso rows; arms held out move the mean, not the median much
    return float(np.median(xs)), float(top), float(bottom)


def find_shirt(shirt: torch.Tensor, rig, min_area_px: int = 200) -> ShirtAnchor | None:
    """``shirt [2, 1, H, W]`` masks (left, right) -> ``ShirtAnchor`` or None when not found."""
    masks = (shirt[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    found = [_torso_column(m, min_area_px) for m in masks]
    if any(f is None for f in found):
        return None
    (ul, tl, bl), (ur, tr, br) = found
    rig64 = rig.to(dtype=torch.float64)
    left = torch.tensor([[ul, tl], [ul, bl]], dtype=torch.float64)
    right = torch.tensor([[ur, tr], [ur, br]], dtype=torch.float64)
    X = rig64.triangulate(left, right)  # [2, 3]
    depth = float(X[:, 2].mean())
    if not np.isfinite(depth) or depth <= 0:
        return None
    return ShirtAnchor(X[0].float(), X[1].float(), depth)
