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

from torchmocap.blobs.components import component_stats
from torchmocap.blobs.host_rig import HostRig
from torchmocap.blobs.observation import BlobObservation

__all__ = ["local_blobs"]


def _component_near(mask: np.ndarray, centre, half: int, max_area: float, min_area: float = 0.0,
                    whole_labels: np.ndarray | None = None):
    """The skin component nearest ``centre`` in a window, or None (also when that component is
    smaller than ``min_area`` or larger than ``max_area``).

    Args:
        whole_labels: ``[H, W]`` component labels of the whole mask, to say which whole
            component the window's one is part of.
    Returns:
        ``(centroid_px [2], area_px, rows, whole_label)`` with ``rows = (v [R], u_first [R],
        u_last [R])``: the image rows the component covers (within the window) and its first
        and last pixel column in each; ``whole_label`` its label in ``whole_labels`` (None
        without them).
    """
    H, W = mask.shape
    cu, cv_ = int(round(centre[0])), int(round(centre[1]))
    x0, x1 = max(0, cu - half), min(W, cu + half + 1)
    y0, y1 = max(0, cv_ - half), min(H, cv_ + half + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    crop = mask[y0:y1, x0:x1]
    n, labels, stats, cents = component_stats(crop, 8)
    if n < 2:
        return None
    ys, xs = np.nonzero(labels)  # the window's skin pixels, in row-major order
    d2 = (xs + x0 - centre[0]) ** 2 + (ys + y0 - centre[1]) ** 2
    i = int(np.argmin(d2))  # the first nearest, as over the whole window
    if not np.isfinite(d2[i]) or d2[i] > half * half:
        return None
    k = int(labels[ys[i], xs[i]])
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area > max_area or area < min_area:  # merged with skin-coloured background, or a fragment
        return None
    # every row of a connected component's bounding box holds some of it
    left, top, w, h = (int(stats[k, j]) for j in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                  cv2.CC_STAT_HEIGHT))
    covered = labels[top:top + h, left:left + w] == k
    v = np.arange(top, top + h)
    u_first = covered.argmax(1) + left
    u_last = left + w - 1 - covered[:, ::-1].argmax(1)
    whole = None if whole_labels is None else int(whole_labels[y0 + ys[i], x0 + xs[i]])
    return cents[k] + np.array([x0, y0]), area, (v + y0, u_first + x0, u_last + x0), whole


def _touches_border(rows, size) -> bool:
    """Whether a component's ``rows = (v, u_first, u_last)`` reach the edge of an image of
    ``size = (H, W)``."""
    v, u_first, u_last = rows
    H, W = size
    return bool(v.min() == 0 or v.max() == H - 1 or u_first.min() == 0 or u_last.max() == W - 1)


def row_edge_disparity(rows_left, rows_right, dv: int, inlier_px: float = 1.5, min_rows: int = 3):
    """The horizontal shift ``u_left - u_right`` of one blob between the two images, from the
    first and last column of each of its rows, robust to a part the blob has in one image only.

    A hand, or a skin-coloured rim line, that touches the face in one image and not in the
    other drags that image's centroid by pixels (~150 mm of depth per pixel at 2.5 m with a
    110 mm baseline); it changes the row ends of only the rows it touches. The shift is the
    mean of the row-end differences within ``inlier_px`` of their median, if they are at least
    half of them.

    Args:
        rows_left, rows_right: ``(v [R], u_first [R], u_last [R])`` of the blob in each image
            (``_component_near``).
        dv: the vertical offset ``v_right - v_left`` of the blob (px, whole), from the rig.
        inlier_px: row-end differences farther than this from the median are dropped.
        min_rows: fewer rows in common give None (as does no majority of inliers).
    Returns:
        float px, or None.
    """
    v_l, first_l, last_l = rows_left
    v_r, first_r, last_r = rows_right
    _, i_l, i_r = np.intersect1d(v_l, v_r - dv, return_indices=True)
    if len(i_l) < min_rows:
        return None
    d = np.concatenate((first_l[i_l] - first_r[i_r], last_l[i_l] - last_r[i_r])).astype(np.float64)
    keep = np.abs(d - np.median(d)) <= inlier_px
    if 2 * int(keep.sum()) < len(d):  # no majority shift (the median of a two-valued set)
        return None
    return float(d[keep].mean())


def _triangulation_pair(found, dv: float, row_edges: bool) -> list:
    """The left and right pixel to triangulate one blob from: its two centroids, or (with
    ``row_edges`` and a majority shift) the centroid of the smaller of its two components and
    the row-end disparity (``row_edge_disparity``; ``dv`` = v_right - v_left, px)."""
    shift = row_edge_disparity(found[0][2], found[1][2], int(round(dv))) if row_edges else None
    if shift is None:
        return [found[0][0], found[1][0]]
    left_minus_right = np.array([shift, -dv])
    if found[0][1] <= found[1][1]:
        return [found[0][0], found[0][0] - left_minus_right]
    return [found[1][0] + left_minus_right, found[1][0]]


def local_blobs(skin: torch.Tensor, rig, predicted_mm: torch.Tensor, radii_mm, active=None,
                max_epipolar_px: float = 4.0, window_factor: float = 2.5, area_factor: float = 2.5,
                min_area_factor: float = 0.25, row_edges: bool = True,
                hand_area_ratio: float = 1.6, hands_off_face: bool = True,
                one_hand_per_blob: bool = True, drop_border_blobs: bool = True,
                host_rig: HostRig | None = None) -> BlobObservation:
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
        row_edges: triangulate with the disparity of ``row_edge_disparity`` from the centroid
            in the image where the blob is smaller (the other image's blob may have merged with
            something); False: the two centroids.
        hand_area_ratio: a hand blob this many times larger in one image than in the other has
            merged there with something larger (the face it passes in front of): missing. The
            row ends cannot mend that case (most of the merged blob's rows are the face's); the
            face's own merges with a hand are what they mend.
        hands_off_face: a hand whose blob is part of the face's whole skin component in
            either image is missing: its window (around a prediction that lags behind a fast
            hand, or sits on the face) found the face, or a hand merged with it.
        one_hand_per_blob: when both hands end on one whole component in either image (the
            hands overlap in a side view, the nearer hides the other), only the hand whose
            prediction is nearer the blob (left image) keeps it; the other is missing.
        drop_border_blobs: a blob that touches the image border in either image (within its
            search window; ``BlobConfig.drop_border_blobs``) is missing: the part outside moves
            its centroid and row ends, hence its depth (a hand at the left edge of the left
            image is half outside the right one: 600 mm off). A larger skin region it has
            merged with may reach the border elsewhere: that one is not the hand's part.
        host_rig: ``HostRig(rig)``, made once by the caller (None: made here).
    Returns:
        ``BlobObservation`` (CPU tensors).
    """
    rig64 = rig.to(device="cpu", dtype=torch.float64) if host_rig is None else host_rig.rig64
    masks = (skin[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    # host-side image work on the two masks (not the particle path): each labelled once, whole
    whole_labels = ([cv2.connectedComponents(m, connectivity=8)[1] for m in masks]
                    if hands_off_face or one_hand_per_blob else [None, None])
    pred = torch.as_tensor(predicted_mm, dtype=torch.float64).cpu()
    uv, z = (t.numpy() for t in rig64.project_with_depth(pred))  # [3, 2, 2], [3, 2]
    focal = float(rig64.left.K[0, 0])
    positions = torch.zeros(3, 3)
    present = torch.zeros(3, dtype=torch.bool)
    centroids = torch.zeros(3, 2, 2)
    areas = torch.zeros(3, 2)
    area_factors = np.broadcast_to(np.asarray(area_factor, dtype=float), (3,))
    found_rows: dict[int, tuple] = {}  # row -> (centroids [2 cameras], areas [2], triangulation pair)
    face_components = (None, None)  # the face's whole component in each image, once found
    hand_components: dict[int, tuple] = {}  # hand row -> (whole components, px from its prediction)
    for k in range(3):  # the three named blobs (host-side image work, not the particle path)
        if (active is not None and not bool(active[k])) or bool((z[k] <= 100).any()):
            continue
        r_px = float(radii_mm[k]) * focal / float(z[k].mean())
        half = max(4, int(round(window_factor * r_px)))
        disc = np.pi * r_px ** 2
        found = [_component_near(masks[c], uv[k, c], half, area_factors[k] * disc, min_area_factor * disc,
                                 whole_labels[c]) for c in range(2)]
        if any(f is None for f in found):
            continue
        if drop_border_blobs and any(_touches_border(f[2], masks.shape[1:]) for f in found):
            continue
        components = (found[0][3], found[1][3])
        if k == 0:
            face_components = components
        else:
            if hands_off_face and any(a == b for a, b in zip(components, face_components)):
                continue
            if max(found[0][1], found[1][1]) > hand_area_ratio * min(found[0][1], found[1][1]):
                continue
            gap = float(np.linalg.norm(found[0][0] - uv[k, 0]))
            other = hand_components.get(3 - k)
            if one_hand_per_blob and other is not None and any(a == b for a, b in zip(components, other[0])):
                if gap >= other[1]:
                    continue  # the other hand, nearer its prediction, keeps the blob
                del found_rows[3 - k]
            hand_components[k] = (components, gap)
        dv = float(uv[k, 1, 1] - uv[k, 0, 1])  # the rig's vertical offset near the prediction
        found_rows[k] = ([found[0][0], found[1][0]], [found[0][1], found[1][1]],
                         _triangulation_pair(found, dv, row_edges))
    if found_rows:  # the epipolar check (on the centroids) and triangulation of all found pairs at once
        host = HostRig(rig64) if host_rig is None else host_rig
        rows = list(found_rows)
        centres = np.asarray([found_rows[k][0] for k in rows], dtype=np.float64)  # [R, 2, 2]
        ok = host.epipolar_distance(centres[:, 0], centres[:, 1]) <= max_epipolar_px
        pairs = np.asarray([found_rows[k][2] for k in rows], dtype=np.float64)
        X = host.triangulate(pairs[:, 0], pairs[:, 1]).astype(np.float32)
        idx = torch.tensor(rows)[torch.from_numpy(ok)]
        positions[idx] = torch.from_numpy(X[ok])
        present[idx] = True
        centroids[idx] = torch.from_numpy(pairs[ok].astype(np.float32))
        areas[idx] = torch.tensor([found_rows[k][1] for k in rows], dtype=torch.float32)[torch.from_numpy(ok)]
    return BlobObservation(positions, present, centroids, areas)
