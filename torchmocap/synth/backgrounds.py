"""The back wall's and floor's textures of a scene, by :attr:`SceneConfig.background`, and the
shirt- and skin-coloured patches on the wall right beside the person.

``room``: the procedural room of :mod:`torchmocap.synth.textures` (drawn from the scene's layout
generator, as before these choices existed); ``dense``: :mod:`torchmocap.synth.dense_clutter`
on wall and floor; ``photo``: a photograph (:mod:`torchmocap.synth.photo_textures`) repeated
over the wall, a tinted texture photograph over the floor; ``mixed``: dense clutter with framed
photographs hung over about :data:`MIXED_PHOTO_COVERAGE` of the wall, a photograph floor.
All but ``room`` draw from their own generators seeded by the scene seed.
"""
from __future__ import annotations

import numpy as np

from torchmocap.synth.dense_clutter import dense_clutter_texture, near_colours
from torchmocap.synth.photo_textures import FLOOR_PHOTOS, WALL_PHOTOS, load_photo, photo_posters, tiled_photo_texture
from torchmocap.synth.scene_config import SceneConfig
from torchmocap.synth.textures import floor_texture, wall_texture

__all__ = ["BACKGROUNDS", "MIXED_PHOTO_COVERAGE", "backdrop_textures", "shade_distractor_colours"]

BACKGROUNDS = ("room", "dense", "photo", "mixed")
MIXED_PHOTO_COVERAGE = 0.35
FLOOR_TILE_MM = (900.0, 1800.0)
"""Range of the printed width (mm) of one tile of a floor photograph."""


def _wall_points(kp: np.ndarray, wall_z_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the left camera sees the torso on the wall: ``kp [T, 11, 3]`` (camera frame, mm) ->
    (centres ``[2, 2]`` (x, y) mm on the wall at the first frame and at the clip's median,
    torso half widths ``[2]`` mm on the wall)."""
    torso = 0.5 * (kp[:, 0] + kp[:, 1])  # pelvis, neck
    half = 0.5 * np.linalg.norm(kp[:, 3] - kp[:, 7], axis=1) + 60.0  # shoulders, plus the arm
    ok = np.isfinite(torso).all(1) & np.isfinite(half)
    first = int(np.argmax(ok))
    med = int(np.argsort(np.where(ok, torso[:, 0], np.inf))[int(ok.sum()) // 2])
    idx = np.array([first, med])
    scale = wall_z_mm / np.maximum(torso[idx, 2], 100.0)
    return torso[idx, :2] * scale[:, None], half[idx] * scale


def _near_subject_patches(rng, img, origin_mm, mm_per_texel, kp, wall_z_mm, count, shirt_rgb, skin_rgb) -> list:
    """Paste ``count`` patches (alternately shirt-hue and skin) beside and partly behind the
    torso's wall point (in place). Returns their centres and sizes (mm, wall frame)."""
    centres, halves = _wall_points(kp, wall_z_mm)
    Ht, Wt = img.shape[:2]
    shirt = near_colours(rng, shirt_rgb, count, 12.0, (0.8, 1.05), (0.7, 1.2))
    skin = near_colours(rng, skin_rgb, count, 6.0, (0.8, 1.1), (0.85, 1.08))
    out = []
    for k in range(count):
        c, half = centres[k % 2], halves[k % 2]
        side = 1.0 if (k // 2) % 2 == 0 else -1.0
        w_mm, h_mm = rng.uniform(150, 450), rng.uniform(200, 700)
        x = c[0] + side * (half * rng.uniform(0.4, 1.6) + 0.3 * w_mm)
        y = c[1] + rng.uniform(-1.2, 1.2) * half
        x0, y0 = int((x - 0.5 * w_mm - origin_mm[0]) / mm_per_texel), int((y - 0.5 * h_mm - origin_mm[1]) / mm_per_texel)
        x1, y1 = x0 + int(w_mm / mm_per_texel), y0 + int(h_mm / mm_per_texel)
        img[max(y0, 0):max(min(y1, Ht), 0), max(x0, 0):max(min(x1, Wt), 0)] = (shirt if k % 2 == 0 else skin)[k]
        out.append(dict(colour="shirt" if k % 2 == 0 else "skin", centre_mm=[round(float(x), 1), round(float(y), 1)],
                        size_mm=[round(float(w_mm), 1), round(float(h_mm), 1)]))
    return out


def backdrop_textures(cfg: SceneConfig, room_rng, kp: np.ndarray, wall_z_mm: float, wall_extent_mm,
                      wall_origin_mm, wall_mm_per_texel: float, floor_extent_mm, floor_mm_per_texel: float):
    """The wall and floor textures of ``cfg`` (``clutter`` on).

    Args:
        room_rng: the scene's layout generator (used by ``room`` only, as before).
        kp: ``[T, 11, 3]`` key points, camera frame at rest (mm): where the person is.
        wall_z_mm, wall_extent_mm, wall_origin_mm, wall_mm_per_texel: the wall plane (mm).
        floor_extent_mm, floor_mm_per_texel: the floor plane (mm).
    Returns:
        (wall ``[H, W, 3]`` uint8, floor ``[H', W', 3]`` uint8, layout dict for ``meta.yaml``:
        empty for ``room`` without near-subject patches).
    Raises:
        ValueError: an unknown ``background``.
    """
    if cfg.background not in BACKGROUNDS:
        raise ValueError(f"error: scene setting background: {cfg.background!r} is not one of {', '.join(BACKGROUNDS)}")
    layout = {}
    shirt, skin = cfg.shirt_rgb, cfg.skin_rgb
    if cfg.background == "room":
        wall = wall_texture(room_rng, wall_extent_mm, wall_mm_per_texel, shirt, skin, True, cfg.wall_distractor_patches)
        floor = floor_texture(room_rng, floor_extent_mm, floor_mm_per_texel, True)
    else:
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 5]))
        layout["background"] = cfg.background
        if cfg.background == "photo":
            name = cfg.wall_photo or str(rng.choice(WALL_PHOTOS))
            tile_w = float(rng.uniform(*cfg.photo_tile_mm))
            offset = rng.uniform(0, tile_w, 2)
            wall = tiled_photo_texture(load_photo(name), wall_extent_mm, wall_mm_per_texel, tile_w, offset).copy()
            layout["wall_photo"] = dict(photo=name, tile_width_mm=round(tile_w, 3),
                                        offset_mm=[round(float(v), 3) for v in offset])
        else:
            wall = dense_clutter_texture(rng, wall_extent_mm, wall_mm_per_texel, shirt, skin)
            if cfg.background == "mixed":
                layout["wall_photos"] = photo_posters(rng, wall, wall_mm_per_texel, MIXED_PHOTO_COVERAGE)
        if cfg.background == "dense":
            floor = dense_clutter_texture(rng, floor_extent_mm, floor_mm_per_texel, shirt, skin)
        else:
            fname = str(rng.choice(FLOOR_PHOTOS))
            floor = tiled_photo_texture(load_photo(fname), floor_extent_mm, floor_mm_per_texel,
                                        float(rng.uniform(*FLOOR_TILE_MM)), rng.uniform(0, 500, 2))
            layout["floor_photo"] = fname
    if cfg.near_subject_patches > 0:
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 6]))
        wall = np.array(wall, np.uint8)
        layout["near_subject_patches"] = _near_subject_patches(
            rng, wall, wall_origin_mm, wall_mm_per_texel, kp, wall_z_mm, int(cfg.near_subject_patches), shirt, skin)
    return wall, floor, layout


def shade_distractor_colours(cfg: SceneConfig, distractors) -> None:
    """Spread the 3D distractors' colours (``rgb``, in place) around the shirt's and skin's hue by
    ``cfg.distractor_hue_jitter_deg`` (no change at 0), from a generator of their own."""
    deg = float(cfg.distractor_hue_jitter_deg)
    if deg <= 0 or not distractors:
        return
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 8]))
    for d in distractors:  # a handful of objects, once per scene
        c = near_colours(rng, d.rgb, 1, deg, (0.8, 1.1), (0.75, 1.2))[0]
        d.rgb = tuple(int(v) for v in np.clip(np.rint(c), 0, 255))
