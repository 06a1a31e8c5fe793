"""The skin colour interval learned beside a located shirt (the face at the collar, the hands or
bare arms at the sleeves); the rules are in :mod:`torchmocap.imaging.colors`."""

from __future__ import annotations

import cv2
import numpy as np

from torchmocap.imaging.colour_samples import (SKIN_PRIOR, ColorError, _box_samples, _circular_mean_deg, _components,
                                              _hue_distance, _in)

__all__ = ["learn_skin"]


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
    """(mask of the face- and hand-like regions of ``mask``, how many), area in [min_area,
    max_area]: compact ones (bounding-box aspect <= 3.5, filling >= 35 % of it), and straight
    strips (filling >= 50 % of their rotated bounding rectangle, at least 2 px wide): a bare arm
    out of a short sleeve, the only skin of a person seen from behind in a short-sleeved shirt."""
    n, labels, stats, _ = _components(mask)
    keep = np.zeros(n, bool)
    for k in range(1, n):  # the few candidate regions of one frame, at start-up
        _, _, w, hgt, area = stats[k]
        if not min_area <= area <= max_area:
            continue
        if max(w, hgt) / max(1, min(w, hgt)) <= 3.5:
            keep[k] = area >= 0.35 * w * hgt
            continue
        ys, xs = np.nonzero(labels == k)
        (_, _), (rw, rh), _ = cv2.minAreaRect(np.column_stack((xs, ys)).astype(np.float32))
        rw, rh = rw + 1.0, rh + 1.0  # the rectangle through the pixel centres, to the pixels' edges
        keep[k] = min(rw, rh) >= 2.0 and area >= 0.5 * rw * rh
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
