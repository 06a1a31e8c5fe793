"""Where the shirt is: a rough 3D torso position from the stereo shirt masks (for initialising),
and which skin blobs are attached to it.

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

from torchmocap.blobs.components import component_stats

__all__ = ["ShirtAnchor", "attached_to_shirt", "find_shirt", "largest_component", "measure_shirt"]


@dataclass(frozen=True)
class ShirtAnchor:
    """The shirt's torso in the left camera frame (mm): its centre column at the top and bottom
    rows of the shirt region, at the depth of the shirt's front surface."""

    top_mm: torch.Tensor
    """``[3]`` point at the top of the shirt region (about the shoulders)."""
    bottom_mm: torch.Tensor
    """``[3]`` point at the bottom of the shirt region (about the pelvis)."""
    depth_mm: float
    """Mean depth of the two points; negative when the regions triangulate behind the cameras
    (``measure_shirt`` only: left and right images swapped)."""
    width_mm: float = float("nan")
    """Width of the left image's region (its bounding box) at ``depth_mm``."""
    rows_px: tuple = ()
    """``(top left, top right, bottom left, bottom right)`` image rows of the two regions."""
    disparity_px: float = float("nan")
    """Left minus right image column of the torso (mean of top and bottom)."""


def largest_component(mask: np.ndarray, min_area_px: int) -> tuple[np.ndarray, int, np.ndarray] | None:
    """``[H, W]`` uint8 mask -> ``(labels [H, W], k, stats [n, 5])`` of its 8-connected components
    (``blobs.components.component_stats``) with ``k`` the largest one's label, or None when there
    is none of at least ``min_area_px`` pixels."""
    n, labels, stats, _ = component_stats(mask, connectivity=8)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < min_area_px:
        return None
    return labels, k, stats


def _torso_column(mask: np.ndarray, min_area: int):
    """Largest component of a binary mask -> (centre column of its middle rows, top, bottom,
    bounding-box width in pixels)."""
    found = largest_component(mask, min_area)
    if found is None:
        return None
    labels, k, stats = found
    top = stats[k, cv2.CC_STAT_TOP]
    bottom = top + stats[k, cv2.CC_STAT_HEIGHT] - 1
    lo, hi = top + (bottom - top) // 3, bottom  # below the shoulders: the torso, not the arms
    ys, xs = np.nonzero(labels[lo:hi + 1] == k)
    # the median column of the torso rows; arms held out move the mean, not the median much
    return float(np.median(xs)), float(top), float(bottom), float(stats[k, cv2.CC_STAT_WIDTH])


def measure_shirt(shirt: torch.Tensor, rig, min_area_px: int = 200) -> ShirtAnchor | None:
    """``shirt [2, 1, H, W]`` masks (left, right) -> the shirt region's ``ShirtAnchor`` as
    triangulated, its depth signed (negative: behind the cameras), or None when either image
    has no region of ``min_area_px`` pixels."""
    masks = (shirt[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    found = [_torso_column(m, min_area_px) for m in masks]
    if any(f is None for f in found):
        return None
    (ul, tl, bl, wl), (ur, tr, br, _) = found
    rig64 = rig.to(dtype=torch.float64)
    left = torch.tensor([[ul, tl], [ul, bl]], dtype=torch.float64)
    right = torch.tensor([[ur, tr], [ur, br]], dtype=torch.float64)
    X = rig64.triangulate(left, right)  # [2, 3]
    depth = float(X[:, 2].mean())
    if not np.isfinite(depth):
        return None
    width_mm = wl * abs(depth) / float(rig64.left.K[0, 0])
    return ShirtAnchor(X[0].float(), X[1].float(), depth, width_mm, (tl, tr, bl, br), ul - ur)


def find_shirt(shirt: torch.Tensor, rig, min_area_px: int = 200) -> ShirtAnchor | None:
    """``shirt [2, 1, H, W]`` masks (left, right) -> ``ShirtAnchor`` or None when not found (or
    when it triangulates behind the cameras)."""
    anchor = measure_shirt(shirt, rig, min_area_px)
    return anchor if anchor is not None and anchor.depth_mm > 0 else None


_CHAMFER_AXIAL = 0.955
"""The axial step of OpenCV's 3 x 3 ``DIST_L2`` chamfer distance (the diagonal one, 1.3693, is
longer): a pixel ``n`` rows or columns away is at least ``0.955 n`` away."""


def _distance_within(not_shirt: np.ndarray, u: int, v: int, limit_px: float) -> float:
    """``cv2.distanceTransform(not_shirt, DIST_L2, 3)`` at pixel ``(u, v)`` where it is at most
    ``limit_px``; a larger value (the window's, or inf) where it is not.

    The transform runs on a window of the mask that holds every pixel within ``limit_px`` of
    ``(u, v)`` in the chamfer metric (Chebyshev radius ``limit_px / 0.955``, plus a margin); its
    shortest paths to those pixels stay inside their bounding box, hence inside the window, so
    the value there is the whole image's.
    """
    H, W = not_shirt.shape
    half = int(limit_px / _CHAMFER_AXIAL) + 2 if np.isfinite(limit_px) else max(H, W)
    u0, v0 = max(0, u - half), max(0, v - half)
    window = not_shirt[v0:min(H, v + half + 1), u0:min(W, u + half + 1)]
    if window.all():
        return float("inf")  # no shirt pixel near enough
    return float(cv2.distanceTransform(window, cv2.DIST_L2, 3)[v - v0, u - u0])


def attached_to_shirt(blobs, shirt: torch.Tensor, radii_mm, focal_px: float, factor: float = 2.5,
                      margin_px: float = 2.0):
    """Keep only the blobs that touch the shirt in both images.

    A hand ends a sleeve and the face sits on the collar (its blob includes the neck), so a
    real blob's centroid is within about two of its radii of a shirt pixel; a skin-coloured
    ball, poster or wooden panel away from the person is not, even where it is hand-sized and
    round.

    Args:
        blobs: ``BlobObservation`` (rows face, left hand, right hand).
        shirt: ``[C, 1, H, W]`` shirt masks in {0, 1}.
        radii_mm: three radii (mm) of the skin regions (head, hand, hand).
        focal_px: focal length (px) that projects the radii at the blobs' depths.
        factor, margin_px: a blob is attached when the distance (px) from its centroid to the
            nearest shirt pixel is at most ``factor`` projected radii plus ``margin_px``.
    Returns:
        the observation with the detached blobs marked missing (the paper's c = 0).
    """
    if not bool(blobs.present.any()):
        return blobs
    not_shirt = (shirt[:, 0].detach().cpu().numpy() <= 0.5).astype(np.uint8)
    C, H, W = not_shirt.shape
    uv = blobs.centroids_px.round().long()  # [3, C, 2]
    u, v = uv[..., 0].clamp(0, W - 1).numpy(), uv[..., 1].clamp(0, H - 1).numpy()
    depth = blobs.positions_mm[:, 2].clamp(min=100.0)
    limit = factor * torch.as_tensor(radii_mm, dtype=torch.float32) * focal_px / depth + margin_px  # [3]
    present, limit_px = blobs.present.numpy(), limit.numpy()
    gap = np.full((3, C), np.inf, dtype=np.float32)  # [3, C] px to the nearest shirt pixel (present rows)
    for k, c in np.ndindex(3, C):  # at most six small windows (host-side, per frame)
        if present[k]:
            gap[k, c] = _distance_within(not_shirt[c], int(u[k, c]), int(v[k, c]), float(limit_px[k]))
    keep = blobs.present & (torch.from_numpy(gap) <= limit[:, None]).all(-1)
    if bool((keep == blobs.present).all()):
        return blobs
    return blobs.only(keep)
