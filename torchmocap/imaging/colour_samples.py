"""Colour samples and their HSI intervals: the HSI of a frame, hue arithmetic, intervals from
sample pixels, connected regions and box samples; shared by the shirt and the skin learning
(:mod:`torchmocap.imaging.colors`, :mod:`torchmocap.imaging.skin_colors`)."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from torchmocap.imaging.config import ImagingConfig
from torchmocap.imaging.hsi import rgb_to_hsi

__all__ = ["ColorError", "SKIN_PRIOR", "frame_hsi", "interval_from_samples"]

SKIN_PRIOR = (330.0, 60.0, 0.08, 0.70, 0.20, 0.98)
"""The broad skin prior (h_min, h_max, s_min, s_max, i_min, i_max) for automatic skin samples."""


class ColorError(ValueError):
    """The frame, a box or the result is unusable; the message says which and why."""


def frame_hsi(rgb: np.ndarray, imaging=None) -> np.ndarray:
    """``[H, W, 3]`` uint8 RGB -> ``[H, W, 3]`` float32 HSI (hue deg, S, I), smoothed first with
    the image line's Gaussian (``imaging.smooth_kernel``/``smooth_sigma``) as the tracker does."""
    cfg = imaging or ImagingConfig()
    img = rgb.astype(np.float32) / 255.0
    if cfg.smooth_kernel > 1:
        k, s = cfg.smooth_kernel, cfg.smooth_sigma
        img = cv2.GaussianBlur(img, (k, k), s, sigmaY=s, borderType=cv2.BORDER_REFLECT_101)
    hsi = rgb_to_hsi(torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None])
    return hsi[0].permute(1, 2, 0).numpy()


def _hue_distance(h: np.ndarray, centre: float) -> np.ndarray:
    """Signed circular difference ``h - centre`` in degrees, in [-180, 180)."""
    return (h - centre + 180.0) % 360.0 - 180.0


def _circular_mean_deg(hue_deg: np.ndarray) -> float:
    """Circular mean (deg, in [0, 360)) of hues ``[N]`` in degrees."""
    r = np.radians(hue_deg)
    return float(np.degrees(np.arctan2(np.sin(r).mean(), np.cos(r).mean()))) % 360.0


def _in(hsi: np.ndarray, iv) -> np.ndarray:
    h, s, i = hsi[..., 0], hsi[..., 1], hsi[..., 2]
    h_min, h_max, s_min, s_max, i_min, i_max = iv
    hue = (h >= h_min) & (h <= h_max) if h_min <= h_max else (h >= h_min) | (h <= h_max)
    return hue & (s >= s_min) & (s <= s_max) & (i >= i_min) & (i <= i_max)


def interval_from_samples(samples: np.ndarray, percentiles=(1.0, 99.0), hue_margin: float = 8.0,
                          s_margin: float = 0.06, i_margin: float = 0.06) -> tuple:
    """An HSI interval covering ``samples [N, 3]`` (hue deg, S, I): robust percentiles + margins.

    Hue is taken circularly around the samples' circular mean, its percentiles clipped to the
    median +- 3.5 robust deviations (MAD x 1.4826); an interval wider than 360
    degrees becomes (0, 360). Returns ``(h_min, h_max, s_min, s_max, i_min, i_max)`` rounded
    (0.1 degree, 0.001), with ``h_min > h_max`` when it wraps through 0.
    """
    samples = np.asarray(samples, dtype=np.float64).reshape(-1, 3)
    if len(samples) < 5:
        raise ColorError(f"too few sample pixels ({len(samples)}) to learn a colour")
    lo, hi = percentiles
    centre = _circular_mean_deg(samples[:, 0])
    dh = _hue_distance(samples[:, 0], centre)
    # hue: the percentiles, but no farther than 3.5 robust deviations (at least 4 degrees) from
    # the median: a sample
    # region that has grown into a neighbouring colour (a red shirt into the bare arms, 15 degrees
    # away) brings a tail of that colour, which would otherwise take the interval with it
    h_med = float(np.median(dh))
    h_dev = max(3.5 * 1.4826 * float(np.median(np.abs(dh - h_med))), 4.0)  # shading moves a hue a few degrees
    h_lo = max(float(np.percentile(dh, lo)), h_med - h_dev) - hue_margin
    h_hi = min(float(np.percentile(dh, hi)), h_med + h_dev) + hue_margin
    if h_hi - h_lo >= 360.0:
        h_min, h_max = 0.0, 360.0
    else:
        h_min, h_max = (centre + h_lo) % 360.0, (centre + h_hi) % 360.0
    s_lo, s_hi = np.percentile(samples[:, 1], [lo, hi])
    i_lo, i_hi = np.percentile(samples[:, 2], [lo, hi])
    iv = (h_min, h_max, max(0.0, s_lo - s_margin), min(1.0, s_hi + s_margin),
          max(0.0, i_lo - i_margin), min(1.0, i_hi + i_margin))
    return (min(360.0, round(float(iv[0]), 1)), min(360.0, round(float(iv[1]), 1)),
            *(round(float(v), 3) for v in iv[2:]))


def _hue_peaks(hue: np.ndarray, k: int = 4) -> list[float]:
    """Centres (deg) of the ``k`` highest local maxima of a smoothed 10-degree hue histogram."""
    hist, _ = np.histogram(hue, bins=36, range=(0.0, 360.0))
    sm = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    peaks = [b for b in range(36) if sm[b] > 0 and sm[b] >= sm[(b - 1) % 36] and sm[b] >= sm[(b + 1) % 36]]
    peaks.sort(key=lambda b: -sm[b])
    out = []
    for b in peaks[:k]:  # refine to the circular mean of the peak's +-15 degrees
        sel = hue[np.abs(_hue_distance(hue, b * 10.0 + 5.0)) <= 15.0]
        out.append(_circular_mean_deg(sel))
    return out


def _components(mask: np.ndarray):
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return n, labels, stats, centroids


def _check_box(box, shape, what: str):
    H, W = shape
    x0, y0, x1, y1 = (int(v) for v in box)
    if not (0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H):
        raise ColorError(f"{what} {x0} {y0} {x1} {y1} is not a box inside the {W}x{H} image "
                         f"(x0 y0 x1 y1 in pixels, x0 < x1 <= {W}, y0 < y1 <= {H})")
    return x0, y0, x1, y1


def _box_samples(hsi: np.ndarray, box, what: str, coloured: np.ndarray | None = None) -> np.ndarray:
    """Mask of the box pixels that have the box's dominant hue (see the module docstring)."""
    x0, y0, x1, y1 = _check_box(box, hsi.shape[:2], what)
    inbox = np.zeros(hsi.shape[:2], bool)
    inbox[y0:y1, x0:x1] = True
    cand = inbox & (coloured if coloured is not None else hsi[..., 1] >= 0.08)
    if cand.sum() < 5:
        cand = inbox
    peaks = _hue_peaks(hsi[..., 0][cand], k=1)
    if not peaks:
        raise ColorError(f"{what} {x0} {y0} {x1} {y1}: no coloured pixels in the box")
    return cand & (np.abs(_hue_distance(hsi[..., 0], peaks[0])) <= 25.0)
