"""Learn the shirt and skin colour intervals (HSI) from one ``[H, W, 3]`` uint8 RGB frame.

``learn_colors(rgb) -> LearnedColors`` learns both (``python -m torchmocap.colors`` is its
command line); ``learn_skin_for_shirt(rgb, shirt_hsi)`` learns the skin with a given shirt
interval, and ``shirt_candidates(rgb)`` both for each candidate shirt region (the tracker's
start-up, which keeps the one that shows a person). Each takes optional ``depth_edges [H, W]``
(bool, ``blobs.depth_edges``): pixels where the stereo depth jumps, removed from every colour
region before its connected regions are taken, so a shirt and clutter of its colour behind it
are two regions, not one.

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
  within +-15 degrees and +-0.08 of the seed form regions; kept are those of 0.03 % of the
  image to 40 % of the shirt's area that are compact (bounding-box aspect <= 3.5, filling >= 35 %
  of it) or straight strips (filling >= 50 % of their rotated rectangle: bare arms, the only
  skin of a short-sleeved person seen from behind). Skin-coloured walls (wood, beige) touching the zone make big or ragged
  regions and drop out; the masks picture shows what is left.

Intervals from samples, robust statistics plus margins:

* shirt: hue deviations from the samples' circular mean, their 1st and 99th percentiles (no
  farther than 3.5 robust deviations from the median: a region grown into the bare arms brings
  a tail of skin hue) widened by 8 degrees; S and I: 1st and 99th percentiles widened by 0.06, clipped to [0, 1];
* skin: the blobs' rims (pixels blended with the background) are eroded away and pixels
  darker than half the median intensity (hair, deep shadow) dropped; hue and S are the
  medians +- 3.5 robust deviations (1.48 MAD; at least 8 degrees and 0.06), S >= 0.05 (grey
  has hue 0, inside the skin hues); I: 2nd and 98th percentiles widened by 0.08.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchmocap.imaging.colour_samples import (SKIN_PRIOR, ColorError, _box_samples, _components,
                                              _hue_distance, _hue_peaks, _in, frame_hsi, interval_from_samples)
from torchmocap.imaging.skin_colors import learn_skin

__all__ = ["ColorError", "LearnedColors", "SKIN_PRIOR", "frame_hsi", "interval_from_samples", "learn_shirt",
           "learn_skin", "learn_colors", "learn_skin_for_shirt", "shirt_candidates"]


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


def _central_window(shape) -> np.ndarray:
    H, W = shape
    win = np.zeros((H, W), bool)
    win[int(0.10 * H):int(np.ceil(0.95 * H)), int(0.2 * W):int(np.ceil(0.8 * W))] = True
    return win


def _apart(mask: np.ndarray, depth_edges: np.ndarray | None) -> np.ndarray:
    """``mask`` without the ``depth_edges`` pixels (None: unchanged)."""
    return mask if depth_edges is None else mask & ~depth_edges


def _largest_central_region(mask: np.ndarray, window: np.ndarray) -> tuple[np.ndarray, int]:
    """(region mask, its pixel count inside the window) of the region with most window pixels."""
    n, labels, _, _ = _components(mask)
    if n <= 1:
        return np.zeros_like(mask), 0
    inside = np.bincount(labels[window].ravel(), minlength=n)
    inside[0] = 0
    best = int(np.argmax(inside))
    return labels == best, int(inside[best])


def learn_shirt(hsi: np.ndarray, box=None, depth_edges=None) -> tuple[tuple, np.ndarray, str]:
    """(shirt interval, sample mask [H, W], "box"/"auto") from an HSI frame ``[H, W, 3]``."""
    if box is not None:
        samples = _box_samples(hsi, box, "--shirt-box", hsi[..., 1] >= 0.15)
        return interval_from_samples(hsi[samples]), samples, "box"
    regions = _shirt_regions(hsi, depth_edges)
    best, best_score = regions[0] if regions else (None, 0)
    min_px = max(20, int(0.005 * hsi[..., 0].size))
    if best is None or best.sum() < min_px:
        raise ColorError(f"the largest saturated colour region in the centre has only {best_score} pixels "
                         f"(need {min_px}): give --shirt-box")
    return interval_from_samples(hsi[best]), best, "auto"


def _shirt_regions(hsi: np.ndarray, depth_edges=None) -> list[tuple[np.ndarray, int]]:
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
    saturated = _apart(saturated, depth_edges)
    regions = [_largest_central_region(saturated & (np.abs(_hue_distance(h, p)) <= 25.0), window) for p in peaks]
    regions = [r for r in regions if r[1] > 0]
    return sorted(regions, key=lambda r: -r[1])  # stable: ties keep the higher peak first


def shirt_candidates(rgb: np.ndarray, imaging=None, depth_edges=None) -> list[LearnedColors]:
    """The automatic learning (both intervals) for each candidate shirt region of
    ``rgb [H, W, 3]`` (uint8 RGB): the regions of the 4 highest hue peaks (``_shirt_regions``),
    the largest first; candidates whose region is too small, or beside which no skin is found,
    are left out. ``learn_colors(rgb)`` is the first when it succeeds. Raises ``ColorError``
    when none is left (its message: the first candidate's reason)."""
    hsi = frame_hsi(rgb, imaging)
    min_px = max(20, int(0.005 * hsi[..., 0].size))
    out, reasons = [], []
    for region, score in _shirt_regions(hsi, depth_edges):
        if region.sum() < min_px:
            reasons.append(f"the saturated colour region in the centre has only {score} pixels (need {min_px})")
            continue
        try:
            shirt_iv = interval_from_samples(hsi[region])
            shirt_mask = _central_region_of(_apart(_in(hsi, shirt_iv), depth_edges), region)
            skin_iv, skin_samples, _ = learn_skin(hsi, shirt_mask)
        except ColorError as exc:
            reasons.append(str(exc))
            continue
        out.append(LearnedColors(shirt_iv, skin_iv, region, skin_samples, "auto", "auto"))
    if not out:
        raise ColorError(reasons[0] if reasons else "no saturated colour region in the central part of the image")
    return out


def learn_colors(rgb: np.ndarray, shirt_box=None, skin_box=None, imaging=None, depth_edges=None) -> LearnedColors:
    """Learn both intervals from one ``[H, W, 3]`` uint8 RGB image (see the module docstring)."""
    hsi = frame_hsi(rgb, imaging)
    shirt_iv, shirt_samples, shirt_how = learn_shirt(hsi, shirt_box, depth_edges)
    shirt_mask = _apart(_in(hsi, shirt_iv), depth_edges)
    shirt_mask = _central_region_of(shirt_mask, shirt_samples)  # the subject's shirt, not look-alikes
    skin_iv, skin_samples, skin_how = learn_skin(hsi, shirt_mask, skin_box)
    return LearnedColors(shirt_iv, skin_iv, shirt_samples, skin_samples, shirt_how, skin_how)


def learn_skin_for_shirt(rgb: np.ndarray, shirt_hsi, imaging=None, depth_edges=None) -> tuple:
    """The skin interval learned from ``rgb [H, W, 3]`` with the shirt located by a *given*
    ``shirt_hsi`` interval (the tracker's start-up: the shirt colour is configured, the skin and
    lighting are learned). Raises ``ColorError`` when no usable skin is found."""
    hsi = frame_hsi(rgb, imaging)
    shirt_mask, count = _largest_central_region(_apart(_in(hsi, tuple(shirt_hsi)), depth_edges),
                                                _central_window(hsi.shape[:2]))
    if count == 0:
        raise ColorError("no region of the configured shirt colour in the middle of the image")
    return learn_skin(hsi, shirt_mask)[0]


def _central_region_of(mask: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """The connected regions of ``mask`` that contain sample pixels."""
    n, labels, _, _ = _components(mask)
    hit = np.bincount(labels[samples & mask].ravel(), minlength=n) > 0
    hit[0] = False
    return hit[labels]
