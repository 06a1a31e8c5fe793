"""Hands at the ends of bare arms: a skin region shaped like an arm is cut down to its hand.

The paper's subjects wear long sleeves, so each hand is a compact skin blob at the end of a
sleeve. In a short-sleeved shirt the whole forearm (and part of the upper arm) is skin: the
hand's region becomes a long strip that starts at the sleeve. The blob stage then either drops
it (its bounding box is too elongated) or takes its centroid, the middle of the arm, for the
hand, and the model folds its forearm up to put the hand at the elbow.

:func:`split_bare_arms` finds the skin components that are elongated (ratio of their principal
axes at least ``arm_min_elongation``), long (at least ``arm_min_torso_lengths`` of the shirt
region's height: not a hand seen edge-on) and touch the shirt, and keeps of each only its end away
from the shirt: the pixels within ``hand_length_widths`` strip widths of the extreme point along
the principal axis that lies farther from the shirt (:func:`arm_components`). The rest of the
strip is returned as the *bare arm* mask, which counts as part of the body when a blob's
attachment to the shirt is checked (a hand ends a sleeve or a bare arm). Compact components (the
face, a hand out of a long sleeve) and elongated ones that do not touch the shirt (a door frame,
a table edge) are left as they are; the blob filters decide about those.

Both images are labelled in one OpenCV call, side by side with an empty column between them, and
every component statistic is a ``bincount`` over the labelled pixels: no loop over cameras,
components or pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from torchmocap.blobs.components import component_stats

__all__ = ["split_bare_arms", "arm_components"]


def _side_by_side(masks: np.ndarray) -> np.ndarray:
    """``[C, H, W]`` -> ``[H, C * (W + 1) - 1]``: the images in a row, one empty column between
    neighbours (so that no component spans two images)."""
    C, H, W = masks.shape
    gap = np.zeros((C, H, 1), dtype=masks.dtype)
    return np.concatenate(np.concatenate((masks, gap), axis=2), axis=1)[:, :-1]


def _shirt_beyond(near_mask: np.ndarray, cx, cy, ax, ay, t_end, step_px: float, width) -> np.ndarray:
    """``[n]`` how many of three probes just beyond each component's end (``step_px`` past
    ``t_end`` along the axis ``(ax, ay)``, at -1/3, 0, +1/3 of its ``width`` across) fall on the
    shirt (``near_mask``, the shirt dilated by the rim gap)."""
    H, Wr = near_mask.shape
    across = np.array([-1.0, 0.0, 1.0]) / 3.0
    u = (cx + (t_end + step_px) * ax)[:, None] - across[None, :] * (width * ay)[:, None]
    v = (cy + (t_end + step_px) * ay)[:, None] + across[None, :] * (width * ax)[:, None]
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (ui >= 0) & (ui < Wr) & (vi >= 0) & (vi < H)
    hit = np.zeros(ui.shape, dtype=bool)
    hit[inside] = near_mask[vi[inside], ui[inside]] > 0
    return hit.sum(-1)


def _shirt_heights(shirt_row: np.ndarray, C: int, image_width: int) -> np.ndarray:
    """``[C]`` the height (px) of each image's largest shirt component (inf where an image has none)."""
    n, _, stats, _ = component_stats(shirt_row, 8)
    heights = np.full(C, np.inf)
    if n < 2:
        return heights
    area, height = stats[1:, cv2.CC_STAT_AREA], stats[1:, cv2.CC_STAT_HEIGHT]
    camera = stats[1:, cv2.CC_STAT_LEFT] // (image_width + 1)
    order = np.lexsort((-area, camera))  # by camera, the largest first
    cams, first = np.unique(camera[order], return_index=True)
    heights[cams] = height[order[first]]
    return heights


def arm_components(skin: np.ndarray, shirt_masks: np.ndarray, min_elongation: float, hand_length_widths: float,
                   gap_px: int = 3, min_area_px: int = 20, min_torso_lengths: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of a row of skin masks (:func:`_side_by_side`) that are bare arm, not hand.

    A component is arm-shaped when its principal axes' ratio (length over width of the strip of
    the same second moments) is at least ``min_elongation``, its length at least
    ``min_torso_lengths`` times the height of its image's shirt region (its largest component: a
    forearm and hand is about one torso long; a hand out of a long sleeve, seen edge-on, is as
    elongated but under half as long) and some of its pixels lie within ``gap_px`` of the shirt. Of its two extreme points along the major axis the hand's is the one
    whose continuation is not shirt: the sleeve continues a bare arm beyond its proximal end (three
    probes 2 px beyond each end, across the strip, on the shirt within ``gap_px``). Where both ends
    or neither have shirt beyond them (a hand over the torso), the hand's end is the one farther
    from the shirt: the sum of its distance (px) from the centroid of its image's shirt pixels and
    of its distance along the axis from where the strip touches the shirt (the mean axis position
    of its pixels near the shirt).

    Args:
        skin: ``[H, W']`` uint8 {0, 1} skin masks side by side (``W' = C * (W + 1) - 1``).
        shirt_masks: ``[C, H, W]`` uint8 {0, 1} shirt masks of the same images (put side by side
            only when some skin region is elongated).
        min_elongation: see above.
        hand_length_widths: the hand is the last this many strip widths of the arm.
        gap_px: the largest gap (px, Chebyshev) between a strip touching the shirt and the shirt;
            the anti-aliased rim between skin and shirt belongs to neither mask (2-3 px at 320 x 240).
        min_area_px: smaller components are left alone.
        min_torso_lengths: see above.
    Returns:
        ``(v [K], u [K])`` int: the pixels to cut away (row, column of the row of images).
    """
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    n, labels = cv2.connectedComponents(skin, connectivity=8, ltype=cv2.CV_32S)
    if n < 2:
        return none
    uv = cv2.findNonZero(skin).reshape(-1, 2)
    xs, ys = uv[:, 0], uv[:, 1]
    lab = labels[ys, xs]
    area = np.bincount(lab, minlength=n).astype(np.float64)
    area[0] = 1.0  # the background has no pixels in ``lab``; avoids 0 / 0
    cx = np.bincount(lab, weights=xs, minlength=n) / area
    cy = np.bincount(lab, weights=ys, minlength=n) / area
    dx, dy = xs - cx[lab], ys - cy[lab]
    cxx = np.bincount(lab, weights=dx * dx, minlength=n) / area
    cyy = np.bincount(lab, weights=dy * dy, minlength=n) / area
    cxy = np.bincount(lab, weights=dx * dy, minlength=n) / area
    half_gap = np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy ** 2)
    # a strip of l x w whole pixels has variances (l^2 - 1) / 12 and (w^2 - 1) / 12
    length = np.sqrt(12.0 * (0.5 * (cxx + cyy) + half_gap) + 1.0)
    width = np.sqrt(12.0 * np.maximum(0.5 * (cxx + cyy) - half_gap, 0.0) + 1.0)
    elongated = (length >= min_elongation * width) & (area >= min_area_px)
    elongated[0] = False
    if not elongated.any():  # the common case: compact faces and hands only
        return none
    image_width = shirt_masks.shape[2]
    shirt = _side_by_side(shirt_masks)
    image_of = np.minimum(cx // (image_width + 1), shirt_masks.shape[0] - 1).astype(int)  # [n] each component's
    torso_px = _shirt_heights(shirt, shirt_masks.shape[0], image_width)[image_of]
    near_mask = cv2.dilate(shirt, np.ones((2 * gap_px + 1,) * 2, np.uint8))
    near_shirt = near_mask[ys, xs].astype(np.float64)
    touching = np.bincount(lab, weights=near_shirt, minlength=n)
    shaped = elongated & (touching > 0) & (length >= min_torso_lengths * torso_px)
    if not shaped.any():
        return none
    theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    ax, ay = np.cos(theta), np.sin(theta)
    t = dx * ax[lab] + dy * ay[lab]  # px along each component's major axis
    t_min = np.full(n, np.inf)
    t_max = np.full(n, -np.inf)
    np.minimum.at(t_min, lab, t)
    np.maximum.at(t_max, lab, t)
    t_min[0] = t_max[0] = 0.0  # the background label has no pixels
    t_attach = np.bincount(lab, weights=t * near_shirt, minlength=n) / np.maximum(touching, 1.0)
    # each image's shirt centroid, for the components of that image
    C = (skin.shape[1] + 1) // (image_width + 1)
    shirt_uv = cv2.findNonZero(shirt)
    shirt_uv = np.zeros((0, 2), np.int32) if shirt_uv is None else shirt_uv.reshape(-1, 2)
    camera = shirt_uv[:, 0] // (image_width + 1)
    count = np.maximum(np.bincount(camera, minlength=C), 1)
    centre = np.stack((np.bincount(camera, weights=shirt_uv[:, 0], minlength=C),
                       np.bincount(camera, weights=shirt_uv[:, 1], minlength=C)), axis=-1) / count[:, None]
    centre = centre[image_of]  # [n, 2]
    far = [np.hypot(cx + tt * ax - centre[:, 0], cy + tt * ay - centre[:, 1]) + np.abs(tt - t_attach)
           for tt in (t_min, t_max)]  # the two ends' distances from the shirt
    # the sleeve continues the arm: just beyond its proximal end lies shirt, beyond the hand not
    sleeve = [_shirt_beyond(near_mask, cx, cy, ax, ay, tt, sign * 2.0, width)
              for tt, sign in ((t_min, -1.0), (t_max, 1.0))]
    distal_at_max = np.where(sleeve[0] != sleeve[1], sleeve[0] > sleeve[1], far[1] >= far[0])
    reach = np.minimum(hand_length_widths * width, 0.5 * (t_max - t_min))  # never the whole strip
    in_hand = np.where(distal_at_max[lab], t >= (t_max - reach)[lab], t <= (t_min + reach)[lab])
    cut = shaped[lab] & ~in_hand
    return ys[cut].astype(np.int64), xs[cut].astype(np.int64)


def split_bare_arms(skin: torch.Tensor, shirt: torch.Tensor, min_elongation: float = 3.0,
                    hand_length_widths: float = 2.5, gap_px: int = 3, min_area_px: int = 20,
                    min_torso_lengths: float = 0.3) -> tuple[torch.Tensor, torch.Tensor]:
    """The skin masks with each bare arm cut down to its hand (module docstring).

    Args:
        skin: ``[C, 1, H, W]`` skin masks in {0, 1} (any float dtype or bool).
        shirt: ``[C, 1, H, W]`` shirt masks in {0, 1}.
        min_elongation, hand_length_widths, gap_px, min_area_px, min_torso_lengths: see
            :func:`arm_components`.
    Returns:
        ``(hands [C, 1, H, W], bare_arms [C, 1, H, W])``, both float32 {0, 1} on ``skin``'s device:
        the skin without the arms' cut parts, and those parts.
    """
    if skin.shape != shirt.shape or skin.dim() != 4 or skin.shape[1] != 1:
        raise ValueError(f"split_bare_arms: expected skin and shirt masks [C, 1, H, W] of one shape, got "
                         f"{tuple(skin.shape)} and {tuple(shirt.shape)}")
    W = skin.shape[-1]
    skin_np = (skin[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    shirt_np = (shirt[:, 0].detach().cpu().numpy() > 0.5).astype(np.uint8)
    v, u = arm_components(_side_by_side(skin_np), shirt_np, min_elongation, hand_length_widths, gap_px, min_area_px,
                          min_torso_lengths)
    hands = skin.to(torch.float32, copy=True)
    bare = torch.zeros_like(hands)
    if len(v):
        index = (torch.from_numpy(u // (W + 1)).to(skin.device), torch.zeros_like(torch.from_numpy(v)).to(skin.device),
                 torch.from_numpy(v).to(skin.device), torch.from_numpy(u % (W + 1)).to(skin.device))
        hands[index] = 0.0
        bare[index] = 1.0
    return hands, bare
