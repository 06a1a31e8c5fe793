"""The randomised person (synth.body_variation): off by default, silhouettes of the drawn body
(not the tracker's model), measurement errors, lengths that follow the joints, dark navy."""
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch
import yaml

from torchmocap.body import BodyModel, SubjectMeasurements, load_subject
from torchmocap.synth.avatar import PART, SHIRT_PARTS, SKIN_PARTS, Appearance, BodyShape, Clothing, body_primitives
from torchmocap.synth.body_variation import (LENGTH_KEYS, NAVY_INTENSITY_SPAN, SHIRT_FAMILIES, WIDTH_KEYS, draw_body,
                                             stature_mm, vary_motion)
from torchmocap.synth.raycast import CameraModel
from torchmocap.synth.render import Backdrop, Lighting, StereoRenderer
from torchmocap.synth.scene import make_scene
from torchmocap.synth.scene_build import build_scene, load_scene_motion
from torchmocap.synth.scene_config import SceneConfig

W, H, F = 160, 120, 195.0


def _cfg(**kw):
    return SceneConfig(width=W, height=H, seconds=0.2, **kw)


def _t_pose(subject, z_mm=2000.0, height_mm=0.0):
    """``[11, 3]`` key points of a T pose facing the camera (camera frame: y down), the torso's
    axis through x = 0, the point 0.45 torso lengths above the pelvis at y = ``height_mm``."""
    L = subject.torso_length
    P = np.array([0.0, height_mm + 0.45 * L, z_mm])
    N = P - [0.0, L, 0.0]
    kp = [P, N, N - [0.0, subject.neck_to_head, 0.0]]
    for sign in (1.0, -1.0):  # the subject's left is the camera's +x when facing it
        S = N + [sign * subject.shoulder_width / 2, 0.0, 0.0]
        E = S + [sign * subject.upper_arm_length, 0.0, 0.0]
        Wr = E + [sign * subject.forearm_length, 0.0, 0.0]
        kp += [S, E, Wr, Wr + [sign * subject.hand_length, 0.0, 0.0]]
    return np.array(kp)


def test_defaults_keep_the_fixed_body_and_the_switch_changes_it():
    cfg = SceneConfig()
    assert (cfg.randomise_body, cfg.shirt_family, cfg.shirt_fit, cfg.sleeves) == (False, "any", "any", "any")
    assert (cfg.shirt_rgb, cfg.skin_rgb, cfg.hair_rgb, cfg.trousers_rgb) == ((30, 70, 200), (224, 172, 138),
                                                                             (58, 40, 27), (46, 46, 54))
    assert (cfg.light_direction, cfg.ambient, cfg.diffuse) == ((-0.35, -0.55, -0.75), 0.45, 0.65)
    # Clothing's defaults are the fixed shirt: the same primitives as without one, hem 0.06 L below the pelvis
    sub = SubjectMeasurements()
    kp = _t_pose(sub)
    a = body_primitives(kp, BodyShape.from_subject(sub))
    b = body_primitives(kp, BodyShape.from_subject(sub), clothing=Clothing())
    cam = CameraModel(np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]]), np.zeros(8), W, H)
    ra, rb = (StereoRenderer([cam]).render(p, np.eye(4)[None]) for p in (a, b))
    assert len(a) == len(b) and np.array_equal(ra.rgb, rb.rgb) and np.array_equal(ra.part, rb.part)
    assert a[0].clip[1] == pytest.approx(-(kp[0, 1] + 0.06 * sub.torso_length))  # up = -y: the hem is lower
    motion = load_scene_motion("procedural:wave", _cfg())
    plain = build_scene(_cfg(), motion)
    off = build_scene(_cfg(randomise_body=False), motion)
    on = build_scene(_cfg(randomise_body=True), motion)
    assert plain.body is None and plain.appearance == Appearance() and plain.shape == BodyShape.from_subject(motion.subject)
    assert np.array_equal(plain.render_frame(0)[0], off.render_frame(0)[0])
    assert on.body is not None and not np.array_equal(plain.render_frame(0)[0], on.render_frame(0)[0])


def _envelope_radius(ra, rb, length, t):
    """Radius (mm) of the round cone (hull of spheres (0, ra), (length, rb)) at axial position t:
    a float64 brute-force maximum over the spheres of the union."""
    tau = np.linspace(0.0, length, 200001)
    r = ra + (rb - ra) * tau / length
    return float(np.sqrt(np.maximum(r * r - (t - tau) ** 2, 0.0)).max())


@pytest.mark.parametrize("seed", [1, 6])
def test_silhouette_width_is_the_drawn_bodys_not_the_models(seed):
    draw = draw_body(_cfg(seed=seed), SubjectMeasurements(), legs_from_keypoints=False)
    sub, s = draw.subject_true, draw.shape
    z0 = 2000.0
    kp = _t_pose(sub, z0)
    white, black = (255, 255, 255), (0, 0, 0)
    app = Appearance(shirt_rgb=white, skin_rgb=black, hair_rgb=black, trousers_rgb=black, shoes_rgb=black,
                     eyes_rgb=black, lips_rgb=black)
    cam = CameraModel(np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]]), np.zeros(8), W, H)
    r = StereoRenderer([cam], Backdrop(wall_rgb=(0.0, 0.0, 0.0), wall_z_mm=9000.0), supersample=4)
    prims = body_primitives(kp, s, app, clothing=replace(draw.clothing, belly_mm=0.0))
    res = r.render(prims, np.eye(4)[None], Lighting(ambient=1.0, diffuse=0.0))
    measured = float(res.rgb[0, (H - 1) // 2, :, 0].sum() / 255.0)  # the row through y = 0 (H even: +-0.5 px)
    # float64: the torso cone from 0.10 L to 0.79 L above the pelvis; y = 0 is 0.35 L along it; an
    # elliptic section (a, ratio a) at depth z0 spans 2 f a / sqrt(z0^2 - (ratio a)^2) pixels
    L = sub.torso_length
    a = _envelope_radius(s.waist_half_width, s.chest_half_width, 0.69 * L, 0.35 * L)
    drawn = 2 * F * a / np.sqrt(z0 ** 2 - (s.torso_depth_ratio * a) ** 2)
    g = draw.subject_given  # what the tracker is told
    model = 2 * F * g.torso_radius / np.sqrt(z0 ** 2 - g.torso_depth_radius ** 2)
    assert measured == pytest.approx(drawn, abs=0.35)
    assert abs(drawn - model) > 1.0  # seeds chosen so that the drawn body is not the model
    assert measured - model == pytest.approx(drawn - model, abs=0.35)


def test_measurement_errors_within_bounds_and_seeded(tmp_path):
    cfg = _cfg(randomise_body=True, measurement_error_length=0.04, measurement_error_width=0.1)
    draws = [draw_body(replace(cfg, seed=k), SubjectMeasurements(), False) for k in range(40)]
    e_len = np.array([[d.errors[k] for k in LENGTH_KEYS] for d in draws])
    e_wid = np.array([[d.errors[k] for k in WIDTH_KEYS] for d in draws])
    assert np.abs(e_len).max() <= 0.04 and np.abs(e_len).max() > 0.035
    assert np.abs(e_wid).max() <= 0.10 and np.abs(e_wid).max() > 0.09
    for d in draws[:5]:
        for k in LENGTH_KEYS + WIDTH_KEYS:
            assert getattr(d.subject_given, k) / getattr(d.subject_true, k) - 1 == pytest.approx(d.errors[k], abs=1e-12)
        assert 1470.0 <= d.stature_mm <= 1980.0 and d.stature_mm == pytest.approx(stature_mm(d.subject_true))
    again = draw_body(replace(cfg, seed=3), SubjectMeasurements(), False)
    assert again == draws[3] and draws[3] != draws[4]
    # the folder: subject.yaml holds the given measurements, meta.yaml the true ones and the errors
    out = make_scene("procedural:wave", "clean", 0.1, 3, tmp_path / "s", 64, 48, randomise_body=True)
    given = load_subject(out / "subject.yaml")
    meta = yaml.safe_load((out / "meta.yaml").read_text())
    assert meta["scene"]["randomise_body"] is True
    for k in ("torso_length", "upper_arm_length", "torso_radius"):
        true = meta["body"]["subject_true"][k]
        assert getattr(given, k) == pytest.approx(true * (1 + meta["body"]["measurement_errors"][k]), rel=1e-3)


def test_lengths_follow_the_joints():
    cfg = _cfg(randomise_body=True, seed=5)
    motion = load_scene_motion("procedural:wave", cfg)
    draw = draw_body(cfg, motion.subject, False)
    varied = vary_motion(motion, draw)
    kp = varied.keypoints_mm.double().numpy()
    sub = draw.subject_true
    bone = lambda a, b: np.linalg.norm(kp[:, a] - kp[:, b], axis=-1)  # noqa: E731
    assert np.allclose(bone(3, 4), sub.upper_arm_length, atol=0.05)  # left shoulder-elbow
    assert np.allclose(bone(8, 9), sub.forearm_length, atol=0.05)  # right elbow-wrist
    assert np.allclose(bone(3, 7), sub.shoulder_width, atol=0.05)
    # without segment ratios the whole motion is the old one scaled about one floor point
    flat = draw_body(replace(cfg, limb_ratio_spread=0.0), motion.subject, False)
    scaled = vary_motion(motion, flat).keypoints_mm.double().numpy()
    old = motion.keypoints_mm.double().numpy()
    c = np.median(old[:, 0], axis=0) + [0.0, 0.06 * 480 + 430 + 420 + 80, 0.0]
    assert np.abs(scaled - (c + flat.scale * (old - c))).max() < 0.05
    assert flat.scale != pytest.approx(1.0, abs=0.01)
    # the truth of the scene is the varied motion's (and its poses re-give it)
    q = varied.q
    assert np.allclose(BodyModel(varied.subject).forward(q).keypoints_mm.double().numpy(), kp, atol=1e-3)


def test_short_sleeves_bare_the_forearms():
    sub = SubjectMeasurements()
    kp = _t_pose(sub)
    cam = CameraModel(np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]]), np.zeros(8), W, H)
    r = StereoRenderer([cam])

    def part_at(clothing, j0, j1, w):  # part at the projection of (1 - w) kp[j0] + w kp[j1]
        p = (1 - w) * kp[j0] + w * kp[j1]
        u, v = F * p[0] / p[2] + (W - 1) / 2, F * p[1] / p[2] + (H - 1) / 2
        res = r.render(body_primitives(kp, BodyShape.from_subject(sub), clothing=clothing), np.eye(4)[None])
        return res.part[0, int(round(v)), int(round(u))]

    short = Clothing(sleeves="short", sleeve_cover=0.5)
    assert part_at(short, 4, 5, 0.5) == PART["left_bare_arm"] and PART["left_bare_arm"] in SKIN_PARTS
    assert part_at(short, 3, 4, 0.8) == PART["left_bare_arm"]  # below the sleeve
    assert part_at(short, 3, 4, 0.2) == PART["left_upper_arm"]  # the sleeve
    assert part_at(Clothing(), 8, 9, 0.5) == PART["right_forearm"] and PART["right_forearm"] in SHIRT_PARTS


def test_shirt_families_hues_and_dark_navy_intensities():
    hue_deg = lambda rgb: 2.0 * float(cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2HSV)[0, 0, 0])  # noqa: E731
    want = {"blue": (200, 240), "red": (-15, 10), "green": (90, 155), "navy": (210, 240)}
    for fam in SHIRT_FAMILIES:
        for seed in range(6):
            h = hue_deg(draw_body(_cfg(shirt_family=fam, seed=seed), SubjectMeasurements(), False).shirt_rgb)
            h = h - 360.0 if h > 300 else h
            assert want[fam][0] <= h <= want[fam][1], (fam, seed, h)
    with pytest.raises(ValueError, match="shirt_family='pink'"):
        draw_body(_cfg(shirt_family="pink"), SubjectMeasurements(), False)
    with pytest.raises(ValueError, match="measurement_error_width=-0.1"):
        draw_body(_cfg(measurement_error_width=-0.1), SubjectMeasurements(), False)
    with pytest.raises(ValueError, match="stature_range_mm"):
        draw_body(_cfg(stature_range_mm=(1900.0, 1500.0)), SubjectMeasurements(), False)
    motion = load_scene_motion("procedural:wave", _cfg())
    lo, hi = NAVY_INTENSITY_SPAN
    for seed in (0, 1):
        scene = build_scene(_cfg(randomise_body=True, shirt_family="navy", seed=seed), motion)
        b = scene.body
        res = scene.renderer.render(scene.primitives(0), scene.T_cam_world(0), scene.lighting(0))
        shirt = np.isin(res.part, SHIRT_PARTS)
        inten = res.rgb[shirt].mean(-1) / 255.0
        alb = np.mean(b.shirt_rgb) / 255.0
        # Lambert + ambient: intensity = albedo (ambient + diffuse max(0, n.l)), float64 bounds
        assert inten.min() >= alb * b.ambient - 1e-4 and inten.max() <= alb * (b.ambient + b.diffuse) + 1e-4
        assert 0.9 * lo <= alb * b.ambient <= 1.1 * lo and 0.93 * hi <= alb * (b.ambient + b.diffuse) <= 1.07 * hi
        p1, p99 = np.percentile(inten, [1, 99])
        assert p1 < lo + 0.03 and p99 > hi - 0.08, (p1, p99)  # strong shading: the span is seen
