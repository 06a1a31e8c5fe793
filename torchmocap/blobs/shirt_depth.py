"""Where the torso is in depth: the stereo disparity of the whole shirt region's silhouette, row by row.

The edge cue holds the torso's depth only through the disparity of a few hundred edge points
read off a spread gradient map, and the silhouette of a body whose shape is not the model's
(wider shoulders, a deeper chest) moves the edge optimum in depth: at 2.4 m one pixel of
disparity is ~170 mm (the paper's 110 mm baseline). The shirt region says more: in every image
row of its lower torso the region's run through the torso column has a left and a right end,
and each end is the same occluding contour seen by both cameras. ``measure_shirt_depth``
matches those runs between the two masks along the epipolar lines (the right image's row of
each left row found by projecting it at a coarse depth, so the rig's distortion and its small
vertical offset are handled), triangulates both ends of every row (``StereoRig.triangulate``,
float64, distortion included) and takes the interquartile mean of the rows' midpoints (with
``mode_window_px``, of the rows whose two ends agree: ``modal_ends``, the ends in the disparity
window that holds the most; clutter of the shirt's colour touching the region in one image
moves a row's end there): the centre of the torso's
cross-section at the band's mid-height, whatever the cross-section's width and depth (the two
ends of a row of a symmetric cross-section lie at its centre's depth on average, for any turn
of the torso; a few mm in front of it for the perspective, ~b^2 / z).
Dozens of rows and both ends in each make the mean sub-pixel where one edge is one pixel.

The tracker's root proposal moves particles onto the measured centre, and the torso depth cue
(``cues.torso_depth.log_p_torso_depth``) compares a model point with its depth. Host-side per
frame: the largest component of each mask (``shirt.largest_component``), then a few vectorised
numpy steps over the band's rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchmocap.blobs.host_rig import HostRig
from torchmocap.blobs.shirt import largest_component

__all__ = ["ShirtDepth", "measure_shirt_depth", "modal_ends", "row_runs"]


@dataclass(frozen=True)
class ShirtDepth:
    """The shirt region's lower-torso band as triangulated, in the left camera frame (mm)."""

    centre_mm: torch.Tensor
    """``[3]`` float32: the interquartile mean (per coordinate) of the band rows' midpoints,
    about the centre of the torso's cross-section at the band's mid-height."""
    depth_mm: float
    """``centre_mm``'s depth (z)."""
    mm_per_px: float
    """Depth change per pixel of disparity at ``depth_mm``: z^2 / (f B)."""
    rows: int
    """Rows of the band matched in both images (each gives two contour points)."""
    spread_px: float
    """Robust standard deviation of the rows' depths, in pixels of disparity (IQR / 1.349)."""
    bottom_in_view: bool
    """Whether the region's bottom row (the hem) is above the image's last row."""


def row_runs(mask: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The run of ``mask`` pixels through column ``cols[i]`` in row ``rows[i]``, for every i.

    Args:
        mask: ``[H, W]`` bool.
        rows, cols: ``[M]`` integer pixel rows and columns (inside the image).
    Returns:
        ``(first [M], last [M], ok [M])``: the run's first and last pixel columns, and whether
        the pixel at ``(rows, cols)`` is set and the run touches neither image side (its ends
        are then the region's own edges, not the image border).
    """
    H, W = mask.shape
    line = mask[rows]  # [M, W]
    idx = np.arange(W)[None, :]
    off_before = np.where(~line & (idx <= cols[:, None]), idx, -1).max(1)  # last unset pixel <= col
    off_after = np.where(~line & (idx >= cols[:, None]), idx, W).min(1)  # first unset pixel >= col
    first, last = off_before + 1, off_after - 1
    ok = line[np.arange(len(rows)), cols] & (first > 0) & (last < W - 1)
    return first, last, ok


def _interquartile_mean(x: torch.Tensor) -> torch.Tensor:
    """``[M, K]`` -> ``[K]``: per column, the mean of the values between the 25 % and 75 % quantiles."""
    lo, hi = torch.quantile(x, 0.25, dim=0), torch.quantile(x, 0.75, dim=0)
    keep = (x >= lo) & (x <= hi)
    return (x * keep).sum(0) / keep.sum(0).clamp(min=1)


def modal_ends(end_depth_mm: torch.Tensor, focal_baseline_px_mm: float, window_px: float) -> torch.Tensor:
    """The contour ends in the modal disparity window.

    Where clutter of the shirt's colour touches the region in one image, or a sleeve joins it in
    one image and not the other, a row's run ends there in that image, and that end triangulates
    metres off; the ends of the true contour agree with each other (within the cross-section's
    depth, under a pixel of disparity beyond 2 m). So the window of ``window_px`` disparity that
    holds the most ends is the torso's; of windows that hold as many, the nearest (clutter that
    touches the person's silhouette is behind the person).

    Args:
        end_depth_mm: ``[2, M]`` (M >= 1) the depth of each row's first and last run end, > 0.
        focal_baseline_px_mm: f B: disparity (px) = f B / depth (mm).
        window_px: the window's width in pixels of disparity.
    Returns:
        ``[2, M]`` bool: the ends inside the window.
    """
    d = focal_baseline_px_mm / end_depth_mm  # [2, M] px
    ends = torch.sort(d.flatten()).values
    counts = torch.searchsorted(ends, ends + window_px, right=True) - torch.arange(len(ends))
    lo = ends[len(ends) - 1 - int(torch.argmax(counts.flip(0)))]  # the last of the largest counts
    return (d >= lo) & (d <= lo + window_px)


def measure_shirt_depth(shirt: torch.Tensor, rig, band_mm: float = 250.0, min_area_px: int = 200,
                        min_rows: int = 6, host_rig: HostRig | None = None,
                        mode_window_px: float = 0.0) -> ShirtDepth | None:
    """Triangulate the lower-torso band of the shirt region, row by row.

    Args:
        shirt: ``[2, 1, H, W]`` shirt masks (left, right) in {0, 1}.
        rig: the stereo rig (its distortion is handled by projecting and triangulating with it).
        band_mm: the band's height above the region's bottom row (mm at the coarse depth).
        min_area_px: the smallest region (each image's largest component) measured.
        min_rows: fewer matched rows than this give None.
        host_rig: the same rig's float64 NumPy geometry (``blobs.host_rig.HostRig``: the same
            formulas, without torch's per-call overhead; the tracker keeps one), or None.
        mode_window_px: the width (px of disparity) of the window that holds the most run ends
            (``modal_ends``): the centre is the interquartile mean of the midpoints of the rows
            with both ends inside; where fewer than ``min_rows`` rows have, all rows' with the
            mean depth of the ends inside (one side's contour: a turned torso's is up to ~0.5 px
            off its centre), or all rows' alone where fewer than ``min_rows`` ends are inside.
            0: all rows, the interquartile mean of their midpoints.
    Returns:
        the ``ShirtDepth``, or None when either image has no region, the region triangulates
        behind the cameras, or too few rows match.
    """
    masks = (shirt[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    comps = [largest_component(m, min_area_px) for m in masks]
    if any(c is None for c in comps):
        return None
    (labels_l, k_l, _), (labels_r, k_r, _) = comps
    L, R = labels_l == k_l, labels_r == k_r
    H, W = L.shape
    rig64 = rig.to(dtype=torch.float64) if host_rig is None else host_rig.rig64
    if host_rig is None:
        def triangulate(uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
            return rig64.triangulate(torch.from_numpy(uv_left), torch.from_numpy(uv_right)).numpy()

        def undistort_left(uv: np.ndarray) -> np.ndarray:
            return rig64.left.undistort(torch.from_numpy(uv)).numpy()
    else:
        triangulate, undistort_left = host_rig.triangulate, host_rig.left.undistort
    fx, fy = float(rig64.left.K[0, 0]), float(rig64.left.K[1, 1])
    # coarse depth: the two regions' median columns at their lower rows' middle (as ShirtAnchor)
    coarse = []
    for comp in (L, R):
        ys, xs = np.nonzero(comp)
        lower = ys >= ys.min() + (ys.max() - ys.min()) // 3
        coarse.append((float(np.median(xs[lower])), float(np.median(ys[lower]))))
    X0 = triangulate(np.array(coarse[0], dtype=np.float64), np.array(coarse[1], dtype=np.float64))
    z0 = float(X0[2])
    if not np.isfinite(z0) or z0 <= 0:
        return None
    bottom = int(np.nonzero(L.any(1))[0].max())
    top = int(np.nonzero(L.any(1))[0].min())
    band_px = max(1, int(round(band_mm * fy / z0)))
    rows = np.arange(max(top, bottom - band_px + 1), bottom + 1)
    col = int(round(coarse[0][0]))
    first_l, last_l, ok_l = row_runs(L, rows, np.full(len(rows), col))
    # the right image's row and torso column of every left row: the left pixels projected at z0
    uv_l = np.stack([np.full(len(rows), coarse[0][0]), rows], -1).astype(np.float64)
    ray = np.concatenate((undistort_left(uv_l), np.ones((len(rows), 1))), -1)
    uv_r = rig64.right.project(torch.from_numpy(ray * z0)).numpy()  # [M, 2]
    v_r = uv_r[:, 1]
    r0 = np.floor(v_r).astype(int)
    a = v_r - r0
    inside = (r0 >= 0) & (r0 + 1 <= H - 1)
    r0c = np.clip(r0, 0, H - 2)
    col_r = np.clip(np.round(uv_r[:, 0]).astype(int), 0, W - 1)
    f0, l0, ok0 = row_runs(R, r0c, col_r)
    f1, l1, ok1 = row_runs(R, r0c + 1, col_r)
    ok = ok_l & ok0 & ok1 & inside
    if int(ok.sum()) < min_rows:
        return None
    # run ends as sub-pixel boundaries (half a pixel outside the first and last set pixels); the
    # right image's interpolated between the two rows about the epipolar line
    v = rows[ok].astype(np.float64)
    left_pts = np.stack([np.stack([first_l[ok] - 0.5, v], -1), np.stack([last_l[ok] + 0.5, v], -1)])  # [2, M, 2]
    w = a[ok]
    right_u = np.stack([(1 - w) * f0[ok] + w * f1[ok] - 0.5, (1 - w) * l0[ok] + w * l1[ok] + 0.5])  # [2, M]
    right_pts = np.stack([right_u, np.broadcast_to(v_r[ok], right_u.shape)], -1)
    X = torch.from_numpy(triangulate(left_pts, np.ascontiguousarray(right_pts)))  # [2, M, 3]
    mid = 0.5 * (X[0] + X[1])  # [M, 3]
    ok = torch.isfinite(mid).all(-1) & (mid[:, 2] > 0)
    if mode_window_px > 0:  # a row with an end behind the cameras is no row of the torso
        ok &= (X[..., 2] > 0).all(0)
    X, mid = X[:, ok], mid[ok]
    if mid.shape[0] < min_rows:
        return None
    inside = modal_ends(X[..., 2], fx * rig64.baseline_mm, mode_window_px) if mode_window_px > 0 else None
    agree = None if inside is None else inside.all(0)
    if agree is not None and int(agree.sum()) >= min_rows:  # rows with both ends on the torso
        mid = mid[agree]
    centre = _interquartile_mean(mid)
    if agree is not None and int(agree.sum()) < min_rows and int(inside.sum()) >= min_rows:
        centre[2] = X[..., 2][inside].mean()  # too few such rows: the depth of the ends that agree
    z = float(centre[2])
    mm_per_px = z * z / (fx * rig64.baseline_mm)
    iqr = float(torch.quantile(mid[:, 2], 0.75) - torch.quantile(mid[:, 2], 0.25))
    return ShirtDepth(centre.float(), z, mm_per_px, int(mid.shape[0]), iqr / 1.349 / mm_per_px, bottom < H - 1)
