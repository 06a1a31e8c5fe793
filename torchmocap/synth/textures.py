"""Procedural wall and floor textures for the synthetic scenes.

Layouts are drawn in millimetres on the wall (or floor) plane and rasterised at a texel size,
so both cameras see the same surface with consistent parallax. Every random choice comes from
the ``numpy.random.Generator`` passed in.
"""
from __future__ import annotations

import colorsys
import math

import cv2
import numpy as np

__all__ = ["wall_texture", "floor_texture"]


def _hsv_rgb(h, s, v) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0), 1), min(max(v, 0), 1))
    return int(r * 255), int(g * 255), int(b * 255)


def _hue_deg(rgb) -> float:
    r, g, b = (c / 255.0 for c in rgb)
    return colorsys.rgb_to_hsv(r, g, b)[0] * 360.0


def _random_colour(rng, avoid_hue: float | None, s_range=(0.2, 0.8), v_range=(0.35, 0.95)):
    for _ in range(50):
        h = rng.uniform(0, 360)
        if avoid_hue is None or abs((h - avoid_hue + 180) % 360 - 180) > 45:
            break
    return _hsv_rgb(h / 360.0, rng.uniform(*s_range), rng.uniform(*v_range))


def _smooth_noise(rng, shape, cells, amp):
    small = rng.normal(size=(max(2, shape[0] // cells), max(2, shape[1] // cells))).astype(np.float32)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC) * amp


def wall_texture(rng, extent_mm, mm_per_texel: float, shirt_rgb, skin_rgb, clutter: bool = True,
                 distractor_patches: int = 0) -> np.ndarray:
    """A back wall: paint with blotches, then wood, beige patches, posters, stripes, boxes.

    Args:
        rng: numpy Generator.
        extent_mm: (width, height) of the wall area covered (mm).
        mm_per_texel: texel size.
        shirt_rgb: random colours avoid this hue (except the explicit distractor patches).
        distractor_patches: skin- and shirt-coloured patches (alternating).
    Returns:
        ``[H, W, 3]`` uint8 RGB.
    """
    Wt, Ht = int(math.ceil(extent_mm[0] / mm_per_texel)), int(math.ceil(extent_mm[1] / mm_per_texel))
    shirt_hue = _hue_deg(shirt_rgb)
    paint = np.array([(226, 222, 214), (222, 208, 184), (204, 212, 202), (208, 208, 214), (232, 226, 206)][
        rng.integers(0, 5)], np.float32)
    img = np.empty((Ht, Wt, 3), np.float32)
    img[:] = paint
    img *= 1.0 + _smooth_noise(rng, (Ht, Wt), max(8, int(600 / mm_per_texel)), 0.03)[..., None]
    if not clutter:
        return np.clip(img, 0, 255).astype(np.uint8)
    px = lambda mm: int(round(mm / mm_per_texel))  # noqa: E731

    def rect(w_mm, h_mm):
        w, h = px(w_mm), px(h_mm)
        x0 = int(rng.integers(-w // 3, max(1, Wt - 2 * w // 3)))
        y0 = int(rng.integers(-h // 4, max(1, Ht - h // 2)))
        return x0, y0, w, h

    def paste(x0, y0, patch):
        h, w = patch.shape[:2]
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + w, Wt), min(y0 + h, Ht)
        if xb > xa and yb > ya:
            img[ya:yb, xa:xb] = patch[ya - y0:yb - y0, xa - x0:xb - x0]

    def wood(w, h):
        base = np.array([(150, 98, 58), (178, 124, 78), (120, 78, 46), (196, 150, 100)][rng.integers(0, 4)], np.float32)
        vertical = rng.random() < 0.6
        n = h if vertical else w
        along = np.arange(w if vertical else h, dtype=np.float32)[None, :]
        wobble = _smooth_noise(rng, (n, 1), max(2, n // 6), 4.0)
        grain = np.sin((along + wobble) * (2 * np.pi * mm_per_texel / rng.uniform(9, 25))) * 0.07
        grain += _smooth_noise(rng, (n, along.shape[1]), 3, 0.04)
        g = grain if vertical else grain.T
        patch = base[None, None, :] * (1.0 + g[..., None])
        planks = max(1, int(round((w if vertical else h) * mm_per_texel / rng.uniform(120, 260))))
        for k in range(1, planks):
            if vertical:
                c = k * w // planks
                patch[:, max(c - 1, 0):c + 1] *= 0.72
            else:
                c = k * h // planks
                patch[max(c - 1, 0):c + 1] *= 0.72
        return patch

    def poster(w, h):
        bg = np.array(_random_colour(rng, shirt_hue, (0.05, 0.6), (0.55, 1.0)), np.float32)
        patch = np.empty((h, w, 3), np.float32)
        patch[:] = bg
        for _ in range(int(rng.integers(2, 7))):
            col = tuple(float(c) for c in _random_colour(rng, shirt_hue))
            kind = rng.integers(0, 3)
            if kind == 0:
                cv2.circle(patch, (int(rng.integers(0, w)), int(rng.integers(0, h))),
                           int(rng.integers(max(2, w // 12), max(3, w // 3))), col, -1, cv2.LINE_AA)
            elif kind == 1:
                p0 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
                cv2.rectangle(patch, p0, (p0[0] + int(rng.integers(2, w // 2 + 3)), p0[1] + int(rng.integers(2, h // 2 + 3))),
                              col, -1)
            else:
                pts = rng.integers(0, [w, h], size=(3, 2)).astype(np.int32)
                cv2.fillPoly(patch, [pts], col, cv2.LINE_AA)
        dark = tuple(float(c) for c in _random_colour(rng, shirt_hue, (0.0, 0.3), (0.05, 0.3)))
        for r in range(int(rng.integers(0, 6))):  # "text"
            y = int(h * (0.7 + 0.05 * r))
            if y < h - 2:
                cv2.line(patch, (w // 10, y), (w // 10 + int(rng.integers(w // 4, 8 * w // 10 + 1)), y), dark, max(1, px(8)))
        cv2.rectangle(patch, (0, 0), (w - 1, h - 1), (245, 245, 245), max(1, px(15)))
        return patch

    def stripes(w, h):
        c1 = np.array(_random_colour(rng, shirt_hue, (0.0, 0.5), (0.4, 0.95)), np.float32)
        c2 = c1 * rng.uniform(0.55, 0.85)
        period = max(2, px(rng.uniform(25, 90)))
        idx = (np.arange(h if rng.random() < 0.5 else w) // (period // 2 + 1)) % 2
        patch = np.empty((h, w, 3), np.float32)
        if idx.shape[0] == h:
            patch[:] = np.where(idx[:, None, None] == 0, c1, c2)
        else:
            patch[:] = np.where(idx[None, :, None] == 0, c1, c2)
        return patch

    def flat(w, h, colour):
        patch = np.empty((h, w, 3), np.float32)
        patch[:] = colour
        patch *= 1.0 + _smooth_noise(rng, (h, w), max(2, px(150)), 0.03)[..., None]
        return patch

    area = extent_mm[0] * extent_mm[1]
    n_items = int(np.clip(area / 1.3e6, 6, 30))
    for _ in range(n_items):
        kind = rng.choice(["wood", "beige", "poster", "stripes", "box", "frame"], p=[0.2, 0.15, 0.25, 0.12, 0.18, 0.1])
        if kind == "wood":
            x0, y0, w, h = rect(rng.uniform(400, 1100), rng.uniform(600, 2100))
            paste(x0, y0, wood(max(w, 2), max(h, 2)))
        elif kind == "beige":
            x0, y0, w, h = rect(rng.uniform(500, 1800), rng.uniform(400, 1500))
            mix = rng.uniform(0.3, 0.65)  # skin-like, a little paler than skin
            beige = np.array(skin_rgb, np.float32) * (1 - mix) * rng.uniform(0.9, 1.05) \
                + np.array((236, 228, 214), np.float32) * mix + rng.normal(0, 5, 3)
            paste(x0, y0, flat(max(w, 2), max(h, 2), np.clip(beige, 0, 255)))
        elif kind == "poster":
            x0, y0, w, h = rect(rng.uniform(300, 800), rng.uniform(400, 1000))
            paste(x0, y0, poster(max(w, 4), max(h, 4)))
        elif kind == "stripes":
            x0, y0, w, h = rect(rng.uniform(400, 1400), rng.uniform(300, 1200))
            paste(x0, y0, stripes(max(w, 2), max(h, 2)))
        elif kind == "box":
            x0, y0, w, h = rect(rng.uniform(150, 700), rng.uniform(150, 600))
            paste(x0, y0, flat(max(w, 2), max(h, 2), np.array(_random_colour(rng, shirt_hue), np.float32)))
        else:
            x0, y0, w, h = rect(rng.uniform(300, 900), rng.uniform(300, 900))
            col = tuple(float(c) for c in _random_colour(rng, shirt_hue, (0.0, 0.5), (0.1, 0.6)))
            cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), col, max(1, px(rng.uniform(10, 40))))
    for k in range(distractor_patches):
        x0, y0, w, h = rect(rng.uniform(200, 600), rng.uniform(200, 700))
        colour = np.array(skin_rgb if k % 2 == 0 else shirt_rgb, np.float32) * rng.uniform(0.9, 1.05)
        paste(x0, y0, flat(max(w, 2), max(h, 2), np.clip(colour, 0, 255)))
    # a shelf line / skirting board
    y_skirt = Ht - max(1, px(120))
    img[y_skirt:] *= 0.8
    return np.clip(img, 0, 255).astype(np.uint8)


def floor_texture(rng, extent_mm, mm_per_texel: float, clutter: bool = True) -> np.ndarray:
    """A floor: flat grey (no clutter), or wooden planks / tiles / carpet. ``[H, W, 3]`` uint8."""
    Wt, Ht = int(math.ceil(extent_mm[0] / mm_per_texel)), int(math.ceil(extent_mm[1] / mm_per_texel))
    img = np.empty((Ht, Wt, 3), np.float32)
    if not clutter:
        img[:] = (188, 188, 188)
        return img.astype(np.uint8)
    kind = rng.integers(0, 3)
    if kind == 0:  # planks along z (rows of the texture are z)
        base = np.array([(160, 112, 70), (128, 88, 56), (176, 136, 96)][rng.integers(0, 3)], np.float32)
        img[:] = base
        img *= 1.0 + _smooth_noise(rng, (Ht, Wt), 3, 0.05)[..., None]
        pw = max(2, int(150 / mm_per_texel))
        img[:, ::pw] *= 0.65
    elif kind == 1:  # tiles
        c1 = np.array([(200, 200, 196), (170, 168, 160), (210, 204, 190)][rng.integers(0, 3)], np.float32)
        img[:] = c1
        t = max(3, int(rng.uniform(250, 450) / mm_per_texel))
        img[::t] *= 0.6
        img[:, ::t] *= 0.6
    else:  # carpet
        c1 = np.array([(110, 110, 116), (120, 100, 90), (90, 105, 95)][rng.integers(0, 3)], np.float32)
        img[:] = c1
        img *= 1.0 + rng.normal(0, 0.05, (Ht, Wt, 1)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)
