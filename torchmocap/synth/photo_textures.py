"""Wall and floor textures from real photographs: the images that ship inside scikit-image's wheel.

A photograph is scaled to a printed size in millimetres and repeated over the wall (or floor)
plane, so both cameras see one surface with consistent parallax (as for the procedural
textures of :mod:`torchmocap.synth.textures`). Only images that ``skimage.data`` reads from its
own package folder are used: no download at run time. Their licences (``skimage.data``'s
docstrings): :data:`PHOTO_LICENCES`.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np

__all__ = ["FLOOR_PHOTOS", "PHOTO_LICENCES", "WALL_PHOTOS", "load_photo", "photo_posters", "tiled_photo_texture"]

WALL_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "brick")
"""Photographs for walls (``brick`` is grey, tinted brick red)."""
FLOOR_PHOTOS = ("gravel", "brick", "grass")
"""Grey texture photographs for floors, tinted (:data:`TINTS`)."""
TINTS = {"brick": (0.86, 0.52, 0.40), "gravel": (0.92, 0.86, 0.76), "grass": (0.55, 0.78, 0.40)}
"""RGB gains (0..1) that colour the grey photographs."""
PHOTO_LICENCES = {
    "astronaut": "NASA, public domain (Eileen Collins)",
    "coffee": "CC0, Rachel Michetti",
    "chelsea": "CC0, Stefan van der Walt",
    "rocket": "SpaceX, public domain",
    "brick": "CC0 (CC0Textures Bricks25)",
    "gravel": "CC0 (CC0Textures Gravel04)",
    "grass": "CC0 (DeviantArt, linolafett)",
}


@functools.lru_cache(maxsize=None)
def load_photo(name: str) -> np.ndarray:
    """The photograph ``name`` (a key of :data:`PHOTO_LICENCES`) as ``[H, W, 3]`` uint8 RGB,
    grey ones tinted by :data:`TINTS`. Read-only (cached).

    Raises:
        ValueError: an unknown name.
    """
    if name not in PHOTO_LICENCES:
        raise ValueError(f"error: unknown photograph {name!r} (known: {', '.join(PHOTO_LICENCES)})")
    import skimage.data  # imported here: only photo backgrounds need scikit-image

    img = np.asarray(getattr(skimage.data, name)())
    if img.ndim == 2:
        img = np.clip(img[..., None].astype(np.float32) * np.asarray(TINTS[name], np.float32), 0, 255)
    out = np.ascontiguousarray(img[..., :3].astype(np.uint8))
    out.setflags(write=False)
    return out


def tiled_photo_texture(photo: np.ndarray, extent_mm, mm_per_texel: float, tile_width_mm: float,
                        offset_mm=(0.0, 0.0)) -> np.ndarray:
    """``photo`` ``[h, w, 3]`` printed ``tile_width_mm`` wide (height by its aspect ratio) and
    repeated over a plane ``extent_mm`` = (width, height) mm: texel ``(i, j)`` (centre at
    ``(j, i) * mm_per_texel`` from the plane's origin) shows the photo at plane point
    ``((j, i) * mm_per_texel + offset_mm) mod tile size``.

    Returns:
        ``[ceil(height / mm_per_texel), ceil(width / mm_per_texel), 3]`` uint8 RGB.
    """
    Wt, Ht = int(math.ceil(extent_mm[0] / mm_per_texel)), int(math.ceil(extent_mm[1] / mm_per_texel))
    h, w = photo.shape[:2]
    tile_mm = np.array([tile_width_mm, tile_width_mm * h / w])
    tw, th = (max(2, int(round(v / mm_per_texel))) for v in tile_mm)
    tile = cv2.resize(photo, (tw, th), interpolation=cv2.INTER_AREA if tw < w else cv2.INTER_LINEAR)
    # the resized tile's texels are tile_mm / (tw, th) wide: index it at each plane texel
    jx = np.floor(np.mod(np.arange(Wt) * mm_per_texel + offset_mm[0], tile_mm[0]) / tile_mm[0] * tw).astype(int)
    iy = np.floor(np.mod(np.arange(Ht) * mm_per_texel + offset_mm[1], tile_mm[1]) / tile_mm[1] * th).astype(int)
    return tile[np.minimum(iy, th - 1)[:, None], np.minimum(jx, tw - 1)[None, :]]


def photo_posters(rng, img: np.ndarray, mm_per_texel: float, coverage: float, width_mm=(500.0, 1500.0),
                  frame_mm: float = 30.0) -> list[dict]:
    """Hang framed photographs (drawn from :data:`WALL_PHOTOS`) on ``img`` ``[H, W, 3]`` (in
    place) until they cover about ``coverage`` of it. Returns their placements (name, left-top
    corner and size in mm from the plane's origin)."""
    Ht, Wt = img.shape[:2]
    placed, covered = [], 0.0
    while covered < coverage * Wt * Ht and len(placed) < 40:
        name = str(rng.choice(WALL_PHOTOS))
        photo = load_photo(name)
        w = max(4, int(rng.uniform(*width_mm) / mm_per_texel))
        h = max(4, int(round(w * photo.shape[0] / photo.shape[1])))
        x0, y0 = int(rng.integers(-w // 4, max(1, Wt - 3 * w // 4))), int(rng.integers(-h // 4, max(1, Ht - 3 * h // 4)))
        patch = cv2.resize(photo, (w, h), interpolation=cv2.INTER_AREA).copy()
        f = max(1, int(round(frame_mm / mm_per_texel)))
        cv2.rectangle(patch, (0, 0), (w - 1, h - 1), (240, 240, 236), f)
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + w, Wt), min(y0 + h, Ht)
        if xb > xa and yb > ya:
            img[ya:yb, xa:xb] = patch[ya - y0:yb - y0, xa - x0:xb - x0]
            covered += (xb - xa) * (yb - ya)
        placed.append(dict(photo=name, corner_mm=[round(x0 * mm_per_texel, 1), round(y0 * mm_per_texel, 1)],
                           size_mm=[round(w * mm_per_texel, 1), round(h * mm_per_texel, 1)]))
    return placed
