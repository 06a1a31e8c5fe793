"""Skin blobs: the head and the hands as three natural markers (paper §3.3, §4).

Per frame: connected components of each camera's skin mask -> filter by area and bounding-box
aspect ratio -> match across the stereo pair by epipolar distance, size ratio, aspect ratio and
plausible depth -> triangulate the matched centroids -> label the matches head / left_hand /
right_hand (:mod:`torchmocap.blobs.labelling`). Blobs that cannot be found, matched or labelled
are *missing* (the distance cue then ignores them, paper Eq. 7-9).

The connected components run in OpenCV (uint8, CPU; their statistics by ``blobs.components``),
the epipolar distances and triangulations of all ``[M, N]`` centroid pairs in float64 NumPy at
once (``blobs.host_rig.HostRig``: torch's per-op cost dominates on a few dozen points); matching
and labelling are small vectorised tensor ops over all blob pairs / assignments, with no loop over
pixels.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import torch

from torchmocap.blobs.components import component_stats
from torchmocap.blobs.config import BlobConfig
from torchmocap.blobs.host_rig import HostRig
from torchmocap.blobs.labelling import label_blobs
from torchmocap.blobs.observation import BlobObservation

__all__ = ["Blobs", "MatchedBlobs", "find_blobs", "match_blobs", "matched_blobs", "detect_blobs", "BlobDetector"]


@dataclass(frozen=True)
class Blobs:
    """Skin-coloured regions of one camera image (M regions).

    Attributes:
        centroids_px: ``[M, 2]`` float64 (u, v) centroids (pixel centres at integers).
        areas_px: ``[M]`` float64 areas in pixels.
        boxes_px: ``[M, 4]`` float64 bounding boxes (x, y, w, h) in pixels.
    """

    centroids_px: torch.Tensor
    areas_px: torch.Tensor
    boxes_px: torch.Tensor

    def __len__(self) -> int:
        return int(self.areas_px.shape[0])

    def select(self, index: torch.Tensor) -> "Blobs":
        return Blobs(self.centroids_px[index], self.areas_px[index], self.boxes_px[index])


def _mask_to_uint8(mask) -> np.ndarray:
    """``[H, W]`` or ``[1, H, W]`` float/bool tensor or array -> ``[H, W]`` uint8 {0, 1}."""
    if isinstance(mask, torch.Tensor):
        mask = mask.detach().cpu().numpy()
    mask = np.asarray(mask)
    if mask.ndim == 3 and mask.shape[0] == 1:
        mask = mask[0]
    if mask.ndim != 2:
        raise ValueError(f"expected a mask [H, W] or [1, H, W], got {mask.shape}")
    return np.ascontiguousarray((mask > 0.5) if mask.dtype != np.uint8 else (mask > 0), dtype=np.uint8)


def find_blobs(mask, config: BlobConfig = BlobConfig(), first=None) -> Blobs:
    """Connected skin regions of one image, filtered by area and aspect ratio.

    Args:
        mask: ``[H, W]`` or ``[1, H, W]`` skin mask (float {0, 1}, bool or uint8; tensor or array).
        config: ``min_area_px``, ``max_area_px``, ``max_aspect``, ``connectivity``,
            ``max_candidates`` (the largest regions are kept), ``drop_border_blobs``.
        first: optional ``[H, W]`` or ``[1, H, W]`` mask (like ``mask``): when more regions pass
            the filters than ``max_candidates``, those with a pixel in it are taken first (e.g.
            the regions that touch the body).
    Returns:
        :class:`Blobs`, sorted by decreasing area (with more than ``config.max_candidates``
        regions and ``first``: those with a pixel in ``first`` first, each group by decreasing
        area), at most ``config.max_candidates`` of them.
    """
    m = _mask_to_uint8(mask)
    n, labels, stats, centroids = component_stats(m, config.connectivity)
    stats = torch.from_numpy(stats[1:].astype(np.float64))  # drop the background label 0
    cent = torch.from_numpy(np.ascontiguousarray(centroids[1:], dtype=np.float64))
    area = stats[:, cv2.CC_STAT_AREA]
    w, h = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    aspect = torch.maximum(w, h) / torch.minimum(w, h)
    keep = (area >= config.min_area_px) & (area <= config.max_area_px) & (aspect <= config.max_aspect)
    if config.drop_border_blobs:
        H, W = m.shape
        x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
        keep &= (x > 0) & (y > 0) & (x + w < W) & (y + h < H)
    idx = torch.nonzero(keep).flatten()
    idx = idx[torch.argsort(area[idx], descending=True, stable=True)]
    if first is not None and len(idx) > config.max_candidates:
        touched = np.bincount(labels[_mask_to_uint8(first) > 0], minlength=n)[1:] > 0  # [n - 1]
        idx = idx[torch.argsort(torch.from_numpy(~touched[idx.numpy()]).to(torch.uint8), stable=True)]
    idx = idx[: config.max_candidates]
    return Blobs(cent[idx], area[idx], stats[idx, :4])


@lru_cache(maxsize=None)
def _permutations(n: int) -> torch.Tensor:
    """``[n!, n]`` long: all permutations of ``range(n)``."""
    return torch.tensor(list(itertools.permutations(range(n))), dtype=torch.long).reshape(-1, n)


_UNMATCHED = 10.0  # cost of leaving a blob unmatched; valid pair costs lie in [0, 3]


def match_blobs(left: Blobs, right: Blobs, rig, config: BlobConfig = BlobConfig()):
    """Match left and right blobs one to one and triangulate the matches.

    A pair (i, j) is a candidate when its symmetric epipolar distance is at most
    ``max_epipolar_px``, its area ratio at most ``max_size_ratio``, its bounding-box aspect
    ratio change at most ``max_aspect_ratio_change`` and its triangulated depth within
    ``[min_depth_mm, max_depth_mm]`` in both cameras. Its cost is the sum of those three
    ratios, each normalised to [0, 1] (log scale for the ratios). The matching maximises the
    number of matched pairs first and minimises the total cost second, by brute force over all
    permutations of the padded ``[M, N]`` cost matrix (``M, N <= max_candidates``).

    Args:
        left, right: blobs of the left and right image.
        rig: :class:`torchmocap.geometry.camera.StereoRig`, or its :class:`HostRig`.
        config: the gates above.
    Returns:
        ``(index_left [K] long, index_right [K] long, X_mm [K, 3] float64)``, sorted by
        ``index_left``; ``X_mm`` in the left camera frame.
    """
    M, N = len(left), len(right)
    if M == 0 or N == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty, torch.zeros(0, 3, dtype=torch.float64)
    host = rig if isinstance(rig, HostRig) else HostRig(rig)
    uvl = np.broadcast_to(left.centroids_px.numpy()[:, None, :], (M, N, 2))
    uvr = np.broadcast_to(right.centroids_px.numpy()[None, :, :], (M, N, 2))
    epi = torch.from_numpy(host.epipolar_distance(uvl, uvr))  # [M, N] px
    X_np = host.triangulate(uvl, uvr)  # [M, N, 3] left camera frame
    X = torch.from_numpy(X_np)
    z_left = X[..., 2]
    z_right = torch.from_numpy(host.right_depth(X_np))
    size_ratio = torch.maximum(left.areas_px[:, None], right.areas_px[None, :]) / \
        torch.minimum(left.areas_px[:, None], right.areas_px[None, :])
    asp_l = left.boxes_px[:, 3] / left.boxes_px[:, 2]
    asp_r = right.boxes_px[:, 3] / right.boxes_px[:, 2]
    asp_change = torch.maximum(asp_l[:, None], asp_r[None, :]) / torch.minimum(asp_l[:, None], asp_r[None, :])
    valid = ((epi <= config.max_epipolar_px) & (size_ratio <= config.max_size_ratio)
             & (asp_change <= config.max_aspect_ratio_change)
             & (z_left >= config.min_depth_mm) & (z_left <= config.max_depth_mm)
             & (z_right >= config.min_depth_mm) & (z_right <= config.max_depth_mm)
             & torch.isfinite(X).all(-1))
    cost = (epi / config.max_epipolar_px + size_ratio.log() / np.log(config.max_size_ratio)
            + asp_change.log() / np.log(config.max_aspect_ratio_change))
    n = max(M, N)
    padded = torch.full((n, n), _UNMATCHED, dtype=torch.float64)
    padded[:M, :N] = torch.where(valid, cost, torch.full_like(cost, _UNMATCHED))
    perms = _permutations(n)  # [P, n]: row i is matched to column perms[p, i]
    total = padded.gather(1, perms.T).T.sum(-1)  # [P]
    cols = perms[torch.argmin(total)]  # [n]
    rows = torch.arange(n)
    real = (rows < M) & (cols < N)  # drop the padding
    rows, cols = rows[real], cols[real]
    matched = valid[rows, cols]  # an invalid pair at cost _UNMATCHED means both unmatched
    il, ir = rows[matched], cols[matched]
    return il, ir, X[il, ir]


@dataclass(frozen=True)
class MatchedBlobs:
    """Every blob matched across the stereo pair, unlabelled (K of them).

    Attributes:
        positions_mm: ``[K, 3]`` float64 triangulated centroids (left camera frame, mm).
        centroids_px: ``[K, 2, 2]`` float64 (blob, camera, uv) centroids.
        areas_px: ``[K, 2]`` float64 (blob, camera) areas.
    """

    positions_mm: torch.Tensor
    centroids_px: torch.Tensor
    areas_px: torch.Tensor

    def __len__(self) -> int:
        return self.positions_mm.shape[0]

    def labelled(self, labels: torch.Tensor) -> BlobObservation:
        """The :class:`BlobObservation` of ``labels [3]`` (index into the K blobs, -1 = missing)."""
        present = labels >= 0
        if len(self) == 0:
            return BlobObservation.missing()
        k = labels.clamp(min=0)
        keep = present.to(torch.float64)
        return BlobObservation((self.positions_mm[k] * keep[:, None]).to(torch.float32), present,
                               (self.centroids_px[k] * keep[:, None, None]).to(torch.float32),
                               (self.areas_px[k] * keep[:, None]).to(torch.float32))


def matched_blobs(skin, rig, config: BlobConfig = BlobConfig(), first=None) -> MatchedBlobs:
    """Find the blobs of both skin masks ``[2, 1, H, W]``, match and triangulate them (``rig``: a
    ``StereoRig`` or its ``HostRig``; ``first``: optional ``[2, 1, H, W]`` masks whose regions
    are taken first, ``find_blobs``)."""
    if skin.shape[0] != 2:
        raise ValueError(f"matched_blobs: expected the 2 skin masks of a stereo pair, got {tuple(skin.shape)}")
    rig = rig if isinstance(rig, HostRig) else HostRig(rig)
    pick = (None, None) if first is None else (first[0], first[1])
    left, right = find_blobs(skin[0], config, pick[0]), find_blobs(skin[1], config, pick[1])
    il, ir, X = match_blobs(left, right, rig, config)
    return MatchedBlobs(X, torch.stack((left.centroids_px[il], right.centroids_px[ir]), dim=1),
                        torch.stack((left.areas_px[il], right.areas_px[ir]), dim=1))


def detect_blobs(skin, rig, config: BlobConfig = BlobConfig(),
                 previous: BlobObservation | None = None,
                 predicted_mm: torch.Tensor | None = None, first=None) -> BlobObservation:
    """Find, match, triangulate and label the head and hand blobs of a stereo frame.

    Args:
        skin: ``[2, 1, H, W]`` (or ``[2, H, W]``) skin masks of the left and right image, e.g.
            ``ImageMaps.skin``.
        rig: :class:`torchmocap.geometry.camera.StereoRig`.
        config: :class:`BlobConfig`.
        previous: optional observation of the previous frame; its present rows serve as
            predictions when ``predicted_mm`` is not given.
        predicted_mm: optional ``[3, 3]`` predicted head / left hand / right hand (mm, left
            camera frame), e.g. from the tracker's estimate; takes precedence over ``previous``.
        first: optional ``[2, 1, H, W]`` masks whose skin regions enter the matching first
            (``find_blobs``).
    Returns:
        :class:`BlobObservation` (CPU tensors).
    """
    blobs = matched_blobs(skin, rig, config, first)
    pred, valid = None, None
    if predicted_mm is not None:
        pred = torch.as_tensor(predicted_mm).detach().cpu().to(torch.float64)
    elif previous is not None and bool(previous.present.any()):
        pred, valid = previous.positions_mm.detach().cpu().to(torch.float64), previous.present.cpu()
    labels = label_blobs(blobs.positions_mm, blobs.centroids_px[:, 0], blobs.areas_px.mean(-1), config, pred, valid)
    return blobs.labelled(labels)


class BlobDetector:
    """``BlobDetector(config, rig)(skin, previous=None, predicted_mm=None) -> BlobObservation``.

    A thin stateful wrapper of :func:`detect_blobs` (``first`` as there) that keeps the rig's
    :class:`HostRig`.
    Args:
        config: :class:`BlobConfig`.
        rig: :class:`torchmocap.geometry.camera.StereoRig`.
    """

    def __init__(self, config: BlobConfig | None, rig):
        self.config = BlobConfig() if config is None else config
        self.rig = HostRig(rig)

    def __call__(self, skin, previous: BlobObservation | None = None,
                 predicted_mm: torch.Tensor | None = None, first=None) -> BlobObservation:
        return detect_blobs(skin, self.rig, self.config, previous, predicted_mm, first)
