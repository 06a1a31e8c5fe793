"""Connected components of a binary mask with OpenCV's statistics, from its labels alone.

``cv2.connectedComponentsWithStats`` (OpenCV 5.1) takes ~8x as long as ``cv2.connectedComponents``
on a 320 x 240 skin mask that holds a few components; the statistics of those few are cheap to
gather from the labelled pixels (~1 % of a skin mask). :func:`component_stats` returns what
``connectedComponentsWithStats`` returns for every foreground label, computed exactly as OpenCV
does (areas, bounding boxes and sums of pixel coordinates are integers; a centroid is the sum
divided by the area in float64), so the two agree bit for bit (``tests/blobs/test_components.py``).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["component_stats"]


def component_stats(mask: np.ndarray, connectivity: int = 8) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``cv2.connectedComponentsWithStats(mask, connectivity=connectivity)`` for the foreground.

    Args:
        mask: ``[H, W]`` uint8, non-zero = foreground.
        connectivity: 4 or 8.
    Returns:
        ``(n, labels [H, W] int32, stats [n, 5] int32 (left, top, width, height, area),
        centroids [n, 2] float64 (u, v))`` with label 0 the background; the background's row of
        ``stats`` and ``centroids`` is not computed (zeros).
    """
    n, labels = cv2.connectedComponents(mask, connectivity=connectivity, ltype=cv2.CV_32S)
    stats = np.zeros((n, 5), dtype=np.int32)
    centroids = np.zeros((n, 2), dtype=np.float64)
    if n < 2:
        return n, labels, stats, centroids
    uv = cv2.findNonZero(mask).reshape(-1, 2)  # the foreground pixels in row-major order
    xs, ys = uv[:, 0], uv[:, 1]
    lab = labels[ys, xs]
    area = np.bincount(lab, minlength=n)
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate(([0], np.cumsum(area[1:])[:-1]))  # each label's first pixel in ``order``
    xs_sorted, ys_sorted = xs[order], ys[order]
    left = np.minimum.reduceat(xs_sorted, starts)
    right = np.maximum.reduceat(xs_sorted, starts)
    top = np.minimum.reduceat(ys_sorted, starts)
    bottom = np.maximum.reduceat(ys_sorted, starts)
    stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP] = left, top
    stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT] = right - left + 1, bottom - top + 1
    stats[1:, cv2.CC_STAT_AREA] = area[1:]
    centroids[1:, 0] = np.bincount(lab, weights=xs, minlength=n)[1:] / area[1:]
    centroids[1:, 1] = np.bincount(lab, weights=ys, minlength=n)[1:] / area[1:]
    return n, labels, stats, centroids
