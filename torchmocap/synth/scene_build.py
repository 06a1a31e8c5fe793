"""A built synthetic scene: room layout, distractors, rig motion, lighting drift, sensor effects.

:func:`build_scene` lays out the room for a motion (wall and floor placed from the clip's
extent, textures from :mod:`torchmocap.synth.textures`, distractors beside the subject) and
builds the renderer; :class:`Scene` renders each frame (body and distractors over the exposure,
then blur, noise, colour gains and JPEG) and gives the ground truth in that frame's camera frame.

Every random choice comes from ``numpy.random.Generator`` objects seeded from the scene seed
(per frame and camera for the noise), so the same seed renders identical images.

World frame: the rig's rest frame = the left camera frame of the calibration at frame 0. The
ground truth is in the left camera frame *at each frame*; with a moving rig
:meth:`Scene.T_rig_world` gives that frame's ``T_cam_world``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np
import torch

from torchmocap.body import BodyModel
from torchmocap.body.skeleton import R_CAMERA_BODY
from torchmocap.geometry.rotations import axis_angle_to_matrix, euler_from_matrix
from torchmocap.synth.avatar import PART, Appearance, BodyShape, body_primitives
from torchmocap.synth.body_variation import draw_body, vary_motion
from torchmocap.synth.keypoints import LEG_KEYPOINTS
from torchmocap.synth.motion import Motion, load_motion
from torchmocap.synth.raycast import Ellipsoid, RoundCone, rig_cameras
from torchmocap.synth.render import Backdrop, Lighting, StereoRenderer
from torchmocap.synth.scene_config import SceneConfig, make_rig
from torchmocap.synth.backgrounds import backdrop_textures, shade_distractor_colours

__all__ = ["Scene", "build_scene", "load_scene_motion"]


def _orthonormalize(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    out = U @ Vt
    if np.linalg.det(out) < 0:
        U[:, -1] *= -1
        out = U @ Vt
    return out


@dataclass
class _Distractor:
    """A 3D distractor object (camera frame at rest, mm), moving sinusoidally when
    ``amplitude_mm`` is non-zero."""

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
        self.body = None  # the drawn person (body_variation.BodyDraw) when cfg.randomise_body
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
        T[:3, :3] = axis_angle_to_matrix(rot)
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
        p_amb, p_dif, p_dir, p_tint = cfg.lighting_drift_periods_s
        amb = cfg.ambient * (1 + a * math.sin(2 * math.pi * t / p_amb + ph[0]))
        dif = cfg.diffuse * (1 + a * math.sin(2 * math.pi * t / p_dif + ph[1]))
        ang = a * 1.2 * math.sin(2 * math.pi * t / p_dir + ph[2])
        d = np.asarray(cfg.light_direction, float)
        R = axis_angle_to_matrix([0.0, ang, 0.3 * ang])
        tint = 1 + 0.4 * a * math.sin(2 * math.pi * t / p_tint + ph[3])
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
        prims = body_primitives(kp, self.shape, self.appearance, head_axes=ha,
                                clothing=None if self.body is None else self.body.clothing)
        t = ft / self.cfg.fps
        prims += [d.primitive(t) for d in self.distractors]
        return prims

    # -- frames ---------------------------------------------------------------------------

    def blur_samples(self, i: int) -> int:
        """Body samples over frame i's exposure: enough for ``motion_blur_step_px`` between
        samples, at most ``motion_blur_samples`` (1: no motion blur)."""
        cfg = self.cfg
        S_max = max(1, int(cfg.motion_blur_samples))
        if S_max == 1:
            return 1
        a = self._interp(self.keypoints, i - 0.5 * cfg.exposure_frames)
        b = self._interp(self.keypoints, i + 0.5 * cfg.exposure_frames)
        f = float(self.rig.left.K[0, 0])
        z = np.maximum(0.5 * (a[:, 2] + b[:, 2]), 100.0)
        px = float(np.max(np.linalg.norm(b - a, axis=1) * f / z))
        return int(min(S_max, 1 + math.ceil(px / cfg.motion_blur_step_px)))

    def render_frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i`` -> (left, right) uint8 RGB ``[H, W, 3]``, sensor effects included."""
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
            out[i, ix] = [*p, *euler_from_matrix(M, "ZYX")]  # yaw, pitch, roll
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


def load_scene_motion(spec, cfg: SceneConfig) -> Motion:
    """The :class:`~torchmocap.synth.motion.Motion` of ``spec`` (``"procedural:NAME"`` or a
    ``.bvh`` path) at the scene's fps and length (and ``motion_seed`` for procedural motions)."""
    if str(spec).startswith("procedural:"):
        return load_motion(str(spec), fps=cfg.fps, seconds=cfg.seconds, seed=cfg.motion_seed)
    return load_motion(str(spec), fps=cfg.fps, seconds=cfg.seconds, facing_rad=math.radians(cfg.facing_deg),
                       travel=cfg.travel, start_s=cfg.start_s)


def build_scene(cfg: SceneConfig, motion) -> Scene:
    """Lay out the room for ``motion`` (a :class:`torchmocap.synth.motion.Motion`): back wall,
    floor, their textures and the 3D distractors, and build the renderer; all randomness from
    ``cfg.seed``."""
    mapped = motion.target_names is not None and all(n in motion.target_names for n in LEG_KEYPOINTS)
    body = draw_body(cfg, motion.subject, mapped) if cfg.randomise_body else None
    if body is not None:  # the drawn person's colours and light; the motion follows its lengths
        cfg, motion = body.scene_config(cfg), vary_motion(motion, body)
    rig = make_rig(cfg)
    cams, _ = rig_cameras(rig)
    kp = motion.keypoints_mm.detach().cpu().double().numpy()
    legs = None
    if motion.target_keypoints_mm is not None and motion.target_names is not None:
        names = list(motion.target_names)
        if all(n in names for n in LEG_KEYPOINTS):
            legs = np.asarray(motion.target_keypoints_mm, dtype=np.float64)[:, [names.index(n) for n in LEG_KEYPOINTS]]
    shape = BodyShape.from_subject(motion.subject) if body is None else body.shape
    f = float(cams[0].K[0, 0])
    zmax = float(np.nanmax(kp[..., 2]))
    wall_z = max(zmax + cfg.wall_gap_mm, cfg.subject_distance_mm + cfg.wall_min_beyond_subject_mm)
    if motion.T_cam_stage is not None:  # the stage's origin is on the floor
        floor_y = float(np.asarray(motion.T_cam_stage)[1, 3])
    elif legs is not None:
        floor_y = float(np.nanpercentile(legs[..., 1], 95)) + cfg.floor_below_ankle_mm
    else:
        floor_y = float(np.nanmedian(kp[:, 0, 1])) + 0.06 * shape.torso_length + shape.thigh_length \
            + shape.shin_length + cfg.floor_below_ankle_mm
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    # wall and floor areas seen by both cameras, with margins for rig motion
    half_w = wall_z * (cfg.width / 2.0) / f * 1.25 + 4 * cfg.rig_motion_mm + 400.0
    top = -wall_z * (cfg.height / 2.0) / f * 1.3 - 4 * cfg.rig_motion_mm - 300.0
    wall_extent = (2 * half_w, floor_y - top + 50.0)
    wall_mmpt = wall_z / f * cfg.texel_size_px
    floor_mmpt = cfg.subject_distance_mm / f * cfg.texel_size_px
    floor_extent = (2 * half_w, wall_z + 100.0)
    bg_layout = {}
    if cfg.clutter:
        wall_tex, floor_tex, bg_layout = backdrop_textures(cfg, rng, kp, wall_z, wall_extent, (-half_w, top), wall_mmpt,
                                                           floor_extent, floor_mmpt)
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
        z = z_mean + rng.uniform(*cfg.distractor_depth_range_mm)
        view_half = z * (cfg.width / 2.0) / f
        lo = min(x_reach + cfg.distractor_clearance_mm, view_half * 0.8)
        x = x_mean + side * rng.uniform(lo, max(lo + 1.0, view_half * 0.92))
        y = rng.uniform(y_head - 100.0, floor_y - 700.0)
        moving = skin and k % 2 == 1 or (not skin and k % 3 == 2)
        amp = np.array([rng.uniform(-m, m) for m in cfg.distractor_motion_mm]) if moving else np.zeros(3)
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
        period_s = float(rng.uniform(*cfg.distractor_period_range_s))
        phase = float(rng.uniform(0, 2 * np.pi))
        distractors.append(_Distractor(kind, part, rgb, np.array([x, y, z]), radii, amp, period_s, phase))
    shade_distractor_colours(cfg, distractors)
    layout = dict(**bg_layout, wall_z_mm=round(wall_z, 3), floor_y_mm=round(floor_y, 3) if cfg.floor else None,
                  wall_extent_mm=[round(v, 3) for v in wall_extent], wall_mm_per_texel=round(wall_mmpt, 4),
                  floor_mm_per_texel=round(floor_mmpt, 4),
                  legs="mocap key points" if legs is not None else "hanging straight down")
    scene = Scene(cfg, motion, rig, renderer, shape, appearance, distractors, legs, layout, _SeedSeq(cfg.seed))
    scene.body = body
    return scene
