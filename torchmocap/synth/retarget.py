"""From a parsed BVH clip to our key points in a stage frame, and from the stage to the camera.

1. :func:`map_bvh` maps a parsed BVH (:mod:`torchmocap.synth.bvh`) onto our key points
   (:data:`torchmocap.synth.keypoints.ALL_KEYPOINTS`: the 11 joints plus hips, knees and ankles)
   by the file's :class:`~torchmocap.synth.families.SkeletonFamily`, in a *stage* frame (mm;
   x the subject's initial forward, y the subject's left, z up, origin on the floor below the
   clip's mean pelvis); the file unit comes from the family (or, for DAZ, from the stature
   estimate :func:`stature_units`).
2. :func:`resample_keypoints` and :func:`remove_travel` prepare a clip for a scene;
   :func:`stage_to_camera` places the stage in front of the left camera (subject facing it at a
   given distance).

Then :func:`torchmocap.synth.measure.subject_from_keypoints` measures the bones and
:func:`torchmocap.synth.ik.fit_body_model` fits the body model (:mod:`torchmocap.synth.motion`
runs the whole chain).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from torchmocap.body.skeleton import R_CAMERA_BODY
from torchmocap.geometry.rotations import euler_to_matrix
from torchmocap.synth.bvh import BvhMotion, load_bvh
from torchmocap.synth.families import RetargetError, SkeletonFamily, resolve_family, unit_vectors
from torchmocap.synth.keypoints import ALL_KEYPOINTS, JOINT_NAMES

__all__ = [
    "StageKeypoints", "map_bvh", "load_bvh_keypoints", "stature_units", "resample_keypoints",
    "remove_travel", "horizontal_travel_mm", "stage_to_camera", "camera_from_stage_transform",
    "R_CAMERA_STAGE",
]


@dataclass
class StageKeypoints:
    """Key points of a BVH clip in the stage frame.

    keypoints_mm: [T, K, 3] float64, stage frame (x initial forward, y left, z up; floor z = 0;
        origin below the clip's mean pelvis), K = len(names).
    face_forward: [T, 3] unit vectors, the face's forward direction (stage frame).
    """

    keypoints_mm: np.ndarray
    names: tuple[str, ...]
    fps: float
    family: str
    source: str
    mm_per_unit: float
    stature_mm: float
    face_forward: np.ndarray
    start_frame: int = 0

    @property
    def n_frames(self) -> int:
        return int(self.keypoints_mm.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


_UP_PERM = {  # file axes -> (x', y', z') with z' up (cyclic permutations: rotations, det +1)
    "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "z": np.eye(3),
    "x": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}


def _lead_in_frames(P: np.ndarray, max_lead: int = 10, factor: float = 5.0) -> int:
    """Number of leading frames to drop: a T-pose lead-in shows as jumps of the skeleton far
    above the clip's median per-frame motion within the first ``max_lead`` frames."""
    if P.shape[0] < 3 * max_lead:
        return 0
    d = np.linalg.norm(np.diff(P, axis=0), axis=-1).max(axis=1)  # [T-1]
    med = float(np.median(d))
    big = np.nonzero(d[:max_lead] > factor * max(med, 1e-12))[0]
    return int(big[-1]) + 1 if big.size else 0


def stature_units(P_zup: np.ndarray, motion: BvhMotion, fam: SkeletonFamily) -> float:
    """The subject's stature in file units, from joint positions ``P_zup [T, J, 3]`` (file units,
    z up): the 95th percentile over frames of the mean height of ``fam.stature_ref`` (eyes or
    head top) above the lowest point of the feet *in the same frame*, divided by
    ``fam.stature_fraction``.

    The feet are the family's ankle joints and every joint below them (toes, End Sites). Measured
    against the subject's own feet rather than against the clip's floor, frames in which the
    subject is off the floor (a jump, a step onto raised ground) do not make it taller.
    """
    ankles = {fam.rules[k].weights[0][0] for k in ("left_ankle", "right_ankle")}
    in_foot = [False] * motion.n_joints
    for j, (name, p) in enumerate(zip(motion.joint_names, motion.parents)):  # parents come first
        in_foot[j] = name in ankles or (p >= 0 and in_foot[p])
    feet = [j for j, f in enumerate(in_foot) if f]
    idx = {n: i for i, n in enumerate(motion.joint_names)}
    ref = P_zup[:, [idx[n] for n in fam.stature_ref], 2].mean(axis=1)
    height = ref - P_zup[:, feet, 2].min(axis=1)
    return float(np.percentile(height, 95.0)) / fam.stature_fraction


def map_bvh(motion: BvhMotion, family: SkeletonFamily | str | None = None, *,
            start_frame: int | None = None, legs: bool = True, center: str = "mean",
            facing_frames_s: float = 0.5) -> StageKeypoints:
    """Map a BVH clip onto our key points in the stage frame (mm).

    family: a :class:`SkeletonFamily`, its name, or None to detect it from the joint names.
    start_frame: first frame kept; None drops a detected T-pose lead-in (see _lead_in_frames).
    legs: also return left/right hip, knee, ankle (for the full-body model).
    center: "mean" puts the stage origin below the clip's mean pelvis, "first" below frame 0's.
    facing_frames_s: the stage's +x is the subject's mean facing over this first stretch, from
        the left-right vector of hips and shoulders (not assumed from the file's axes).
    """
    fam = resolve_family(motion, family)

    Rg, P = motion.global_transforms()  # file units/axes
    if start_frame is None:
        start_frame = _lead_in_frames(P)
    Rg, P = Rg[start_frame:], P[start_frame:]
    if P.shape[0] < 1:
        raise RetargetError(f"{motion.source}: no frames left after start_frame={start_frame}")
    A = _UP_PERM[fam.up_axis]
    P = P @ A.T  # z up now (file units)
    idx = {n: i for i, n in enumerate(motion.joint_names)}

    # Floor (the stage's z = 0) and units.
    floor = float(np.percentile(P[..., 2].min(axis=1), 2.0))
    stature = stature_units(P, motion, fam)
    if fam.mm_per_unit is None:
        mm_per_unit = fam.assumed_stature_mm / stature
    else:
        mm_per_unit = fam.mm_per_unit
    stature_mm = stature * mm_per_unit
    if not 1200.0 <= stature_mm <= 2200.0:
        raise RetargetError(f"{motion.source}: family {fam.name} gives a stature of {stature_mm:.0f} mm "
                            f"(unit {mm_per_unit:.3g} mm); the unit or the mapping is wrong")
    P = (P - np.array([0.0, 0.0, floor])) * mm_per_unit

    names = ALL_KEYPOINTS if legs else tuple(JOINT_NAMES)
    K = np.empty((P.shape[0], len(names), 3))
    face = None
    for k, name in enumerate(names):
        if name == "head" and fam.head is not None:
            h = fam.head
            fwd_h, up_h = h.frame(P[:, idx[h.head]], P[:, idx[h.eye_left]], P[:, idx[h.eye_right]])
            K[:, k] = P[:, idx[h.head]] + h.up_mm * up_h + h.forward_mm * fwd_h
            face = fwd_h
            continue
        rule = fam.rules[name]
        p = sum(w * P[:, idx[j]] for j, w in rule.weights)
        if rule.extend is not None:
            a, b, dist = rule.extend
            p = p + dist * unit_vectors(P[:, idx[b]] - P[:, idx[a]])
        K[:, k] = p

    # Face direction (file frame -> z-up frame), before the heading rotation.
    if face is None:
        ax = np.zeros(3)
        ax["xyz".index(fam.face[2])] = 1.0
        face = (Rg[:, idx[fam.face[1]]] @ ax) @ A.T
    face = unit_vectors(face)

    # Heading: mean left-right direction over the first stretch, from hips and shoulders.
    ni = {n: i for i, n in enumerate(names)}
    lr = (K[:, ni["left_shoulder"]] - K[:, ni["right_shoulder"]]) + _hip_lr(P, idx, fam)
    n_face = max(1, min(K.shape[0], int(round(facing_frames_s * motion.fps))))
    lr_h = lr[:n_face, :2].mean(axis=0)
    if np.linalg.norm(lr_h) < 1e-6:
        raise RetargetError(f"{motion.source}: cannot determine the facing direction")
    left = np.array([lr_h[0], lr_h[1], 0.0]) / np.linalg.norm(lr_h)
    fwd = np.cross(left, [0.0, 0.0, 1.0])
    R_stage = np.stack([fwd, left, [0.0, 0.0, 1.0]])  # rows: stage axes in the z-up frame
    K = K @ R_stage.T
    face = face @ R_stage.T
    pel = K[:, ni["pelvis"]]
    origin = pel.mean(axis=0) if center == "mean" else pel[0]
    K = K - np.array([origin[0], origin[1], 0.0])
    return StageKeypoints(K, names, motion.fps, fam.name, motion.source, mm_per_unit, stature_mm,
                          face, start_frame)


def _hip_lr(P: np.ndarray, idx: dict[str, int], fam: SkeletonFamily) -> np.ndarray:
    l_hip = fam.rules["left_hip"].weights[0][0]
    r_hip = fam.rules["right_hip"].weights[0][0]
    return P[:, idx[l_hip]] - P[:, idx[r_hip]]


def load_bvh_keypoints(path, family: str | None = None, **kw) -> StageKeypoints:
    """:func:`map_bvh` of :func:`load_bvh`; errors name the file."""
    return map_bvh(load_bvh(path), family, **kw)


def resample_keypoints(kp: np.ndarray, fps_in: float, fps_out: float,
                       seconds: float | None = None) -> np.ndarray:
    """Linear interpolation of [T, ...] samples at fps_in to fps_out (from t = 0); with
    ``seconds`` the result has round(seconds * fps_out) samples, holding the last sample
    when the clip is shorter."""
    T = kp.shape[0]
    dur = (T - 1) / fps_in
    n = int(round(seconds * fps_out)) if seconds is not None else int(math.floor(dur * fps_out + 1e-9)) + 1
    t = np.arange(n) / fps_out * fps_in
    t = np.clip(t, 0.0, T - 1)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, T - 1)
    w = (t - i0).reshape((-1,) + (1,) * (kp.ndim - 1))
    return kp[i0] * (1.0 - w) + kp[i1] * w


def remove_travel(kp_stage_mm: np.ndarray, fps: float, window_s: float = 1.0,
                  pelvis_index: int = 0) -> np.ndarray:
    """Key points [T, K, 3] (stage frame) with the pelvis' slow horizontal travel removed (its
    moving average over ``window_s``, edge-padded), keeping sway, steps and all articulation:
    a walk or a forward dribble on the spot, so long clips stay in front of the camera."""
    kp = np.asarray(kp_stage_mm, dtype=np.float64)
    T = kp.shape[0]
    w = max(1, int(round(window_s * fps)) | 1)  # odd window
    p = kp[:, pelvis_index, :2]
    pad = np.concatenate([np.repeat(p[:1], w // 2, 0), p, np.repeat(p[-1:], w // 2, 0)])
    c = np.cumsum(np.concatenate([np.zeros((1, 2)), pad]), axis=0)
    smooth = (c[w:] - c[:-w]) / w  # [T, 2]
    out = kp.copy()
    out[..., :2] -= (smooth - smooth.mean(axis=0))[:, None, :]
    return out[:T]


def horizontal_travel_mm(kp_stage_mm: np.ndarray, pelvis_index: int = 0) -> float:
    """Largest extent (mm) of the pelvis' horizontal path along stage x or y."""
    p = np.asarray(kp_stage_mm)[:, pelvis_index, :2]
    return float(np.ptp(p, axis=0).max()) if p.shape[0] else 0.0


# --------------------------------------------------------------------------- stage -> camera
R_CAMERA_STAGE = np.array(R_CAMERA_BODY)
"""``[3, 3]`` columns: the stage axes (x forward, y left, z up) in the camera frame for a subject
facing the camera: forward = -z_cam, left = +x_cam (appears on the image's right), up = -y_cam
(the body model's :data:`torchmocap.body.skeleton.R_CAMERA_BODY`)."""


def camera_from_stage_transform(distance_mm: float = 2500.0, facing_rad: float = 0.0,
                                camera_height_mm: float = 1300.0) -> np.ndarray:
    """T_cam_stage [4, 4]: the stage origin (floor point) at ``distance_mm`` along the optical
    axis, the floor ``camera_height_mm`` below the camera, the stage's +x (the subject's initial
    forward) turned toward the camera and then by ``facing_rad`` about the vertical (positive:
    the subject turns to its left)."""
    T = np.eye(4)
    T[:3, :3] = R_CAMERA_STAGE @ euler_to_matrix([facing_rad], "Z")
    T[:3, 3] = [0.0, camera_height_mm, distance_mm]
    return T


def stage_to_camera(kp_stage_mm: np.ndarray, distance_mm: float = 2500.0, facing_rad: float = 0.0,
                    camera_height_mm: float | None = None, pelvis_index: int = 0,
                    head_index: int = 2, min_depth_mm: float = 1500.0) -> tuple[np.ndarray, np.ndarray]:
    """Stage-frame points [..., K, 3] (mm) to the left camera frame.

    The stage origin (the floor below the clip's mean pelvis, see :func:`map_bvh`) goes
    ``distance_mm`` in front of the camera; the subject's initial forward faces the camera,
    turned by ``facing_rad`` (positive: to the subject's left).
    camera_height_mm: None centres the upper body vertically in the image: the camera sits at
        the median height of the pelvis-head midpoint over the clip.
    min_depth_mm: clips that travel toward the camera (walks) are pushed back until the pelvis
        stays at least this far in front of it.
    Returns (points in the camera frame [..., K, 3], T_cam_stage [4, 4]).
    """
    kp = np.asarray(kp_stage_mm, dtype=np.float64)
    if camera_height_mm is None:
        mid = 0.5 * (kp[..., pelvis_index, 2] + kp[..., head_index, 2])
        camera_height_mm = float(np.median(mid))
    T = camera_from_stage_transform(distance_mm, facing_rad, camera_height_mm)
    depth = kp[..., pelvis_index, :] @ T[2, :3] + T[2, 3]
    if depth.size and float(depth.min()) < min_depth_mm:
        T[2, 3] += min_depth_mm - float(depth.min())
    return kp @ T[:3, :3].T + T[:3, 3], T
