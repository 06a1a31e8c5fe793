"""Skin blobs searched near where the model says the face and hands are.

The paper finds blobs over the whole image and matches them across the pair; against walls of
wood, beige and posters (skin-like colours) that global search mislabels background regions
as the head or a hand. With a prediction (the tracker's last estimate, or the shirt for the
face at start-up) each blob is looked for only in a window around its predicted projection in
each image: the skin component containing or nearest the predicted pixel is taken, unless it
is much larger than the body part can be (then it has merged with skin-coloured background and
the blob counts as missing, the paper's c = 0). The two centroids must satisfy the epipolar
constraint before they are triangulated.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from .blobs import BlobObservation

__all__ = ["local_blobs"]


def _component_near(mask: np.ndarray, centre, half: int, max_area: float, min_area: float = 0.0):
    """Centroid and area of the skin component nearest ``centre`` in a window, or None (also
    when that component is smaller than ``min_area`` or larger than ``max_area``)."""
    H, W = mask.shape
    cu, cv_ = int(round(centre[0])), int(round(centre[1]))
    x0, x1 = max(0, cu - half), min(W, cu + half + 1)
    y0, y1 = max(0, cv_ - half), min(H, cv_ + half + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    crop = mask[y0:y1, x0:x1]
    n, labels, stats, cents = cv2.connectedComponentsWithStats(crop, connectivity=8)
    if n < 2:
        return None
    ys, xs = np.mgrid[y0:y1, x0:x1]
    d2 = (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2
    d2 = np.where(labels > 0, d2, np.inf)
    k = int(labels.flat[int(np.argmin(d2))])
    if not np.isfinite(d2.min()) or d2.min() > half * half:
        return None
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area > max_area or area < min_area:  # merged with skin-coloured background, or a fragment
        return None
    return cents[k] + np.array([x0, y0]), area


def local_blobs(skin: torch.Tensor, rig, predicted_mm: torch.Tensor, radii_mm, active=None,
                max_epipolar_px: float = 4.0, window_factor: float = 2.5, area_factor: float = 2.5,
                min_area_factor: float = 0.25) -> BlobObservation:
    """Find the face and hand blobs near their predictions.

    Args:
        skin: ``[2, 1, H, W]`` skin masks (left, right).
        rig: the stereo rig.
        predicted_mm: ``[3, 3]`` predicted face, left hand, right hand (mm, left camera frame).
        radii_mm: three radii (mm) of the skin regions (head, hand, hand).
        active: ``[3]`` bool, which rows to search (others are missing); None = all.
        window_factor: half window = this times the projected radius.
        area_factor: a component larger than this times the projected disc is background; a
            float or one per row (the face blob includes the neck).
        min_area_factor: a component smaller than this times the projected disc is a fragment
            (the anti-aliased rim of a skin-coloured poster, noise), not a face or hand.
    Returns:
        ``BlobObservation`` (CPU tensors).
    """
    rig64 = rig.to(dtype=torch.float64)
    masks = (skin[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    pred = torch.as_tensor(predicted_mm, dtype=torch.float64).cpu()
    uv, z = rig64.project_with_depth(pred)  # [3, 2, 2], [3, 2]
    focal = float(rig64.left.K[0, 0])
    positions = torch.zeros(3, 3)
    present = torch.zeros(3, dtype=torch.bool)
    centroids = torch.zeros(3, 2, 2)
    areas = torch.zeros(3, 2)
    area_factors = np.broadcast_to(np.asarray(area_factor, dtype=float), (3,))
    rows, found_px, found_areas = [], [], []
    for k in range(3):  # the three named blobs (host-side image work, not the particle path)
        if (active is not None and not bool(active[k])) or bool((z[k] <= 100).any()):
            continue
        r_px = float(radii_mm[k]) * focal / float(z[k].mean())
        half = max(4, int(round(window_factor * r_px)))
        disc = np.pi * r_px ** 2
        found = [_component_near(masks[c], uv[k, c].numpy(), half, area_factors[k] * disc, min_area_factor * disc)
                 for c in range(2)]
        if any(f is None for f in found):
            continue
        rows.append(k)
        found_px.append([found[0][0], found[1][0]])
        found_areas.append([found[0][1], found[1][1]])
    if rows:  # the epipolar check and triangulation of all found pairs in one call each
        pairs = torch.tensor(np.asarray(found_px), dtype=torch.float64)  # [R, 2 cameras, 2]
        ok = rig64.epipolar_distance(pairs[:, 0], pairs[:, 1]) <= max_epipolar_px
        X = rig64.triangulate(pairs[:, 0], pairs[:, 1]).float()
        idx = torch.tensor(rows)[ok]
        positions[idx] = X[ok]
        present[idx] = True
        centroids[idx] = pairs[ok].float()
        areas[idx] = torch.tensor(found_areas, dtype=torch.float32)[ok]
    return BlobObservation(positions, present, centroids, areas)
