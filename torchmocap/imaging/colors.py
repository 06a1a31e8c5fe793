"""Learn the shirt and skin colour intervals (HSI) from one ``[H, W, 3]`` uint8 RGB frame.

``learn_colors(rgb) -> LearnedColors`` learns both (``python -m torchmocap.colors`` is its
command line); ``learn_skin_for_shirt(rgb, shirt_hsi)`` learns the skin with a given shirt
interval, and ``shirt_candidates(rgb)`` both for each candidate shirt region (the tracker's
start-up, which keeps the one that shows a person).

How the samples are chosen (pixel coordinates: x = column, y = row; boxes end-exclusive):

* Boxes given: the pixels of the box that have the box's dominant hue (the highest peak of a
  10-degree hue histogram of its coloured pixels, +-25 degrees around it).
* Shirt, automatic: the shirt is "the largest coherent saturated colour region in the central
  part of the image". Saturated pixels (S >= 0.25, 0.06 <= I <= 0.97) in the central window
  (x in the middle 60 %, y from 10 % to 95 %) vote in a hue histogram; for each of its 4
  highest peaks, the 8-connected regions of saturated pixels within +-25 degrees of the peak
  are found, and the peak whose largest region has the most pixels inside the central window
  wins. That region is the sample. (Shading changes I, hardly S, so shaded parts of a
  saturated shirt are in it.)
* Skin, automatic: candidates are pixels of a broad skin prior (hue 330 -> 60 degrees,
  S 0.08-0.70, I 0.20-0.98) off the shirt, in the zone where a face and hands can be: touching
  the shirt (dilated by 4 % of the image height: the face at the collar, the hands at the
  sleeves) or above the shirt's top within its middle columns (up to half a shirt height). The
  skin's colour is seeded by the median hue and saturation of prior pixels just above the
  collar (a narrow band above the shirt's top at its median column: neck and chin; without
  such pixels, the strongest hue/saturation modes of the candidates are tried). Candidates
  within +-15 degrees and +-0.08 of the seed form regions; kept are compact ones (bounding-box
  aspect <= 3.5, filling >= 35 % of it, at least 0.03 % of the image and at most 40 % of the
  shirt's area). Skin-coloured walls (wood, beige) touching the zone make big or ragged
  regions and drop out; the masks picture shows what is left.

Intervals from samples, robust statistics plus margins:

* shirt: hue deviations from the samples' circular mean, their 1st and 99th percentiles
  widened by 8 degrees; S and I: 1st and 99th percentiles widened by 0.06, clipped to [0, 1];
* skin: the blobs' rims (pixels blended with the background) are eroded away and pixels
  darker than half the median intensity (hair, deep shadow) dropped; hue and S are the
  medians +- 3.5 robust deviations (1.48 MAD; at least 8 degrees and 0.06), S >= 0.05 (grey
  has hue 0, inside the skin hues); I: 2nd and 98th percentiles widened by 0.08.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from torchmocap.imaging.config import ImagingConfig
from torchmocap.imaging.hsi import rgb_to_hsi

__all__ = ["ColorError", "LearnedColors", "SKIN_PRIOR", "frame_hsi", "interval_from_samples", "learn_shirt",
           "learn_skin", "learn_colors", "learn_skin_for_shirt", "shirt_candidates"]

SKIN_PRIOR = (330.0, 60.0, 0.08, 0.70, 0.20, 0.98)
"""The broad skin prior (h_min, h_max, s_min, s_max, i_min, i_max) for automatic skin samples."""


class ColorError(ValueError):
    """The frame, a box or the result is unusable; the message says which and why."""


@dataclass(frozen=True)
class LearnedColors:
    """Learned intervals and where their samples came from.

    Attributes:
        shirt_hsi, skin_hsi: ``(h_min, h_max, s_min, s_max, i_min, i_max)`` (deg, [0, 1]).
        shirt_samples, skin_samples: ``[H, W]`` bool masks of the sample pixels.
        shirt_how, skin_how: "box" or "auto".
    """

    shirt_hsi: tuple
    skin_hsi: tuple
    shirt_samples: np.ndarray
    skin_samples: np.ndarray
    shirt_how: str
    skin_how: str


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

    Hue is taken circularly around the samples' circular mean; an interval wider than 360
    degrees becomes (0, 360). Returns ``(h_min, h_max, s_min, s_max, i_min, i_max)`` rounded
    (0.1 degree, 0.001), with ``h_min > h_max`` when it wraps through 0.
    """
    samples = np.asarray(samples, dtype=np.float64).reshape(-1, 3)
    if len(samples) < 5:
        raise ColorError(f"too few sample pixels ({len(samples)}) to learn a colour")
    lo, hi = percentiles
    centre = _circular_mean_deg(samples[:, 0])
    dh = _hue_distance(samples[:, 0], centre)
    h_lo, h_hi = np.percentile(dh, lo) - hue_margin, np.percentile(dh, hi) + hue_margin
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


def _central_window(shape) -> np.ndarray:
    H, W = shape
    win = np.zeros((H, W), bool)
    win[int(0.10 * H):int(np.ceil(0.95 * H)), int(0.2 * W):int(np.ceil(0.8 * W))] = True
    return win


def _largest_central_region(mask: np.ndarray, window: np.ndarray) -> tuple[np.ndarray, int]:
    """(region mask, its pixel count inside the window) of the region with most window pixels."""
    n, labels, _, _ = _components(mask)
    if n <= 1:
        return np.zeros_like(mask), 0
    inside = np.bincount(labels[window].ravel(), minlength=n)
    inside[0] = 0
    best = int(np.argmax(inside))
    return labels == best, int(inside[best])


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


def learn_shirt(hsi: np.ndarray, box=None) -> tuple[tuple, np.ndarray, str]:
    """(shirt interval, sample mask [H, W], "box"/"auto") from an HSI frame ``[H, W, 3]``."""
    if box is not None:
        samples = _box_samples(hsi, box, "--shirt-box", hsi[..., 1] >= 0.15)
        return interval_from_samples(hsi[samples]), samples, "box"
    regions = _shirt_regions(hsi)
    best, best_score = regions[0] if regions else (None, 0)
    min_px = max(20, int(0.005 * hsi[..., 0].size))
    if best is None or best.sum() < min_px:
        raise ColorError(f"the largest saturated colour region in the centre has only {best_score} pixels "
                         f"(need {min_px}): give --shirt-box")
    return interval_from_samples(hsi[best]), best, "auto"


def _shirt_regions(hsi: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """The automatic shirt samples of each of the 4 highest hue peaks of the central window's
    saturated pixels (see the module docstring): ``(region mask [H, W], its pixels inside the
    window)``, the most pixels first (ties: the higher peak first). Raises ``ColorError`` when
    the window has no saturated colour."""
    h, s, i = hsi[..., 0], hsi[..., 1], hsi[..., 2]
    saturated = (s >= 0.25) & (i >= 0.06) & (i <= 0.97)
    window = _central_window(h.shape)
    peaks = _hue_peaks(h[saturated & window])
    if not peaks:
        raise ColorError("no saturated colour in the central part of the image: is the shirt coloured and "
                         "in view? (or give --shirt-box)")
    regions = [_largest_central_region(saturated & (np.abs(_hue_distance(h, p)) <= 25.0), window) for p in peaks]
    regions = [r for r in regions if r[1] > 0]
    return sorted(regions, key=lambda r: -r[1])  # stable: ties keep the higher peak first


def shirt_candidates(rgb: np.ndarray, imaging=None) -> list[LearnedColors]:
    """The automatic learning (both intervals) for each candidate shirt region of
    ``rgb [H, W, 3]`` (uint8 RGB): the regions of the 4 highest hue peaks (``_shirt_regions``),
    the largest first; candidates whose region is too small, or beside which no skin is found,
    are left out. ``learn_colors(rgb)`` is the first when it succeeds. Raises ``ColorError``
    when none is left (its message: the first candidate's reason)."""
    hsi = frame_hsi(rgb, imaging)
    min_px = max(20, int(0.005 * hsi[..., 0].size))
    out, reasons = [], []
    for region, score in _shirt_regions(hsi):
        if region.sum() < min_px:
            reasons.append(f"the saturated colour region in the centre has only {score} pixels (need {min_px})")
            continue
        try:
            shirt_iv = interval_from_samples(hsi[region])
            shirt_mask = _central_region_of(_in(hsi, shirt_iv), region)
            skin_iv, skin_samples, _ = learn_skin(hsi, shirt_mask)
        except ColorError as exc:
            reasons.append(str(exc))
            continue
        out.append(LearnedColors(shirt_iv, skin_iv, region, skin_samples, "auto", "auto"))
    if not out:
        raise ColorError(reasons[0] if reasons else "no saturated colour region in the central part of the image")
    return out


def _skin_interval(hsi: np.ndarray, samples: np.ndarray) -> tuple[tuple, np.ndarray]:
    """Skin interval from sample pixels: the blobs' rims (eroded by one pixel, when enough is
    left) and the darkest pixels (hair, deep shadow) dropped, hue and
    saturation centred on the samples' medians +- 3.5 robust deviations (MAD x 1.48, at least 8
    degrees and 0.06), intensity from the 2nd/98th percentiles +- 0.08; S >= 0.05 always (grey
    pixels have hue 0, inside the skin hues)."""
    core = cv2.erode(samples.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    if core.sum() >= max(20, 0.3 * samples.sum()):  # drop the blobs' rims: pixels blended with the background
        samples = core
    intensity = hsi[..., 2]
    med = float(np.median(intensity[samples]))
    samples = samples & (intensity >= 0.5 * med)
    px = hsi[samples].astype(np.float64)
    if len(px) < 5:
        raise ColorError(f"too few skin sample pixels ({len(px)})")
    centre = _circular_mean_deg(px[:, 0])
    dh = _hue_distance(px[:, 0], centre)
    h_med = float(np.median(dh))
    h_dev = max(8.0, 3.5 * 1.4826 * float(np.median(np.abs(dh - h_med))))
    s_med = float(np.median(px[:, 1]))
    s_dev = max(0.06, 3.5 * 1.4826 * float(np.median(np.abs(px[:, 1] - s_med))))
    i_lo, i_hi = np.percentile(px[:, 2], [2.0, 98.0])
    iv = ((centre + h_med - h_dev) % 360.0, (centre + h_med + h_dev) % 360.0, max(0.05, s_med - s_dev),
          min(1.0, s_med + s_dev), max(0.0, i_lo - 0.08), min(1.0, i_hi + 0.08))
    return (round(iv[0], 1), round(iv[1], 1), *(round(float(v), 3) for v in iv[2:])), samples


def _skin_zone(shirt_mask: np.ndarray) -> np.ndarray:
    """Where the face and the hands can be: touching the shirt (dilated by 4 % of the image
    height) or above the shirt's top within the torso's columns (up to half a shirt height)."""
    H, W = shirt_mask.shape
    ys, xs = np.nonzero(shirt_mask)
    sh = ys.max() + 1 - ys.min()
    sw = xs.max() + 1 - xs.min()
    r = max(2, int(round(0.04 * H)))
    zone = cv2.dilate(shirt_mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)) > 0
    cx = float(np.median(xs))
    x0, x1 = max(0, int(cx - 0.3 * sw)), min(W, int(np.ceil(cx + 0.3 * sw)) + 1)
    for x in range(x0, x1):
        col = np.nonzero(shirt_mask[:, x])[0]
        if len(col):
            top = col[0]
            zone[max(0, int(top - 0.5 * sh)):top, x] = True
    return zone


def _compact_blobs(mask: np.ndarray, min_area: int, max_area: float) -> tuple[np.ndarray, int]:
    """(mask of the compact regions of ``mask``, how many): bounding-box aspect <= 3.5, filling
    >= 35 % of it, area in [min_area, max_area]."""
    n, labels, stats, _ = _components(mask)
    keep = np.zeros(n, bool)
    for k in range(1, n):
        _, _, w, hgt, area = stats[k]
        if min_area <= area <= max_area and max(w, hgt) / max(1, min(w, hgt)) <= 3.5 and area >= 0.35 * w * hgt:
            keep[k] = True
    return keep[labels], int(keep.sum())


def _face_seed(hsi: np.ndarray, prior: np.ndarray, shirt_mask: np.ndarray):
    """(hue, saturation) median of the skin-prior pixels right above the collar, or None.

    The collar is the top of the shirt in a narrow band of columns around the shirt's median
    column (the torso's centre); the band reaches 20 % of the shirt's height above it (neck and
    chin), narrow enough to miss what is beside the head.
    """
    ys, xs = np.nonzero(shirt_mask)
    sw, sh = xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()
    cx = float(np.median(xs))
    half = max(1.0, 0.06 * sw)
    band = np.abs(xs - cx) <= half
    if not band.any():
        return None
    top = int(ys[band].min())
    y0 = max(0, int(top - max(2.0, 0.2 * sh)))
    x0, x1 = max(0, int(np.floor(cx - half))), int(np.ceil(cx + half)) + 1
    sel = prior[y0:top, x0:x1]
    if sel.sum() < 3:
        return None
    h = hsi[y0:top, x0:x1, 0][sel]
    s = hsi[y0:top, x0:x1, 1][sel]
    centre = _circular_mean_deg(h)
    return (centre + float(np.median(_hue_distance(h, centre)))) % 360.0, float(np.median(s))


def _colour_modes(h: np.ndarray, s: np.ndarray, k: int = 4) -> list[tuple[float, float]]:
    """The ``k`` strongest (hue, saturation) modes of skin-prior pixels (5 deg x 0.04 bins)."""
    dh = _hue_distance(h, 15.0)  # the prior spans -30 .. +45 degrees around 15
    hist, he, se = np.histogram2d(dh, s, bins=(np.arange(-30.0, 46.0, 5.0), np.arange(0.08, 0.71, 0.04)))
    sm = hist.copy()
    sm[1:] += 0.5 * hist[:-1]
    sm[:-1] += 0.5 * hist[1:]
    sm[:, 1:] += 0.5 * hist[:, :-1]
    sm[:, :-1] += 0.5 * hist[:, 1:]
    out = []
    for flat in np.argsort(sm, axis=None)[::-1][:k]:
        bh, bs = np.unravel_index(flat, sm.shape)
        if sm[bh, bs] > 0:
            out.append(((0.5 * (he[bh] + he[bh + 1]) + 15.0) % 360.0, 0.5 * (se[bs] + se[bs + 1])))
    return out


def learn_skin(hsi: np.ndarray, shirt_mask: np.ndarray, box=None) -> tuple[tuple, np.ndarray, str]:
    """(skin interval, sample mask, "box"/"auto"); ``shirt_mask [H, W]`` bool locates the shirt."""
    prior = _in(hsi, SKIN_PRIOR)
    if box is not None:
        samples = _box_samples(hsi, box, "--skin-box", prior)
        iv, samples = _skin_interval(hsi, samples)
        return iv, samples, "box"
    if not shirt_mask.any():
        raise ColorError("no shirt pixels to locate the skin by: give --skin-box")
    H, W = shirt_mask.shape
    zone = _skin_zone(shirt_mask)
    cand = prior & ~shirt_mask & zone
    if cand.sum() < 5:
        raise ColorError("no skin-coloured pixels above the shirt or at its sleeves: give --skin-box around the face")
    min_area, max_area = max(4, int(0.0003 * H * W)), 0.4 * shirt_mask.sum()
    seed = _face_seed(hsi, prior, shirt_mask)
    if seed is not None:
        centres = [seed]
    else:  # no skin right above the collar: try the strongest colour modes of the candidates
        centres = _colour_modes(hsi[..., 0][cand], hsi[..., 1][cand])
    best, best_score = None, (-1, -1)
    for ph, ps in centres:
        near = cand & (np.abs(_hue_distance(hsi[..., 0], ph)) <= 15.0) & (np.abs(hsi[..., 1] - ps) <= 0.08)
        blobs, count = _compact_blobs(near, min_area, max_area)
        score = (min(count, 3), int(blobs.sum()))  # face and two hands beat one patch of wall
        if score > best_score:
            best, best_score = blobs, score
    if best is None or best_score[0] == 0:
        raise ColorError("no compact skin-coloured blobs above the shirt or at its sleeves: give --skin-box "
                         "around the face")
    iv, samples = _skin_interval(hsi, best)
    return iv, samples, "auto"


def learn_colors(rgb: np.ndarray, shirt_box=None, skin_box=None, imaging=None) -> LearnedColors:
    """Learn both intervals from one ``[H, W, 3]`` uint8 RGB image (see the module docstring)."""
    hsi = frame_hsi(rgb, imaging)
    shirt_iv, shirt_samples, shirt_how = learn_shirt(hsi, shirt_box)
    shirt_mask = _in(hsi, shirt_iv)
    shirt_mask = _central_region_of(shirt_mask, shirt_samples)  # the subject's shirt, not look-alikes
    skin_iv, skin_samples, skin_how = learn_skin(hsi, shirt_mask, skin_box)
    return LearnedColors(shirt_iv, skin_iv, shirt_samples, skin_samples, shirt_how, skin_how)


def learn_skin_for_shirt(rgb: np.ndarray, shirt_hsi, imaging=None) -> tuple:
    """The skin interval learned from ``rgb [H, W, 3]`` with the shirt located by a *given*
    ``shirt_hsi`` interval (the tracker's start-up: the shirt colour is configured, the skin and
    lighting are learned). Raises ``ColorError`` when no usable skin is found."""
    hsi = frame_hsi(rgb, imaging)
    shirt_mask, count = _largest_central_region(_in(hsi, tuple(shirt_hsi)), _central_window(hsi.shape[:2]))
    if count == 0:
        raise ColorError("no region of the configured shirt colour in the middle of the image")
    return learn_skin(hsi, shirt_mask)[0]


def _central_region_of(mask: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """The connected regions of ``mask`` that contain sample pixels."""
    n, labels, _, _ = _components(mask)
    hit = np.bincount(labels[samples & mask].ravel(), minlength=n) > 0
    hit[0] = False
    return hit[labels]
