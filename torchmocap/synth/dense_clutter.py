"""Dense procedural clutter: a wall or floor covered edge to edge with saturated rectangles and
lines of all hues, shirt-hue blues and skin beiges among them (the ``dense`` scene level).

Like :mod:`torchmocap.synth.textures`, layouts are drawn in millimetres on the plane and
rasterised at a texel size, so both cameras see the same surface with consistent parallax;
every random choice comes from the ``numpy.random.Generator`` passed in.

The definition (what ``tests/synth/test_dense_background.py`` measures against):

* the plane is first painted one colour, then covered about :data:`COVERAGE` times over by
  rectangles (filled, striped or outlined) whose sides are log-uniform in :data:`ITEM_MM`, then
  crossed by lines :data:`LINE_WIDTH_MM` wide, one per :data:`MM2_PER_LINE` of area;
* every colour is drawn from :data:`COLOUR_SHARES`: ``saturated`` (any hue, uniform over the
  circle; HSV saturation in :data:`SATURATED_S`), ``shirt`` (within :data:`SHIRT_HUE_DEG` of the
  shirt's hue, its saturation and value scaled), ``skin`` (beiges near the skin colour) and
  ``neutral`` (white, greys, black).
"""
from __future__ import annotations

import colorsys
import math

import cv2
import numpy as np

__all__ = ["COLOUR_SHARES", "COVERAGE", "ITEM_MM", "LINE_WIDTH_MM", "MM2_PER_LINE", "SATURATED_S",
           "SHIRT_HUE_DEG", "dense_clutter_texture", "near_colours"]

COVERAGE = 3.0
"""Summed rectangle area over the plane's area."""
ITEM_MM = (60.0, 700.0)
"""Range of a rectangle's width and height (mm), each drawn log-uniformly."""
LINE_WIDTH_MM = (8.0, 40.0)
MM2_PER_LINE = 0.12e6
COLOUR_SHARES = {"saturated": 0.66, "shirt": 0.14, "skin": 0.10, "neutral": 0.10}
SATURATED_S = (0.5, 1.0)
"""HSV saturation range of the ``saturated`` colours (value 0.35..1)."""
SHIRT_HUE_DEG = 20.0
"""Largest hue difference (deg) of the ``shirt`` colours from the shirt's hue."""


def _hsv_of(rgb) -> tuple[float, float, float]:
    return colorsys.rgb_to_hsv(*(c / 255.0 for c in rgb))


def _hsv_to_rgb255(h, s, v) -> np.ndarray:
    """Vectorised HSV (h in turns, s, v in 0..1; arrays ``[N]``) -> ``[N, 3]`` float32 0..255."""
    h = np.mod(h, 1.0) * 6.0
    s, v = np.clip(s, 0.0, 1.0), np.clip(v, 0.0, 1.0)
    i = np.floor(h).astype(int) % 6
    f = h - np.floor(h)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    table = np.stack([np.stack(c, -1) for c in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))])
    return (table[i, np.arange(h.shape[0])] * 255.0).astype(np.float32)


def near_colours(rng, rgb, n: int, hue_deg: float, s_scale=(0.7, 1.1), v_scale=(0.6, 1.3)) -> np.ndarray:
    """``n`` shades near ``rgb`` (0..255): hue within ``hue_deg``, saturation and value scaled by
    the given ranges. ``[n, 3]`` float32 0..255."""
    h0, s0, v0 = _hsv_of(rgb)
    h = h0 + rng.uniform(-hue_deg, hue_deg, n) / 360.0
    return _hsv_to_rgb255(h, s0 * rng.uniform(*s_scale, n), v0 * rng.uniform(*v_scale, n))


def _colours(rng, n: int, shirt_rgb, skin_rgb) -> np.ndarray:
    """``n`` colours drawn from :data:`COLOUR_SHARES`: ``[n, 3]`` float32 0..255."""
    kinds = rng.choice(len(COLOUR_SHARES), size=n, p=list(COLOUR_SHARES.values()))
    out = _hsv_to_rgb255(rng.uniform(0, 1, n), rng.uniform(*SATURATED_S, n), rng.uniform(0.35, 1.0, n))
    shirt = near_colours(rng, shirt_rgb, n, SHIRT_HUE_DEG)
    skin = near_colours(rng, skin_rgb, n, 8.0, (0.55, 1.15), (0.75, 1.1))
    neutral = np.repeat(rng.choice([245.0, 200.0, 140.0, 80.0, 25.0], n)[:, None], 3, 1).astype(np.float32)
    out[kinds == 1] = shirt[kinds == 1]
    out[kinds == 2] = skin[kinds == 2]
    out[kinds == 3] = neutral[kinds == 3]
    return out


def dense_clutter_texture(rng, extent_mm, mm_per_texel: float, shirt_rgb, skin_rgb) -> np.ndarray:
    """A plane ``extent_mm`` = (width, height) mm covered with dense clutter (module docstring).

    Returns:
        ``[H, W, 3]`` uint8 RGB, ``H = ceil(height / mm_per_texel)``, ``W`` likewise.
    """
    Wt, Ht = int(math.ceil(extent_mm[0] / mm_per_texel)), int(math.ceil(extent_mm[1] / mm_per_texel))
    img = np.empty((Ht, Wt, 3), np.float32)
    img[:] = _colours(rng, 1, shirt_rgb, skin_rgb)[0]
    log_lo, log_hi = np.log(ITEM_MM[0]), np.log(ITEM_MM[1])
    mean_side = (ITEM_MM[1] - ITEM_MM[0]) / (log_hi - log_lo)  # E[side] of a log-uniform side
    n_rect = int(round(COVERAGE * extent_mm[0] * extent_mm[1] / mean_side ** 2))
    sides = np.exp(rng.uniform(log_lo, log_hi, (n_rect, 2))) / mm_per_texel  # texels
    corner = rng.uniform(0.0, 1.0, (n_rect, 2)) * np.array([Wt, Ht]) - 0.5 * sides  # centres on the plane
    kind = rng.choice(3, size=n_rect, p=[0.6, 0.2, 0.2])  # filled, striped, outlined
    col = _colours(rng, n_rect, shirt_rgb, skin_rgb)
    col2 = _colours(rng, n_rect, shirt_rgb, skin_rgb)
    stripe = np.maximum(2, (rng.uniform(15, 80, n_rect) / mm_per_texel)).astype(int)
    frame = np.maximum(1, (rng.uniform(10, 40, n_rect) / mm_per_texel)).astype(int)
    for k in range(n_rect):
        x0, y0 = int(corner[k, 0]), int(corner[k, 1])
        x1, y1 = x0 + max(1, int(sides[k, 0])), y0 + max(1, int(sides[k, 1]))
        c = tuple(float(v) for v in col[k])
        if kind[k] == 2:
            cv2.rectangle(img, (x0, y0), (x1, y1), c, int(frame[k]))
            continue
        cv2.rectangle(img, (x0, y0), (x1, y1), c, -1)
        if kind[k] == 1:  # stripes of the second colour, horizontal or vertical
            xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x1, Wt), min(y1, Ht)
            if xb > xa and yb > ya:
                sub = img[ya:yb, xa:xb]
                idx = np.arange(yb - ya)[:, None] if k % 2 else np.arange(xb - xa)[None, :]
                on = (idx // stripe[k]) % 2 == 1
                sub[np.broadcast_to(on, sub.shape[:2])] = col2[k]
    n_line = int(round(extent_mm[0] * extent_mm[1] / MM2_PER_LINE))
    p0 = rng.uniform(0, 1, (n_line, 2)) * np.array([Wt, Ht])
    length = rng.uniform(200, 1500, n_line) / mm_per_texel
    axis = rng.random(n_line) < 0.6  # horizontal / vertical, else any angle
    angle = np.where(axis, rng.integers(0, 2, n_line) * np.pi / 2, rng.uniform(0, np.pi, n_line))
    p1 = p0 + length[:, None] * np.stack((np.cos(angle), np.sin(angle)), 1)
    width = np.maximum(1, rng.uniform(*LINE_WIDTH_MM, n_line) / mm_per_texel).astype(int)
    lcol = _colours(rng, n_line, shirt_rgb, skin_rgb)
    for k in range(n_line):
        cv2.line(img, (int(p0[k, 0]), int(p0[k, 1])), (int(p1[k, 0]), int(p1[k, 1])),
                 tuple(float(v) for v in lcol[k]), int(width[k]), cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)
