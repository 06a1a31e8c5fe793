"""Domain randomisation of the synthetic person: a body that is not the tracker's model.

:func:`draw_body` draws, from the scene seed, everything about the person that the fixed levels
keep constant: stature and segment-length ratios, cross-sections (torso width and depth, chest,
belly, shoulders, arms, neck, head, hands, legs), the shirt's cut (tight or loose, long or short
sleeves), shirt colour by family and shade, skin, hair and trouser colours, the light, and the
errors of the measurements the tracker is given. :func:`vary_motion` makes the motion's key
points follow the drawn lengths; :meth:`BodyDraw.scene_config` puts the drawn colours and light
into the scene settings. Used by :func:`torchmocap.synth.scene_build.build_scene` when
``SceneConfig.randomise_body`` is set; :meth:`BodyDraw.describe` goes to ``meta.yaml``.

Lengths follow the joints: the uniform scale (stature) is applied to the whole motion about the
floor point below the subject (root translation, the mapped BVH key points and every length, so
forward kinematics gives exactly the scaled key points and the feet stay on the floor); the
segment ratios change the upper-body lengths only (the legs of a BVH clip are its own mapped key
points). Widths and thicknesses vary freely.
"""
from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.synth.avatar import BodyShape, Clothing

__all__ = ["SHIRT_FAMILIES", "LENGTH_KEYS", "WIDTH_KEYS", "BodyDraw", "draw_body", "vary_motion", "stature_mm"]

SHIRT_FAMILIES = ("blue", "red", "green", "navy")
"""Shirt colour families; ``navy`` is dark with strong shading."""
_FAMILY_HSV = {  # hue (deg) range, saturation range, value range (of the albedo, 0..1)
    "blue": ((205.0, 235.0), (0.6, 0.9), (0.6, 0.85)),
    "red": ((-12.0, 8.0), (0.6, 0.9), (0.55, 0.85)),
    "green": ((95.0, 150.0), (0.5, 0.85), (0.45, 0.75)),
    "navy": ((215.0, 235.0), (0.55, 0.75), (0.5, 0.62)),
}
NAVY_INTENSITY_SPAN = (0.05, 0.42)
"""HSI intensity (mean of R, G, B over 255) of a navy shirt in shadow (ambient only) and facing
the light: the lighting of a navy draw is solved for it (within +-10 %)."""
_SKIN_PALETTE = np.array([(241, 204, 178), (224, 172, 138), (198, 140, 102), (160, 104, 70), (112, 72, 50)], float)
_HAIR_PALETTE = ((25, 20, 18), (58, 40, 27), (96, 66, 40), (170, 136, 90), (130, 126, 122))
_TROUSER_PALETTE = ((46, 46, 54), (30, 30, 32), (62, 56, 48), (40, 48, 70), (88, 84, 76))
LENGTH_KEYS = ("shoulder_width", "torso_length", "neck_to_head", "upper_arm_length", "forearm_length",
               "hand_length", "hip_width", "thigh_length", "shin_length")
"""Measurements given with the length error (``SceneConfig.measurement_error_length``)."""
WIDTH_KEYS = ("head_radius", "torso_radius", "torso_depth_radius", "upper_arm_radius", "forearm_radius",
              "hand_radius", "thigh_radius", "shin_radius", "shirt_hem_below_pelvis")
"""Measurements given with the width error (``SceneConfig.measurement_error_width``)."""
_RATIO_KEYS = ("shoulder_width", "torso_length", "neck_to_head", "upper_arm_length", "forearm_length", "hand_length")
_ANKLE_HEIGHT_MM = 80.0


def stature_mm(subject) -> float:
    """Approximate stature of a subject (mm): ankle height (80) + shin + thigh + torso + neck to
    head + head radius (1745 for the default subject)."""
    return float(_ANKLE_HEIGHT_MM + subject.shin_length + subject.thigh_length + subject.torso_length
                 + subject.neck_to_head + subject.head_radius)


@dataclass(frozen=True)
class BodyDraw:
    """One drawn person. Lengths in mm, colours sRGB 0..255.

    scale: uniform size factor applied to the motion (stature).
    ratios: relative change of each upper-body segment length (``_RATIO_KEYS``), after ``scale``.
    subject_true: the rendered person's measurements: the lengths the motion follows, the widths
        of the rendered shirt and body (:func:`_measured_subject`).
    subject_given: ``subject_true`` with measurement errors: written to ``subject.yaml``.
    errors: relative error of every perturbed measurement (given / true - 1).
    shape, clothing: what :func:`torchmocap.synth.avatar.body_primitives` renders.
    """

    scale: float
    stature_mm: float
    ratios: dict
    subject_true: SubjectMeasurements
    subject_given: SubjectMeasurements
    errors: dict
    shape: BodyShape
    clothing: Clothing
    shirt_family: str
    shirt_rgb: tuple
    skin_rgb: tuple
    hair_rgb: tuple
    trousers_rgb: tuple
    light_direction: tuple
    ambient: float
    diffuse: float

    def scene_config(self, cfg):
        """``cfg`` (a SceneConfig) with the drawn colours and light (for the renderer, the
        wall's shirt- and skin-coloured patches and the distractors)."""
        return replace(cfg, shirt_rgb=self.shirt_rgb, skin_rgb=self.skin_rgb, hair_rgb=self.hair_rgb,
                       trousers_rgb=self.trousers_rgb, light_direction=self.light_direction,
                       ambient=self.ambient, diffuse=self.diffuse)

    def describe(self) -> dict:
        """Every drawn value, plain Python (``meta.yaml``'s ``body``)."""
        r = lambda v: round(float(v), 4)  # noqa: E731
        return dict(
            scale=r(self.scale), stature_mm=r(self.stature_mm), ratios={k: r(v) for k, v in self.ratios.items()},
            subject_true={k: r(v) for k, v in self.subject_true.to_dict().items()},
            subject_given={k: r(v) for k, v in self.subject_given.to_dict().items()},
            measurement_errors={k: r(v) for k, v in self.errors.items()},
            shape={k: [r(x) for x in v] if isinstance(v, tuple) else r(v) for k, v in asdict(self.shape).items()},
            clothing={k: v if isinstance(v, str) else r(v) for k, v in asdict(self.clothing).items()},
            shirt_family=self.shirt_family, shirt_rgb=list(self.shirt_rgb), skin_rgb=list(self.skin_rgb),
            hair_rgb=list(self.hair_rgb), trousers_rgb=list(self.trousers_rgb),
            light_direction=[r(v) for v in self.light_direction], ambient=r(self.ambient), diffuse=r(self.diffuse))


def _choice(value: str, options: tuple, field: str, rng, p_first: float | None = None) -> str:
    if value == "any":
        if p_first is None:
            return str(options[int(rng.integers(len(options)))])
        return str(options[0] if rng.random() < p_first else options[1])
    if value not in options:
        raise ValueError(f"scene setting {field}={value!r}: expected one of any, {', '.join(options)}")
    return value


def _hsv_rgb(rng, family: str) -> tuple:
    (h0, h1), (s0, s1), (v0, v1) = _FAMILY_HSV[family]
    rgb = colorsys.hsv_to_rgb((rng.uniform(h0, h1) % 360.0) / 360.0, rng.uniform(s0, s1), rng.uniform(v0, v1))
    return tuple(int(round(255.0 * c)) for c in rgb)


def _light(rng, family: str, shirt_rgb) -> tuple:
    """(direction toward the light [3] in the camera frame, ambient, diffuse)."""
    side = rng.choice([-1.0, 1.0])
    if family == "navy":  # strong shading: a low side light, little ambient
        d = np.array([side * rng.uniform(0.6, 0.9), -rng.uniform(0.25, 0.5), -rng.uniform(0.35, 0.6)])
        albedo_i = float(np.mean(shirt_rgb)) / 255.0
        lo, hi = NAVY_INTENSITY_SPAN
        amb = lo / albedo_i * rng.uniform(0.92, 1.08)
        dif = hi / albedo_i * rng.uniform(0.95, 1.05) - amb
    else:
        d = np.array([side * rng.uniform(0.0, 0.7), -rng.uniform(0.3, 0.8), -rng.uniform(0.5, 1.0)])
        amb = rng.uniform(0.3, 0.55)
        dif = rng.uniform(0.45, min(0.8, 1.25 - amb))
    d = d / np.linalg.norm(d)
    return tuple(round(float(v), 6) for v in d), round(float(amb), 6), round(float(dif), 6)


def _measured_subject(lengths: SubjectMeasurements, shape: BodyShape, clothing: Clothing, legs_drawn: bool):
    """The rendered person's measurements: ``lengths``' lengths, widths of the rendered shape."""
    w = dict(torso_radius=0.5 * (shape.waist_half_width + shape.chest_half_width),
             upper_arm_radius=0.5 * (shape.upper_arm_radius_top + shape.upper_arm_radius_bottom),
             forearm_radius=0.5 * (shape.forearm_radius_top + shape.forearm_radius_bottom),
             hand_radius=shape.hand_half_width, head_radius=float(np.cbrt(np.prod(shape.head_radii))),
             thigh_radius=0.5 * (shape.thigh_radius_top + shape.thigh_radius_bottom),
             shin_radius=0.5 * (shape.shin_radius_top + shape.shin_radius_bottom),
             shirt_hem_below_pelvis=clothing.hem_drop * lengths.torso_length)
    w["torso_depth_radius"] = shape.torso_depth_ratio * w["torso_radius"]
    if legs_drawn:  # hanging legs: hips at +-0.45 hip_width beside the pelvis
        w.update(hip_width=0.9 * shape.hip_width, thigh_length=shape.thigh_length, shin_length=shape.shin_length)
    return replace(lengths, **{k: float(v) for k, v in w.items()})


def draw_body(cfg, subject, legs_from_keypoints: bool) -> BodyDraw:
    """Draw a person for ``cfg`` (a SceneConfig: ``seed``, ``shirt_family``, ``shirt_fit``,
    ``sleeves``, ``stature_range_mm``, ``limb_ratio_spread``, ``measurement_error_*``) around the
    motion's ``subject`` (SubjectMeasurements).

    legs_from_keypoints: the legs follow mapped key points (BVH): their lengths change only with
        the uniform scale; else the hanging legs' lengths are drawn too.
    Raises:
        ValueError: naming a setting with an unknown value.
    """
    for name in ("limb_ratio_spread", "measurement_error_length", "measurement_error_width"):
        if not 0.0 <= float(getattr(cfg, name)) < 0.5:
            raise ValueError(f"scene setting {name}={getattr(cfg, name)!r}: expected a fraction in [0, 0.5)")
    lo_mm, hi_mm = cfg.stature_range_mm
    if not 500.0 <= lo_mm <= hi_mm <= 2500.0:
        raise ValueError(f"scene setting stature_range_mm={list(cfg.stature_range_mm)}: expected (low, high) "
                         "in mm with 500 <= low <= high <= 2500")
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 16016]))
    U = rng.uniform
    family = _choice(cfg.shirt_family, SHIRT_FAMILIES, "shirt_family", rng)
    fit = _choice(cfg.shirt_fit, ("tight", "loose"), "shirt_fit", rng, p_first=0.5)
    sleeves = _choice(cfg.sleeves, ("long", "short"), "sleeves", rng, p_first=0.6)
    sp = float(cfg.limb_ratio_spread)
    ratios = {k: float(U(-sp, sp)) for k in _RATIO_KEYS}
    varied = replace(subject, **{k: getattr(subject, k) * (1.0 + v) for k, v in ratios.items()})
    if not legs_from_keypoints:
        varied = replace(varied, thigh_length=varied.thigh_length * (1.0 + U(-sp, sp)),
                         shin_length=varied.shin_length * (1.0 + U(-sp, sp)))
    target = float(U(*cfg.stature_range_mm))
    scale = float(np.clip(target / stature_mm(varied), 0.75, 1.3))
    lengths = varied.scaled(scale)
    base = BodyShape.from_subject(lengths)
    chest = base.chest_half_width * U(0.88, 1.15)
    waist = base.waist_half_width * U(0.85, 1.2)
    depth_ratio = U(0.6, 0.9)
    arm_k, fore_k = U(0.85, 1.2), U(0.85, 1.15)
    upper = (base.upper_arm_radius_top * arm_k, base.upper_arm_radius_bottom * arm_k)
    fore = (base.forearm_radius_top * fore_k, base.forearm_radius_bottom * fore_k)
    skirt, hem = 0.0, U(0.0, 0.08)
    if fit == "loose":  # wider and longer, hanging over the waist; wide sleeves
        chest *= U(1.06, 1.15)
        waist = max(waist * U(1.1, 1.2), 0.97 * chest)
        depth_ratio = min(0.95, depth_ratio * 1.05)
        skirt, hem = waist * U(1.0, 1.05), U(0.14, 0.26)
        upper = (upper[0] * U(1.1, 1.2), upper[1] * U(1.2, 1.35))
        fore = (fore[0] * U(1.1, 1.2), fore[1] * U(1.05, 1.15))
    head_k = U(0.9, 1.1)
    hand_k = U(0.9, 1.1)
    leg_k = U(0.85, 1.2)
    shape = replace(
        base, waist_half_width=waist, chest_half_width=chest, torso_depth_ratio=depth_ratio,
        shoulder_radius=base.shoulder_radius * U(0.85, 1.2),
        upper_arm_radius_top=upper[0], upper_arm_radius_bottom=upper[1],
        forearm_radius_top=fore[0], forearm_radius_bottom=fore[1],
        hand_half_length=base.hand_half_length * hand_k, hand_half_width=base.hand_half_width * hand_k,
        hand_half_thickness=base.hand_half_thickness * hand_k,
        head_radii=tuple(float(r * head_k * U(0.96, 1.04)) for r in base.head_radii),
        neck_radius=base.neck_radius * U(0.88, 1.15), hip_width=base.hip_width * U(0.9, 1.1),
        thigh_radius_top=base.thigh_radius_top * leg_k, thigh_radius_bottom=base.thigh_radius_bottom * leg_k,
        shin_radius_top=base.shin_radius_top * leg_k, shin_radius_bottom=base.shin_radius_bottom * leg_k)
    clothing = Clothing(hem_drop=hem, skirt_half_width=skirt, sleeves=sleeves,
                        sleeve_cover=U(0.35, 0.7) if sleeves == "short" else 1.0,
                        sleeve_flare=U(1.05, 1.12) if fit == "tight" else U(1.2, 1.4),
                        belly_mm=U(10.0, 45.0) if rng.random() < 0.4 and fit == "tight" else 0.0)
    true = _measured_subject(lengths, shape, clothing, not legs_from_keypoints)
    e_len, e_wid = float(cfg.measurement_error_length), float(cfg.measurement_error_width)
    errors = {k: float(U(-e_len, e_len)) for k in LENGTH_KEYS}
    errors.update({k: float(U(-e_wid, e_wid)) for k in WIDTH_KEYS})
    given = replace(true, **{k: getattr(true, k) * (1.0 + e) for k, e in errors.items()})
    shirt_rgb = _hsv_rgb(rng, family)
    t = U(0.0, len(_SKIN_PALETTE) - 1.0)
    i0 = min(int(t), len(_SKIN_PALETTE) - 2)
    skin = (1.0 - (t - i0)) * _SKIN_PALETTE[i0] + (t - i0) * _SKIN_PALETTE[i0 + 1]
    skin_rgb = tuple(int(round(c)) for c in np.clip(skin * U(0.96, 1.04, 3), 0, 255))
    hair_rgb = _HAIR_PALETTE[int(rng.integers(len(_HAIR_PALETTE)))]
    trousers_rgb = _TROUSER_PALETTE[int(rng.integers(len(_TROUSER_PALETTE)))]
    light_dir, amb, dif = _light(rng, family, shirt_rgb)
    return BodyDraw(scale, stature_mm(true), ratios, true, given, errors, shape, clothing, family,
                    shirt_rgb, skin_rgb, tuple(hair_rgb), tuple(trousers_rgb), light_dir, amb, dif)


def _scale_centre(motion, subject) -> np.ndarray:
    """``[3]`` the floor point below the subject (camera frame, mm): the stage origin of a BVH
    clip, else below the median pelvis of the unscaled, hanging-legged body."""
    if motion.T_cam_stage is not None:
        return np.asarray(motion.T_cam_stage, dtype=np.float64)[:3, 3].copy()
    pel = np.median(motion.keypoints_mm.detach().cpu().double().numpy()[:, 0], axis=0)
    drop = 0.06 * subject.torso_length + subject.thigh_length + subject.shin_length + _ANKLE_HEIGHT_MM
    return np.array([pel[0], pel[1] + drop, pel[2]])


def vary_motion(motion, draw: BodyDraw):
    """The :class:`~torchmocap.synth.motion.Motion` with ``draw``'s lengths: root translation and
    mapped key points scaled by ``draw.scale`` about the floor point below the subject, the same
    joint angles, key points and head axes from forward kinematics of ``draw.subject_true``."""
    c = _scale_centre(motion, motion.subject)
    s = draw.scale
    names = list(motion.dof_names)
    ix = [names.index(n) for n in ("root_tx", "root_ty", "root_tz")]
    q = motion.q.detach().clone().double()
    q[:, ix] = torch.as_tensor(c) + s * (q[:, ix] - torch.as_tensor(c))
    q = q.to(motion.q.dtype)
    model = BodyModel(draw.subject_true, kind=motion.kind)
    with torch.no_grad():
        pose = model.forward(q)
    head = model.link_names.index("head")
    targets = motion.target_keypoints_mm
    if targets is not None:
        targets = c + s * (np.asarray(targets, dtype=np.float64) - c)
    return replace(motion, q=q, subject=draw.subject_true, keypoints_mm=pose.keypoints_mm,
                   head_axes=pose.link_poses[:, head, :3, :3].clone(), target_keypoints_mm=targets)
