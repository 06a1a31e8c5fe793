"""The settings of a synthetic scene (:class:`SceneConfig`, its levels) and the rig they describe.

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
* ``dense``: the whole back wall and the floor covered with dense procedural clutter
  (``background="dense"``: saturated rectangles and lines of all hues, shirt-hue blues and skin
  beiges among them; :mod:`torchmocap.synth.dense_clutter`), shirt- and skin-coloured patches on
  the wall right beside and behind the torso, three skin- and three shirt-coloured 3D
  distractors close beside the person in shades around those hues (two of them moving), and
  sensor noise between cluttered's and hard's. It carries none of hard's other sensor and rig
  effects (lighting drift, colour gains, motion blur, JPEG, rig motion), so that a table per
  failure mode measures dense clutter apart from them; combine them with overrides, e.g.
  ``SceneConfig.for_level("dense", motion_blur_samples=3, jpeg_quality=80)``.

Backgrounds (``background``, any level with ``clutter``): ``room`` (the procedural room above,
the default), ``dense``, ``photo`` (a real photograph from scikit-image's shipped images repeated
over the wall, a tinted texture photograph over the floor) or ``mixed`` (dense clutter with
framed photographs among it); :mod:`torchmocap.synth.backgrounds`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from torchmocap.geometry.camera import StereoRig
from torchmocap.geometry.rotations import axis_angle_to_matrix

__all__ = ["SCENE_LEVELS", "SceneConfig", "make_rig"]

SCENE_LEVELS = ("clean", "cluttered", "hard", "dense")


@dataclass(frozen=True)
class SceneConfig:
    """Every setting of a synthetic scene (all written to ``meta.yaml``)."""

    level: str = "clean"
    """``clean``, ``cluttered``, ``hard`` or ``dense``: the preset the other fields came from."""
    width: int = 320
    height: int = 240
    fps: float = 30.0
    seconds: float = 10.0
    """Clip length; a BVH clip shorter than this gives fewer frames."""
    seed: int = 0
    motion_seed: int | None = None
    """Variation of a procedural motion (None: the canonical motion)."""
    facing_deg: float = 0.0
    """BVH clips: the subject's initial facing, turned from facing the cameras about the vertical
    (degrees; positive: to the subject's left; 90 a side view, 180 the back to the cameras)."""
    travel: str = "auto"
    """BVH clips: ``keep`` the clip's own root travel (walks towards, away, sideways), ``remove``
    it (walks on the spot) or ``auto`` (remove when the pelvis travels over 2.5 m)."""
    start_s: float = 0.0
    """BVH clips: where in the clip the scene starts (s)."""
    # subject appearance (sRGB 0..255)
    shirt_rgb: tuple[int, int, int] = (30, 70, 200)
    skin_rgb: tuple[int, int, int] = (224, 172, 138)
    hair_rgb: tuple[int, int, int] = (58, 40, 27)
    trousers_rgb: tuple[int, int, int] = (46, 46, 54)
    # the person drawn from the seed (torchmocap.synth.body_variation; off: the fixed body above)
    randomise_body: bool = False
    """Draw the person from ``seed``: stature and segment ratios, cross-sections, shirt fit and
    sleeves, shirt, skin, hair and trouser colours and the light (they replace the colour and
    light fields), and ``subject.yaml`` given with measurement errors; all in ``meta.yaml``'s
    ``body``."""
    shirt_family: str = "any"
    """With ``randomise_body``: ``blue``, ``red``, ``green``, ``navy`` (dark, strong shading,
    shirt intensities about 0.05-0.42) or ``any`` (drawn); a shade of it is drawn."""
    shirt_fit: str = "any"
    """With ``randomise_body``: ``tight``, ``loose`` (wider torso and sleeves, hanging below the
    waist) or ``any`` (drawn, even odds)."""
    sleeves: str = "any"
    """With ``randomise_body``: ``long``, ``short`` (skin-coloured forearms) or ``any`` (60 % long)."""
    stature_range_mm: tuple[float, float] = (1500.0, 1950.0)
    """With ``randomise_body``: the drawn stature's range (uniform; the whole motion is scaled)."""
    limb_ratio_spread: float = 0.06
    """With ``randomise_body``: largest relative change of each segment length (shoulder width,
    torso, neck, upper arm, forearm, hand; hanging legs' thigh and shin)."""
    measurement_error_length: float = 0.04
    """With ``randomise_body``: largest relative error of the lengths in ``subject.yaml`` (uniform)."""
    measurement_error_width: float = 0.10
    """With ``randomise_body``: largest relative error of the widths and radii in ``subject.yaml``."""
    # rig (the paper's: 110 mm, ~44 deg horizontal view)
    baseline_mm: float = 110.0
    focal_px_at_320: float = 390.0
    focal_scale_left: tuple[float, float] = (1.0, 1.001)
    """(fx, fy) of the left camera relative to ``focal_px_at_320`` (scaled to the width)."""
    focal_scale_right: tuple[float, float] = (1.004, 1.005)
    """(fx, fy) of the right camera relative to ``focal_px_at_320``: the cameras differ a little."""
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
    wall_min_beyond_subject_mm: float = 1500.0
    """The back wall is at least this much farther from the camera than ``subject_distance_mm``."""
    floor_below_ankle_mm: float = 80.0
    """Floor below the ankle key points (mm; sole thickness and ankle height) for motions that
    do not place a floor themselves (procedural motions; BVH clips bring their own floor)."""
    texel_size_px: float = 0.8
    """Texel size of the wall and floor textures in pixels (wall: at the wall's depth, floor: at
    ``subject_distance_mm``); below 1 so that the textures stay sharp."""
    floor: bool = True
    clutter: bool = False
    skin_distractors: int = 0
    """Skin-coloured 3D objects (balls, lamps) beside the subject; half of them move."""
    shirt_distractors: int = 0
    """Shirt-coloured 3D objects beside the subject."""
    distractor_depth_range_mm: tuple[float, float] = (-200.0, 900.0)
    """Depth of each 3D distractor relative to the subject's mean depth (mm; positive: farther
    from the camera), drawn uniformly."""
    distractor_clearance_mm: float = 250.0
    """Least sideways distance (mm) of a 3D distractor's centre from the body's widest reach
    over the clip."""
    distractor_motion_mm: tuple[float, float, float] = (120.0, 100.0, 150.0)
    """Largest sinusoidal amplitude (x, y, z; mm, camera axes) of a moving 3D distractor."""
    distractor_period_range_s: tuple[float, float] = (5.0, 11.0)
    """Period (s) of the 3D distractors' sinusoidal motion, drawn uniformly."""
    wall_distractor_patches: int = 0
    """Extra skin- and shirt-coloured patches on the wall (hard)."""
    background: str = "room"
    """What covers the wall and floor when ``clutter`` is on: ``room``, ``dense``, ``photo`` or
    ``mixed`` (module docstring; :mod:`torchmocap.synth.backgrounds`), drawn from ``seed``."""
    wall_photo: str = ""
    """The wall photograph of a ``photo`` background (a name in
    ``torchmocap.synth.photo_textures.WALL_PHOTOS``; empty: drawn from ``seed``)."""
    photo_tile_mm: tuple[float, float] = (1200.0, 2400.0)
    """Range of the printed width (mm on the wall) of one repeat of the wall photograph."""
    near_subject_patches: int = 0
    """Shirt-hue and skin-coloured patches (alternately) on the wall (with ``clutter``) right
    beside and partly behind the torso, as the left camera sees it at the first frame and at the
    median position."""
    distractor_hue_jitter_deg: float = 0.0
    """Hue spread (deg) of the 3D distractors' colours around the shirt's and the skin's hue,
    with shade changes (0: as before, the colours with each channel scaled by 0.92..1.05)."""
    # light
    light_direction: tuple[float, float, float] = (-0.35, -0.55, -0.75)
    ambient: float = 0.45
    diffuse: float = 0.65
    lighting_drift: float = 0.0
    """Relative amplitude of the slow brightness / colour / direction drift."""
    lighting_drift_periods_s: tuple[float, float, float, float] = (7.3, 11.1, 13.7, 9.4)
    """Periods (s) of the drift of the ambient term, the diffuse term, the light direction and
    the colour tint (incommensurate, so the light never repeats within a clip)."""
    # sensor
    optical_blur_sigma_px: float = 0.5
    noise_sigma: float = 0.0
    """Gaussian sensor noise (0..255 units)."""
    gain_mismatch: float = 0.0
    """Per-camera, per-channel colour gain spread (relative)."""
    motion_blur_samples: int = 1
    """Most body samples over the exposure (motion blur); frames with little motion use fewer."""
    motion_blur_step_px: float = 2.0
    """Image motion (px) of the fastest key point between two body samples of the motion blur:
    a frame uses ``1 + ceil(motion / step)`` samples, at most ``motion_blur_samples``."""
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
            "dense": dict(clutter=True, background="dense", near_subject_patches=8, skin_distractors=3,
                          shirt_distractors=3, distractor_clearance_mm=120.0, distractor_hue_jitter_deg=12.0,
                          noise_sigma=3.0),
        }
        if level not in presets:
            raise ValueError(f"unknown scene level {level!r} (known: {', '.join(SCENE_LEVELS)})")
        return SceneConfig(level=level, **{**presets[level], **overrides})

    @staticmethod
    def from_dict(data: dict) -> "SceneConfig":
        """Inverse of :meth:`to_dict` (e.g. ``meta.yaml``'s ``scene``): regenerates a scene.
        Settings the dict lacks (a ``meta.yaml`` written before they existed) take their
        defaults.

        Raises:
            ValueError: naming an unknown key.
        """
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


def make_rig(cfg: SceneConfig) -> StereoRig:
    """The scene's calibrated :class:`torchmocap.geometry.camera.StereoRig` (slightly toed, mild distortion)."""
    s = cfg.width / 320.0
    f = cfg.focal_px_at_320 * s
    ox, oy = (o * s for o in cfg.principal_offset_px_at_320)
    cx, cy = (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0
    (fx1, fy1), (fx2, fy2) = cfg.focal_scale_left, cfg.focal_scale_right
    K1 = [[f * fx1, 0.0, cx + ox], [0.0, f * fy1, cy + oy], [0.0, 0.0, 1.0]]
    K2 = [[f * fx2, 0.0, cx - ox], [0.0, f * fy2, cy - oy], [0.0, 0.0, 1.0]]
    R = axis_angle_to_matrix(np.radians(cfg.right_rotation_deg))
    T = [-cfg.baseline_mm, cfg.right_offset_mm[0], cfg.right_offset_mm[1]]
    return StereoRig.create(K1, list(cfg.distortion_left), K2, list(cfg.distortion_right), R, T,
                            cfg.width, cfg.height)
