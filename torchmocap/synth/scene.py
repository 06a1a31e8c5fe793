"""Synthetic stereo scenes with ground truth, written as recorded-sequence folders (DESIGN.md §5, §6).

>>> from torchmocap.synth.scene import SceneConfig
>>> SceneConfig.for_level("hard", seed=3).motion_blur_samples
3

Levels:

* ``clean``: plain light-grey wall and floor, constant light, no sensor effects.
* ``cluttered``: a textured back wall (wood, beige patches, posters, stripes, rectangles) and a
  textured floor, generated per seed in millimetres on the wall plane, so both cameras see
  consistent parallax; mild sensor noise.
* ``hard``: clutter plus skin-coloured and shirt-coloured distractors (wall patches and 3D
  objects, some moving), lighting drift, stronger noise, per-camera colour gains, motion blur,
  JPEG artefacts and a slowly moving camera rig.

Every random choice comes from ``numpy.random.Generator`` objects seeded from the scene seed
(per frame and camera for the noise), so the same seed writes byte-identical files.

World frame: the rig's rest frame = the left camera frame of the calibration at frame 0. The
ground truth (``truth/joints.csv``) is in the left camera frame *at each frame*; with a moving
rig ``truth/rig.csv`` gives that frame's ``T_cam_world`` (row-major R, then t in mm), and
``truth/poses.csv`` holds the body-model DOFs expressed in the same per-frame camera frame.
"""
from __future__ import annotations

import colorsys
import csv
import io
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from torchmocap.synth.render import (KEYPOINT_NAMES, Appearance, Backdrop, BodyShape, Ellipsoid, Lighting, PART, RoundCone,
                     StereoRenderer, body_primitives, rig_cameras)

__all__ = ["SCENE_LEVELS", "SceneConfig", "Scene", "make_scene", "build_scene", "make_rig",
           "wall_texture", "floor_texture", "contact_sheet", "RENDERER_VERSION"]

SCENE_LEVELS = ("clean", "cluttered", "hard")
RENDERER_VERSION = "raycast-1"


@dataclass(frozen=True)
class SceneConfig:
    """Every setting of a synthetic scene (all written to ``meta.yaml``)."""

    level: str = "clean"
    """``clean``, ``cluttered`` or ``hard``: the preset the other fields came from."""
    width: int = 320
    height: int = 240
    fps: float = 30.0
    seconds: float = 10.0
    """Clip length; a BVH clip shorter than this gives fewer frames."""
    seed: int = 0
    motion_seed: int | None = None
    """Variation of a procedural motion (None: the canonical motion)."""
    # subject appearance (sRGB 0..255)
    shirt_rgb: tuple[int, int, int] = (30, 70, 200)
    skin_rgb: tuple[int, int, int] = (224, 172, 138)
    hair_rgb: tuple[int, int, int] = (58, 40, 27)
    trousers_rgb: tuple[int, int, int] = (46, 46, 54)
    # rig (the paper's: 110 mm, ~44 deg horizontal view)
    baseline_mm: float = 110.0
    focal_px_at_320: float = 390.0
    principal_offset_px_at_320: tuple[float, float] = (1.8, -1.2)
    """Principal point minus the image centre, left camera (the right one gets the negative)."""
    right_rotation_deg: tuple[float, float, float] = (0.25, -0.9, 0.15)
    """Rotation vector of R (X_right = R X_left + T): the cameras are not exactly parallel."""
    right_offset_mm: tuple[float, float] = (0.8, -1.5)
    """T's y and z (mm); T = (-baseline, y, z)."""
    distortion_left: tuple[float, float, float, float, float] = (-0.045, 0.030, 0.0006, -0.0004, 0.0)
    distortion_right: tuple[float, float, float, float, float] = (-0.040, 0.024, -0.0005, 0.0003, 0.0)
    # room
    subject_distance_mm: float = 2500.0
    wall_gap_mm: float = 1800.0
    """Back wall distance behind the farthest key point of the clip."""
    floor: bool = True
    clutter: bool = False
    skin_distractors: int = 0
    """Skin-coloured 3D objects (balls, lamps) beside the subject; half of them move."""
    shirt_distractors: int = 0
    """Shirt-coloured 3D objects beside the subject."""
    wall_distractor_patches: int = 0
    """Extra skin- and shirt-coloured patches on the wall (hard)."""
    # light
    light_direction: tuple[float, float, float] = (-0.35, -0.55, -0.75)
    ambient: float = 0.45
    diffuse: float = 0.65
    lighting_drift: float = 0.0
    """Relative amplitude of the slow brightness / colour / direction drift."""
    # sensor
    optical_blur_sigma_px: float = 0.5
    noise_sigma: float = 0.0
    """Gaussian sensor noise (0..255 units)."""
    gain_mismatch: float = 0.0
    """Per-camera, per-channel colour gain spread (relative)."""
    motion_blur_samples: int = 1
    """Most body samples over the exposure (motion blur); frames with little motion use fewer."""
    exposure_frames: float = 0.6
    """Exposure time in frame intervals (motion blur spans it, centred on the frame time)."""
    jpeg_quality: int = 0
    """JPEG round trip before the PNG is written (0: none)."""
    rig_motion_mm: float = 0.0
    rig_motion_deg: float = 0.0
    rig_motion_period_s: float = 9.0
    supersample: int = 1

    @staticmethod
    def for_level(level: str, **overrides) -> "SceneConfig":
        """The preset for ``level`` with ``overrides`` applied (field names as above)."""
        presets = {
            "clean": dict(),
            "cluttered": dict(clutter=True, noise_sigma=1.5),
            "hard": dict(clutter=True, skin_distractors=2, shirt_distractors=1, wall_distractor_patches=3,
                         lighting_drift=0.18, noise_sigma=4.0, gain_mismatch=0.03, motion_blur_samples=3,
                         jpeg_quality=80, rig_motion_mm=35.0, rig_motion_deg=1.8),
        }
        if level not in presets:
            raise ValueError(f"unknown scene level {level!r} (known: {', '.join(SCENE_LEVELS)})")
        return SceneConfig(level=level, **{**presets[level], **overrides})

    @staticmethod
    def from_dict(data: dict) -> "SceneConfig":
        """Inverse of :meth:`to_dict` (e.g. ``meta.yaml``'s ``scene``): regenerates a scene.

        Raises:
            ValueError: naming an unknown key.
        """
        from dataclasses import fields

        known = {f.name: f for f in fields(SceneConfig)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"unknown scene setting(s): {', '.join(unknown)}")
        return SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def to_dict(self) -> dict:
        out = {}
        for k, v in asdict(self).items():
            out[k] = list(v) if isinstance(v, tuple) else v
        return out


def _rodrigues(rvec) -> np.ndarray:
    r = np.asarray(rvec, dtype=np.float64)
    th = np.linalg.norm(r)
    if th < 1e-15:
        return np.eye(3)
    k = r / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * Kx @ Kx


def make_rig(cfg: SceneConfig):
    """The scene's calibrated :class:`torchmocap.geometry.camera.StereoRig` (slightly toed, mild distortion)."""
    from torchmocap.geometry.camera import StereoRig

    s = cfg.width / 320.0
    f = cfg.focal_px_at_320 * s
    ox, oy = (o * s for o in cfg.principal_offset_px_at_320)
    cx, cy = (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0
    K1 = [[f, 0.0, cx + ox], [0.0, f * 1.001, cy + oy], [0.0, 0.0, 1.0]]
    K2 = [[f * 1.004, 0.0, cx - ox], [0.0, f * 1.005, cy - oy], [0.0, 0.0, 1.0]]
    R = _rodrigues(np.radians(cfg.right_rotation_deg))
    T = [-cfg.baseline_mm, cfg.right_offset_mm[0], cfg.right_offset_mm[1]]
    return StereoRig.create(K1, list(cfg.distortion_left), K2, list(cfg.distortion_right), R, T,
                            cfg.width, cfg.height)


# ---------------------------------------------------------------------------------------------
# Procedural textures (millimetre layouts, rasterised at a texel size)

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
    import cv2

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
    import cv2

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


# ---------------------------------------------------------------------------------------------
# The scene

def _orthonormalize(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    out = U @ Vt
    if np.linalg.det(out) < 0:
        U[:, -1] *= -1
        out = U @ Vt
    return out


@dataclass
class _Distractor:
    kind: str  # "ball", "lamp", "cushion", "box"
    part: int
    rgb: tuple[int, int, int]
    center: np.ndarray
    radii: np.ndarray
    amplitude_mm: np.ndarray
    period_s: float
    phase: float

    def primitive(self, t: float):
        c = self.center + self.amplitude_mm * math.sin(2 * math.pi * t / self.period_s + self.phase)
        alb = np.asarray(self.rgb, float) / 255.0
        if self.kind == "box":  # a rounded box: a flat fat capsule
            a = c - np.array([self.radii[0], 0.0, 0.0])
            b = c + np.array([self.radii[0], 0.0, 0.0])
            return RoundCone(a, b, self.radii[1], self.radii[1], self.part, alb,
                             warp=np.diag([1.0, 1.0, self.radii[1] / self.radii[2]]))
        return Ellipsoid(c, np.eye(3), self.radii, self.part, alb)

    def describe(self) -> dict:
        return dict(kind=self.kind, rgb=list(self.rgb), center_mm=[round(float(v), 3) for v in self.center],
                    radii_mm=[round(float(v), 3) for v in self.radii],
                    amplitude_mm=[round(float(v), 3) for v in self.amplitude_mm],
                    period_s=round(self.period_s, 4), phase=round(self.phase, 4))


class Scene:
    """A built scene: rig, renderer, body appearance, distractors, rig motion and lighting.

    Use :func:`build_scene`; :meth:`render_frame` gives the stereo images of one frame,
    :meth:`truth_joints` the ground truth in that frame's left camera frame.
    """

    def __init__(self, cfg: SceneConfig, motion, rig, renderer: StereoRenderer, shape: BodyShape,
                 appearance: Appearance, distractors: list, leg_keypoints: np.ndarray | None,
                 layout: dict, rng_seed_seq):
        self.cfg = cfg
        self.motion = motion
        self.rig = rig
        self.renderer = renderer
        self.shape = shape
        self.appearance = appearance
        self.distractors = distractors
        self.layout = layout
        self._seed_seq = rng_seed_seq
        self.keypoints = motion.keypoints_mm.detach().cpu().double().numpy()  # [T, 11, 3] world
        self.head_axes = motion.head_axes.detach().cpu().double().numpy()  # [T, 3, 3]
        self.legs = leg_keypoints  # [T, 6, 3] or None
        _, poses = rig_cameras(rig)
        self._T_cam_rig = poses  # [2, 4, 4]: left identity, right (R, T)
        g = np.random.default_rng(np.random.SeedSequence([cfg.seed, 101]))
        self._rig_phase = g.uniform(0, 2 * np.pi, 6)
        self._light_phase = g.uniform(0, 2 * np.pi, 5)
        self.gains = 1.0 + cfg.gain_mismatch * np.clip(g.normal(size=(2, 3)), -2, 2)

    @property
    def num_frames(self) -> int:
        return self.keypoints.shape[0]

    # -- time-continuous parts ------------------------------------------------------------

    def T_rig_world(self, t: float) -> np.ndarray:
        """``[4, 4]`` world -> left camera at time t (identity at t = 0)."""
        cfg = self.cfg
        T = np.eye(4)
        if cfg.rig_motion_mm <= 0 and cfg.rig_motion_deg <= 0:
            return T
        periods = cfg.rig_motion_period_s * np.array([1.0, 1.37, 0.83, 1.19, 0.91, 1.61])
        wave = np.sin(2 * np.pi * t / periods + self._rig_phase) - np.sin(self._rig_phase)
        rot = np.radians(cfg.rig_motion_deg) * wave[:3] * np.array([0.6, 1.0, 0.3])  # pitch, yaw, roll
        trans = cfg.rig_motion_mm * wave[3:] * np.array([1.0, 0.5, 0.8])
        T[:3, :3] = _rodrigues(rot)
        T[:3, 3] = trans
        return T

    def T_cam_world(self, t: float) -> np.ndarray:
        """``[2, 4, 4]`` world -> each camera at time t."""
        return self._T_cam_rig @ self.T_rig_world(t)

    def lighting(self, t: float) -> Lighting:
        cfg = self.cfg
        a = cfg.lighting_drift
        if a <= 0:
            return Lighting(cfg.light_direction, cfg.ambient, cfg.diffuse)
        ph = self._light_phase
        amb = cfg.ambient * (1 + a * math.sin(2 * math.pi * t / 7.3 + ph[0]))
        dif = cfg.diffuse * (1 + a * math.sin(2 * math.pi * t / 11.1 + ph[1]))
        ang = a * 1.2 * math.sin(2 * math.pi * t / 13.7 + ph[2])
        d = np.asarray(cfg.light_direction, float)
        R = _rodrigues([0.0, ang, 0.3 * ang])
        tint = 1 + 0.4 * a * math.sin(2 * math.pi * t / 9.4 + ph[3])
        color = (tint, 1.0, 2.0 - tint)
        return Lighting(tuple(R @ d), amb, dif, color)

    def _interp(self, arr: np.ndarray, ft: float) -> np.ndarray:
        n = arr.shape[0]
        ft = min(max(ft, 0.0), n - 1.0)
        i0 = int(math.floor(ft))
        i1 = min(i0 + 1, n - 1)
        w = ft - i0
        return arr[i0] * (1 - w) + arr[i1] * w

    def primitives(self, ft: float) -> list:
        """Body + distractors at fractional frame ``ft``."""
        kp = self._interp(self.keypoints, ft)
        if self.legs is not None:
            kp = np.concatenate((kp, self._interp(self.legs, ft)), 0)
        ha = _orthonormalize(self._interp(self.head_axes, ft))
        prims = body_primitives(kp, self.shape, self.appearance, head_axes=ha)
        t = ft / self.cfg.fps
        prims += [d.primitive(t) for d in self.distractors]
        return prims

    # -- frames ---------------------------------------------------------------------------

    def blur_samples(self, i: int) -> int:
        """Body samples over frame i's exposure: enough for ~2 px between samples, at most
        ``motion_blur_samples`` (1: no motion blur)."""
        cfg = self.cfg
        S_max = max(1, int(cfg.motion_blur_samples))
        if S_max == 1:
            return 1
        a = self._interp(self.keypoints, i - 0.5 * cfg.exposure_frames)
        b = self._interp(self.keypoints, i + 0.5 * cfg.exposure_frames)
        f = float(self.rig.left.K[0, 0])
        z = np.maximum(0.5 * (a[:, 2] + b[:, 2]), 100.0)
        px = float(np.max(np.linalg.norm(b - a, axis=1) * f / z))
        return int(min(S_max, 1 + math.ceil(px / 2.0)))

    def render_frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i`` -> (left, right) uint8 RGB ``[H, W, 3]``, sensor effects included."""
        import cv2

        cfg = self.cfg
        S = self.blur_samples(i)
        offsets = [0.0] if S == 1 else list(np.linspace(-0.5, 0.5, S) * cfg.exposure_frames)
        acc = None
        # the rig moves slowly: one rig pose and light per frame; the body is sampled over the exposure
        T_cw = self.T_cam_world(i / cfg.fps)
        light = self.lighting(i / cfg.fps)
        for off in offsets:
            res = self.renderer.render(self.primitives(i + off), T_cw, light)
            acc = res.rgb if acc is None else acc + res.rgb
        rgb = acc / len(offsets)
        out = []
        for c in range(2):
            img = rgb[c] * self.gains[c].astype(np.float32)
            if cfg.optical_blur_sigma_px > 0:
                img = cv2.GaussianBlur(img, (0, 0), cfg.optical_blur_sigma_px)
            if cfg.noise_sigma > 0:
                g = np.random.default_rng(self._seed_seq.spawn_key_for(i, c))
                img = img + g.normal(0.0, cfg.noise_sigma, img.shape).astype(np.float32)
            img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
            if cfg.jpeg_quality > 0:
                ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)])
                img = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
            out.append(np.ascontiguousarray(img))
        return out[0], out[1]

    def truth_joints(self, i: int) -> np.ndarray:
        """``[11, 3]`` key points in the left camera frame at frame i (mm)."""
        T = self.T_rig_world(i / self.cfg.fps)
        return self.keypoints[i] @ T[:3, :3].T + T[:3, 3]

    def truth_poses(self) -> np.ndarray:
        """``[T, D]`` body-model DOFs with the root expressed in each frame's left camera frame."""
        q = self.motion.q.detach().cpu().double().numpy().copy()
        if self.cfg.rig_motion_mm <= 0 and self.cfg.rig_motion_deg <= 0:
            return q
        import torch
        from torchmocap.body import BodyModel
        from torchmocap.body.skeleton import R_CAMERA_BODY

        names = list(self.motion.dof_names)
        ix = [names.index(n) for n in ("root_tx", "root_ty", "root_tz", "root_yaw", "root_pitch", "root_roll")]
        model = BodyModel(self.motion.subject, kind=self.motion.kind)
        with torch.no_grad():
            pose = model.forward(torch.as_tensor(q, dtype=torch.float32))
        Rwp = pose.link_poses[:, model.link_names.index("pelvis"), :3, :3].double().numpy()
        Rb = np.asarray(R_CAMERA_BODY, float)
        out = q.copy()
        for i in range(q.shape[0]):
            T = self.T_rig_world(i / self.cfg.fps)
            p = T[:3, :3] @ q[i, ix[:3]] + T[:3, 3]
            M = Rb.T @ T[:3, :3] @ _orthonormalize(Rwp[i])
            yaw = math.atan2(M[1, 0], M[0, 0])
            pitch = -math.asin(max(-1.0, min(1.0, M[2, 0])))
            roll = math.atan2(M[2, 1], M[2, 2])
            out[i, ix] = [*p, yaw, pitch, roll]
        with torch.no_grad():
            kp = model.forward(torch.as_tensor(out, dtype=torch.float64).float()).keypoints_mm.double().numpy()
        ref = np.stack([self.truth_joints(i) for i in range(q.shape[0])])
        err = np.abs(kp - ref).max()
        if err > 1.0:
            raise RuntimeError(f"root re-expression in the moving camera frame is off by {err:.2f} mm")
        return out


class _SeedSeq:
    def __init__(self, seed: int):
        self.seed = int(seed)

    def spawn_key_for(self, frame: int, cam: int) -> np.random.SeedSequence:
        return np.random.SeedSequence([self.seed, 7, int(frame), int(cam)])


def _load_motion(spec, cfg: SceneConfig):
    from torchmocap.synth.motion import load_motion

    if str(spec).startswith("procedural:"):
        return load_motion(str(spec), fps=cfg.fps, seconds=cfg.seconds, seed=cfg.motion_seed)
    return load_motion(str(spec), fps=cfg.fps, seconds=cfg.seconds)


def build_scene(cfg: SceneConfig, motion) -> Scene:
    """Lay out the room for ``motion`` (a :class:`torchmocap.synth.motion.Motion`) and build
    the renderer; all randomness from ``cfg.seed``."""
    rig = make_rig(cfg)
    cams, _ = rig_cameras(rig)
    kp = motion.keypoints_mm.detach().cpu().double().numpy()
    legs = None
    if motion.target_keypoints_mm is not None and motion.target_names is not None:
        names = list(motion.target_names)
        leg_names = KEYPOINT_NAMES[11:]
        if all(n in names for n in leg_names):
            legs = np.asarray(motion.target_keypoints_mm, dtype=np.float64)[:, [names.index(n) for n in leg_names]]
    shape = BodyShape.from_subject(motion.subject)
    f = float(cams[0].K[0, 0])
    zmax = float(np.nanmax(kp[..., 2]))
    wall_z = max(zmax + cfg.wall_gap_mm, cfg.subject_distance_mm + 1500.0)
    if motion.T_cam_stage is not None:  # the stage's origin is on the floor
        floor_y = float(np.asarray(motion.T_cam_stage)[1, 3])
    elif legs is not None:
        floor_y = float(np.nanpercentile(legs[..., 1], 95)) + 80.0
    else:
        floor_y = float(np.nanmedian(kp[:, 0, 1])) + 0.06 * shape.torso_length + shape.thigh_length \
            + shape.shin_length + 80.0
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    # wall and floor areas seen by both cameras, with margins for rig motion
    half_w = wall_z * (cfg.width / 2.0) / f * 1.25 + 4 * cfg.rig_motion_mm + 400.0
    top = -wall_z * (cfg.height / 2.0) / f * 1.3 - 4 * cfg.rig_motion_mm - 300.0
    wall_extent = (2 * half_w, floor_y - top + 50.0)
    wall_mmpt = wall_z / f * 0.8
    floor_mmpt = cfg.subject_distance_mm / f * 0.8
    floor_extent = (2 * half_w, wall_z + 100.0)
    if cfg.clutter:
        wall_tex = wall_texture(rng, wall_extent, wall_mmpt, cfg.shirt_rgb, cfg.skin_rgb, True,
                                cfg.wall_distractor_patches)
        floor_tex = floor_texture(rng, floor_extent, floor_mmpt, True)
    else:  # plain light grey
        wall_tex = floor_tex = None
    backdrop = Backdrop(wall_z_mm=wall_z, wall_texture=wall_tex, wall_origin_mm=(-half_w, top),
                        wall_mm_per_texel=wall_mmpt, floor_y_mm=floor_y if cfg.floor else None,
                        floor_texture=floor_tex, floor_origin_mm=(-half_w, 0.0), floor_mm_per_texel=floor_mmpt)
    renderer = StereoRenderer(cams, backdrop, supersample=cfg.supersample)
    appearance = Appearance(shirt_rgb=tuple(cfg.shirt_rgb), skin_rgb=tuple(cfg.skin_rgb),
                            hair_rgb=tuple(cfg.hair_rgb), trousers_rgb=tuple(cfg.trousers_rgb))
    # distractors beside the subject, inside the view, away from the body's sweep
    distractors = []
    x_mean = float(np.nanmean(kp[..., 0]))
    x_reach = float(np.nanmax(np.abs(kp[..., 0] - x_mean)))
    z_mean = float(np.nanmean(kp[..., 2]))
    y_head = float(np.nanmin(kp[:, 2, 1]))
    for k in range(cfg.skin_distractors + cfg.shirt_distractors):
        skin = k < cfg.skin_distractors
        side = 1.0 if k % 2 == 0 else -1.0
        z = z_mean + rng.uniform(-200.0, 900.0)
        view_half = z * (cfg.width / 2.0) / f
        lo = min(x_reach + 250.0, view_half * 0.8)
        x = x_mean + side * rng.uniform(lo, max(lo + 1.0, view_half * 0.92))
        y = rng.uniform(y_head - 100.0, floor_y - 700.0)
        moving = skin and k % 2 == 1 or (not skin and k % 3 == 2)
        amp = np.array([rng.uniform(-120, 120), rng.uniform(-100, 100), rng.uniform(-150, 150)]) if moving else np.zeros(3)
        if skin:
            kind = "ball" if k % 2 == 0 else "lamp"
            r = rng.uniform(55.0, 95.0)
            radii = np.array([r, r, r]) if kind == "ball" else np.array([r, 1.3 * r, r])
            rgb = tuple(int(np.clip(c * rng.uniform(0.92, 1.05), 0, 255)) for c in cfg.skin_rgb)
            part = PART["skin_distractor"]
        else:
            kind = "box" if k % 2 == 0 else "cushion"
            radii = np.array([rng.uniform(80, 160), rng.uniform(60, 110), rng.uniform(40, 90)])
            rgb = tuple(int(np.clip(c * rng.uniform(0.92, 1.05), 0, 255)) for c in cfg.shirt_rgb)
            part = PART["shirt_distractor"]
        distractors.append(_Distractor(kind, part, rgb, np.array([x, y, z]), radii, amp,
                                       float(rng.uniform(5.0, 11.0)), float(rng.uniform(0, 2 * np.pi))))
    layout = dict(wall_z_mm=round(wall_z, 3), floor_y_mm=round(floor_y, 3) if cfg.floor else None,
                  wall_extent_mm=[round(v, 3) for v in wall_extent], wall_mm_per_texel=round(wall_mmpt, 4),
                  floor_mm_per_texel=round(floor_mmpt, 4),
                  legs="mocap key points" if legs is not None else "hanging straight down")
    return Scene(cfg, motion, rig, renderer, shape, appearance, distractors, legs, layout, _SeedSeq(cfg.seed))


# ---------------------------------------------------------------------------------------------
# Writing a sequence folder

def contact_sheet(frames: list[tuple[int, np.ndarray, np.ndarray]], path, title: str = "") -> None:
    """Write a PNG grid of (index, left, right) stereo pairs, two pairs per row."""
    import cv2

    tiles = []
    for i, left, right in frames:
        pair = np.concatenate((left, np.full((left.shape[0], 4, 3), 255, np.uint8), right), 1)[..., ::-1].copy()
        cv2.putText(pair, f"{i}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(pair, f"{i}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(pair)
    if len(tiles) % 2:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate((a, np.full((a.shape[0], 8, 3), 255, np.uint8), b), 1) for a, b in zip(tiles[::2], tiles[1::2])]
    sheet = np.concatenate([np.concatenate((r, np.full((6, r.shape[1], 3), 255, np.uint8)), 0) for r in rows], 0)
    if title:
        bar = np.full((22, sheet.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        sheet = np.concatenate((bar, sheet), 0)
    cv2.imwrite(str(path), sheet)


def _plain(x):
    """numpy scalars / arrays / tuples -> plain Python for yaml.safe_dump."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x)
    return x


def _fmt(v: float) -> str:
    return f"{v:.4f}"


def make_scene(motion_spec, level: str = "clean", seconds: float = 10.0, seed: int = 0, out_dir="scene",
               width: int = 320, height: int = 240, fps: float = 30.0, *, motion=None,
               contact_sheet_frames: int = 0, progress=None, config: SceneConfig | None = None,
               **overrides) -> Path:
    """Render a synthetic stereo sequence folder (DESIGN.md §5) with ground truth.

    Args:
        motion_spec: ``"procedural:NAME"`` or a ``.bvh`` path (see ``synth.motion.load_motion``).
        level: ``clean``, ``cluttered`` or ``hard``.
        seconds, seed, width, height, fps: scene settings (``SceneConfig`` fields).
        out_dir: the sequence folder (created; existing frame files are replaced).
        motion: a preloaded Motion for ``motion_spec`` (skips loading; must match fps).
        contact_sheet_frames: when > 0, also write ``contact_sheet.png`` with that many frames.
        progress: optional callable ``(frame_index, num_frames)``.
        config: a complete :class:`SceneConfig` (e.g. ``SceneConfig.from_dict(meta["scene"])``
            to regenerate a folder); then level, seconds, seed, width, height, fps and
            overrides are ignored.
        overrides: other :class:`SceneConfig` fields.
    Returns:
        the folder's path. Files: calib.yaml, left/NNNNNN.png, right/NNNNNN.png, subject.yaml,
        meta.yaml, truth/joints.csv, truth/poses.csv, truth/rig.csv (and contact_sheet.png).
    """
    import cv2
    import yaml

    from torchmocap.body import save_subject
    from torchmocap.geometry.camera import save_calib

    if config is not None:
        cfg = config
    else:
        cfg = SceneConfig.for_level(level, width=int(width), height=int(height), fps=float(fps),
                                    seconds=float(seconds), seed=int(seed), **overrides)
    if motion is None:
        motion = _load_motion(motion_spec, cfg)
    elif abs(motion.fps - cfg.fps) > 1e-9:
        raise ValueError(f"motion fps {motion.fps} != scene fps {cfg.fps}")
    scene = build_scene(cfg, motion)
    out = Path(out_dir)
    for sub in ("left", "right", "truth"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for sub in ("left", "right"):
        for old in (out / sub).glob("*.png"):
            old.unlink()
    save_calib(scene.rig, out / "calib.yaml")
    save_subject(motion.subject, out / "subject.yaml")
    n = scene.num_frames
    sheet_idx = set()
    if contact_sheet_frames > 0:
        sheet_idx = {int(round(v)) for v in np.linspace(0, n - 1, min(contact_sheet_frames, n))}
    sheet = []
    for i in range(n):
        left, right = scene.render_frame(i)
        cv2.imwrite(str(out / "left" / f"{i:06d}.png"), left[..., ::-1])
        cv2.imwrite(str(out / "right" / f"{i:06d}.png"), right[..., ::-1])
        if i in sheet_idx:
            sheet.append((i, left, right))
        if progress is not None:
            progress(i, n)
    # ground truth
    names = list(KEYPOINT_NAMES[:11])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "joint", "x_mm", "y_mm", "z_mm"])
    rig_rows = []
    for i in range(n):
        J = scene.truth_joints(i)
        for j, name in enumerate(names):
            w.writerow([i, name, *(_fmt(v) for v in J[j])])
        T = scene.T_rig_world(i / cfg.fps)
        rig_rows.append([i, *(f"{v:.9f}" for v in T[:3, :3].ravel()), *(_fmt(v) for v in T[:3, 3])])
    (out / "truth" / "joints.csv").write_text(buf.getvalue())
    q = scene.truth_poses()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", *motion.dof_names])
    for i in range(n):
        w.writerow([i, *(f"{v:.6f}" for v in q[i])])
    (out / "truth" / "poses.csv").write_text(buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", *[f"r{a}{b}" for a in range(3) for b in range(3)], "tx_mm", "ty_mm", "tz_mm"])
    w.writerows(rig_rows)
    (out / "truth" / "rig.csv").write_text(buf.getvalue())
    # meta: everything needed to regenerate the folder
    info = {}
    for k, v in (motion.info or {}).items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            info[k] = v
    meta = dict(
        fps=cfg.fps, num_frames=n, generator="torchmocap.synth.scene", renderer=RENDERER_VERSION,
        source_motion=dict(spec=str(motion_spec), source=str(motion.source), kind=motion.kind,
                           motion_seed=cfg.motion_seed, info=info,
                           fit_residual_mm=None if motion.fit_residual_mm is None else
                           {k: round(float(v), 3) for k, v in motion.fit_residual_mm.items()}),
        seed=cfg.seed, level=cfg.level, scene=cfg.to_dict(), layout=scene.layout,
        distractors=[d.describe() for d in scene.distractors],
        camera_gains=[[round(float(g), 6) for g in row] for row in scene.gains],
        rig_moving=bool(cfg.rig_motion_mm > 0 or cfg.rig_motion_deg > 0),
        truth=dict(joints="truth/joints.csv: left camera frame at each frame (mm)",
                   poses="truth/poses.csv: body-model DOFs, root in the left camera frame at each frame",
                   rig="truth/rig.csv: T_cam_world of the left camera per frame (world = rig at frame 0)",
                   joint_names=names, dof_names=list(motion.dof_names)),
        body_shape={k: (list(v) if isinstance(v, tuple) else round(float(v), 4)) for k, v in asdict(scene.shape).items()},
    )
    (out / "meta.yaml").write_text(yaml.safe_dump(_plain(meta), sort_keys=False))
    if sheet:
        contact_sheet(sheet, out / "contact_sheet.png",
                      f"{Path(str(motion_spec)).name} | {cfg.level} | seed {cfg.seed} | {cfg.width}x{cfg.height} @ {cfg.fps:g} Hz")
    return out
