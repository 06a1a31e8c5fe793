"""From BVH skeletons to our key points, subject measurements and body-model poses.

Three steps:

1. :func:`map_bvh` maps a parsed BVH (:mod:`torchmocap.synth.bvh`) onto our key points
   (DESIGN.md §5 names; the 11 upper-body ones plus hips, knees and ankles) in a *stage* frame
   (mm; x the subject's initial forward, y the subject's left, z up, origin on the floor below
   the clip's mean pelvis) by an explicit, named :class:`SkeletonFamily` mapping per skeleton
   family: iClone CC (``CC_Base_*``), DAZ (``hip/abdomen/chest/...``), the classic CMU 31-joint
   BVH (``Hips/LeftArm/LeftForeArm/...``) and the "native" CMU 31-joint naming
   (``Hips/LeftShoulder/LeftElbow/LeftWrist/...``).
2. :func:`stage_to_camera` places the stage in front of the left camera (subject facing it
   at a given distance); :func:`subject_from_keypoints` measures bone lengths.
3. :func:`fit_body_model` fits the BodyModel's DOFs to the camera-frame key points over all
   frames at once (batched inverse kinematics with autograd).

Key point definitions (shared by every family; joint names per family in the tables below):

* ``pelvis``: midpoint of the two hip joints (the body model's root sits there; the full-body
  model puts its hips at pelvis +- hip_width / 2).
* ``neck``: midpoint of the two shoulder joints (the body model's definition, not the BVH neck).
* ``head``: the head centre. CMU skeletons: midpoint of the Head joint and its End Site (top of
  the head). iClone and DAZ (head joint at the skull base, no head-top site, but eyes): a head
  frame rigid with the skull from the head joint H and the eyes, taking the eyes to sit 45 deg
  above the forward direction as seen from H in a neutral head (both rigs: 44-46 deg); the
  centre is H + ``HEAD_CENTRE_ABOVE_SKULL_BASE_MM`` along the head's up axis +
  ``HEAD_CENTRE_FORWARD_MM`` along its forward axis, so it follows nods and tilts.
  ``face_forward`` (for the model's neck yaw) is that head forward axis; for CMU the Head
  joint's local +z (its rest pose faces +z with local frames equal to the file frame).
* ``*_hand``: centre of the hand = midpoint of the wrist and the middle-finger base (iClone,
  DAZ) or of the wrist and the finger-tip End Site (CMU, whose hand bones are short).
* ``*_shoulder/_elbow/_wrist/_hip/_knee/_ankle``: the corresponding joint centres.

Units: iClone is in cm, CMU in its ASF unit (1 unit = 0.0254 / 0.45 m = 56.44 mm), and the DAZ
file in an unnamed unit (about 1.2 units = body height), which we normalise by the eye height
to a stature of ``DAZ_ASSUMED_STATURE_MM`` (eye height = 0.936 x stature, adult mean).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
import torch

from torchmocap.synth.bvh import BvhMotion, load_bvh

__all__ = [
    "UPPER_KEYPOINTS", "LEG_KEYPOINTS", "ALL_KEYPOINTS", "KeypointRule", "SkeletonFamily",
    "FAMILIES", "RetargetError", "StageKeypoints", "detect_family", "map_bvh", "load_bvh_keypoints",
    "stage_to_camera", "camera_from_stage_transform", "resample_keypoints",
    "HEAD_CENTRE_ABOVE_SKULL_BASE_MM", "HeadFromEyes", "DAZ_ASSUMED_STATURE_MM",
    "remove_travel", "horizontal_travel_mm", "subject_from_keypoints", "initial_guess", "fit_body_model", "FitResult", "R_CAMERA_STAGE",
]

UPPER_KEYPOINTS = ("pelvis", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
                   "right_shoulder", "right_elbow", "right_wrist", "right_hand")
LEG_KEYPOINTS = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
ALL_KEYPOINTS = UPPER_KEYPOINTS + LEG_KEYPOINTS

HEAD_CENTRE_ABOVE_SKULL_BASE_MM = 85.0
"""Head centre above the atlanto-occipital joint (adult head: ~230 mm chin to crown, the joint
about 1/3 up from the chin and a little behind the centre)."""
HEAD_CENTRE_FORWARD_MM = 10.0
EYES_ELEVATION_RAD = math.pi / 4
"""Angle of the eyes above the head's forward axis, seen from the skull-base joint."""
DAZ_ASSUMED_STATURE_MM = 1700.0
EYE_HEIGHT_FRACTION = 0.936
"""Eye height / stature for adults (anthropometric tables, both sexes)."""


class RetargetError(ValueError):
    """A BVH skeleton that no family fits, or a mapping that gives implausible body sizes."""


@dataclass(frozen=True)
class KeypointRule:
    """point = sum_i w_i * joint_i  (+ extend_mm along unit(joint[to] - joint[from]))."""

    weights: tuple[tuple[str, float], ...]
    extend: tuple[str, str, float] | None = None  # (from_joint, to_joint, distance_mm)

    def joints(self) -> set[str]:
        names = {n for n, _ in self.weights}
        if self.extend:
            names |= {self.extend[0], self.extend[1]}
        return names


def _j(name: str) -> KeypointRule:
    return KeypointRule(((name, 1.0),))


def _mid(a: str, b: str) -> KeypointRule:
    return KeypointRule(((a, 0.5), (b, 0.5)))


@dataclass(frozen=True)
class HeadFromEyes:
    """Head centre and face direction from a skull-base head joint and the two eyes."""

    head: str
    eye_left: str
    eye_right: str
    up_mm: float = HEAD_CENTRE_ABOVE_SKULL_BASE_MM
    forward_mm: float = HEAD_CENTRE_FORWARD_MM
    elevation_rad: float = EYES_ELEVATION_RAD

    def joints(self) -> set[str]:
        return {self.head, self.eye_left, self.eye_right}

    def frame(self, H: np.ndarray, EL: np.ndarray, ER: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forward [T,3], up [T,3]) unit axes of the head."""
        y = _unit(EL - ER)
        v = 0.5 * (EL + ER) - H
        n = _unit(v - (v * y).sum(-1, keepdims=True) * y)
        m = np.cross(y, n)  # n rotated by +90 deg about y (toward forward / down)
        c, s = math.cos(self.elevation_rad), math.sin(self.elevation_rad)
        return n * c + m * s, n * s - m * c


@dataclass(frozen=True)
class SkeletonFamily:
    """A named mapping from one BVH skeleton family onto our key points.

    mm_per_unit: file unit in mm, or None to scale by the stature estimate to ``assumed_stature_mm``.
    up_axis: the file's vertical axis ("y" for all families here).
    stature_ref: joints whose mean height, divided by ``stature_fraction``, estimates the stature.
    """

    name: str
    description: str
    rules: dict[str, KeypointRule]
    mm_per_unit: float | None
    stature_ref: tuple[str, ...]
    stature_fraction: float
    up_axis: str = "y"
    assumed_stature_mm: float | None = None
    head: HeadFromEyes | None = None
    """Head centre and face direction from the eyes (overrides ``rules["head"]``)."""
    face: tuple[str, ...] = ()
    """("axis", joint, "z"): the face looks along this joint's local axis; used when ``head``
    is None."""

    def required(self) -> set[str]:
        names: set[str] = set(self.stature_ref)
        for r in self.rules.values():
            names |= r.joints()
        if self.head is not None:
            names |= self.head.joints()
        if self.head is None:
            names.add(self.face[1])
        return names


def _arms_legs(table: dict[str, str], hand: dict[str, KeypointRule]) -> dict[str, KeypointRule]:
    rules = {k: _j(v) for k, v in table.items()}
    rules.update(hand)
    rules["pelvis"] = _mid(table["left_hip"], table["right_hip"])
    rules["neck"] = _mid(table["left_shoulder"], table["right_shoulder"])
    return rules


_CC = "CC_Base_"
ICLONE_CC = SkeletonFamily(
    "iclone_cc", "Reallusion iClone Character Creator rig (CC_Base_* joints), cm, Y up",
    {
        **_arms_legs(
            {f"{s}_{p}": f"{_CC}{S}_{b}" for s, S in (("left", "L"), ("right", "R"))
             for p, b in (("shoulder", "Upperarm"), ("elbow", "Forearm"), ("wrist", "Hand"),
                          ("hip", "Thigh"), ("knee", "Calf"), ("ankle", "Foot"))},
            {"left_hand": _mid(f"{_CC}L_Hand", f"{_CC}L_Mid1"),
             "right_hand": _mid(f"{_CC}R_Hand", f"{_CC}R_Mid1")}),
    },
    mm_per_unit=10.0, stature_ref=(f"{_CC}L_Eye", f"{_CC}R_Eye"), stature_fraction=EYE_HEIGHT_FRACTION,
    head=HeadFromEyes(f"{_CC}Head", f"{_CC}L_Eye", f"{_CC}R_Eye"),
)

DAZ = SkeletonFamily(
    "daz", "DAZ / Poser style (hip, abdomen, chest, neck, head, lShldr, lForeArm, lHand), Y up",
    {
        **_arms_legs(
            {"left_shoulder": "lShldr", "left_elbow": "lForeArm", "left_wrist": "lHand",
             "right_shoulder": "rShldr", "right_elbow": "rForeArm", "right_wrist": "rHand",
             "left_hip": "lThigh", "left_knee": "lShin", "left_ankle": "lFoot",
             "right_hip": "rThigh", "right_knee": "rShin", "right_ankle": "rFoot"},
            {"left_hand": _mid("lHand", "lMid1"), "right_hand": _mid("rHand", "rMid1")}),
    },
    mm_per_unit=None, stature_ref=("leftEye", "rightEye"), stature_fraction=EYE_HEIGHT_FRACTION,
    assumed_stature_mm=DAZ_ASSUMED_STATURE_MM, head=HeadFromEyes("head", "leftEye", "rightEye"),
)

CMU_UNIT_MM = 25.4 / 0.45

CMU31 = SkeletonFamily(
    "cmu31", "classic CMU 31-joint BVH (Hips, LeftUpLeg, LeftArm, LeftForeArm, LeftHand, "
             "LeftFingerBase, Neck1, Head), ASF units, Y up",
    {
        **_arms_legs(
            {"left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
             "right_shoulder": "RightArm", "right_elbow": "RightForeArm", "right_wrist": "RightHand",
             "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
             "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot"},
            {"left_hand": _mid("LeftHand", "LeftHandIndex1_EndSite"),
             "right_hand": _mid("RightHand", "RightHandIndex1_EndSite")}),
        "head": _mid("Head", "Head_EndSite"),
    },
    mm_per_unit=CMU_UNIT_MM, stature_ref=("Head_EndSite",), stature_fraction=1.0,
    face=("axis", "Head", "z"),
)

CMU31_NATIVE = SkeletonFamily(
    "cmu31_native", "CMU 31-joint skeleton with ASF-like names (Hips, LeftHip, LeftShoulder = "
                    "upper arm, LeftElbow, LeftWrist, lhand, LFingers, Head), ASF units, Y up",
    {
        **_arms_legs(
            {"left_shoulder": "LeftShoulder", "left_elbow": "LeftElbow", "left_wrist": "LeftWrist",
             "right_shoulder": "RightShoulder", "right_elbow": "RightElbow", "right_wrist": "RightWrist",
             "left_hip": "LeftHip", "left_knee": "LeftKnee", "left_ankle": "LeftAnkle",
             "right_hip": "RightHip", "right_knee": "RightKnee", "right_ankle": "RightAnkle"},
            {"left_hand": _mid("LeftWrist", "LFingers_EndSite"),
             "right_hand": _mid("RightWrist", "RFingers_EndSite")}),
        "head": _mid("Head", "Head_EndSite"),
    },
    mm_per_unit=CMU_UNIT_MM, stature_ref=("Head_EndSite",), stature_fraction=1.0,
    face=("axis", "Head", "z"),
)

FAMILIES: dict[str, SkeletonFamily] = {f.name: f for f in (ICLONE_CC, DAZ, CMU31, CMU31_NATIVE)}
"""Named mappings, tried in this order by :func:`detect_family`."""


def detect_family(motion: BvhMotion) -> SkeletonFamily:
    """The one family whose required joints are all in the file; RetargetError otherwise."""
    present = set(motion.joint_names)
    fits = [f for f in FAMILIES.values() if f.required() <= present]
    if len(fits) == 1:
        return fits[0]
    if len(fits) > 1:
        raise RetargetError(f"{motion.source}: skeleton fits several families "
                            f"({', '.join(f.name for f in fits)}); pass family= explicitly")
    detail = "; ".join(f"{f.name} lacks {sorted(f.required() - present)[:4]}" for f in FAMILIES.values())
    raise RetargetError(f"{motion.source}: no known skeleton family fits its joints "
                        f"(first joints: {motion.joint_names[:6]}). {detail}")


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


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _lead_in_frames(P: np.ndarray, max_lead: int = 10, factor: float = 5.0) -> int:
    """Number of leading frames to drop: a T-pose lead-in shows as jumps of the skeleton far
    above the clip's median per-frame motion within the first ``max_lead`` frames."""
    if P.shape[0] < 3 * max_lead:
        return 0
    d = np.linalg.norm(np.diff(P, axis=0), axis=-1).max(axis=1)  # [T-1]
    med = float(np.median(d))
    big = np.nonzero(d[:max_lead] > factor * max(med, 1e-12))[0]
    return int(big[-1]) + 1 if big.size else 0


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
    if family is None:
        fam = detect_family(motion)
    elif isinstance(family, str):
        if family not in FAMILIES:
            raise RetargetError(f"unknown skeleton family {family!r} (known: {', '.join(FAMILIES)})")
        fam = FAMILIES[family]
    else:
        fam = family
    missing = fam.required() - set(motion.joint_names)
    if missing:
        raise RetargetError(f"{motion.source}: family {fam.name} needs joints {sorted(missing)}")

    Rg, P = motion.global_transforms()  # file units/axes
    if start_frame is None:
        start_frame = _lead_in_frames(P)
    Rg, P = Rg[start_frame:], P[start_frame:]
    if P.shape[0] < 1:
        raise RetargetError(f"{motion.source}: no frames left after start_frame={start_frame}")
    A = _UP_PERM[fam.up_axis]
    P = P @ A.T  # z up now (file units)
    idx = {n: i for i, n in enumerate(motion.joint_names)}

    # Units.
    floor = float(np.percentile(P[..., 2].min(axis=1), 2.0))
    ref_h = P[:, [idx[n] for n in fam.stature_ref], 2].mean(axis=1) - floor
    stature_units = float(np.percentile(ref_h, 95.0)) / fam.stature_fraction
    if fam.mm_per_unit is None:
        mm_per_unit = fam.assumed_stature_mm / stature_units
    else:
        mm_per_unit = fam.mm_per_unit
    stature_mm = stature_units * mm_per_unit
    if not 1200.0 <= stature_mm <= 2200.0:
        raise RetargetError(f"{motion.source}: family {fam.name} gives a stature of {stature_mm:.0f} mm "
                            f"(unit {mm_per_unit:.3g} mm); the unit or the mapping is wrong")
    P = (P - np.array([0.0, 0.0, floor])) * mm_per_unit

    names = UPPER_KEYPOINTS + (LEG_KEYPOINTS if legs else ())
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
            p = p + dist * _unit(P[:, idx[b]] - P[:, idx[a]])
        K[:, k] = p

    # Face direction (file frame -> z-up frame), before the heading rotation.
    if face is None:
        ax = np.zeros(3)
        ax["xyz".index(fam.face[2])] = 1.0
        face = (Rg[:, idx[fam.face[1]]] @ ax) @ A.T
    face = _unit(face)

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
# Stage axes (x forward, y left, z up) for a subject facing the camera: forward = -z_cam,
# left = +x_cam (appears on the image's right), up = -y_cam. Same as body.skeleton.R_CAMERA_BODY.
R_CAMERA_STAGE = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def camera_from_stage_transform(distance_mm: float = 2500.0, facing_rad: float = 0.0,
                                camera_height_mm: float = 1300.0) -> np.ndarray:
    """T_cam_stage [4, 4]: the stage origin (floor point) at ``distance_mm`` along the optical
    axis, the floor ``camera_height_mm`` below the camera, the stage's +x (the subject's initial
    forward) turned toward the camera and then by ``facing_rad`` about the vertical (positive:
    the subject turns to its left)."""
    c, s = math.cos(facing_rad), math.sin(facing_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = R_CAMERA_STAGE @ Rz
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


# --------------------------------------------------------------------------- measurements
def subject_from_keypoints(kp_mm, names=None, stature_mm: float | None = None):
    """Subject measurements from key points ``[T, K, 3]`` (mm; any frame).

    Bone lengths are medians over frames (left and right averaged): shoulder_width,
    torso_length (pelvis to neck), neck_to_head, upper_arm_length, forearm_length, hand_length,
    and with leg key points hip_width, thigh_length, shin_length. Radii are the defaults scaled
    by body size: the torso's half width by shoulder_width / default, the rest by the ratio of
    torso_length + neck_to_head + upper arm + forearm to the defaults' (or by stature_mm / 1750
    when given).

    names: key point names of the K columns (default: UPPER_KEYPOINTS then LEG_KEYPOINTS).
    """
    from torchmocap.body.subject import SubjectMeasurements

    kp = np.asarray(kp_mm.detach().cpu().numpy() if hasattr(kp_mm, "detach") else kp_mm, dtype=np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    names = tuple(names) if names is not None else ALL_KEYPOINTS[: kp.shape[1]]
    ix = {n: i for i, n in enumerate(names)}

    def L(a: str, b: str) -> float:
        return float(np.median(np.linalg.norm(kp[:, ix[a]] - kp[:, ix[b]], axis=-1)))

    def LR(a: str, b: str) -> float:
        return 0.5 * (L(f"left_{a}", f"left_{b}") + L(f"right_{a}", f"right_{b}"))

    d = SubjectMeasurements()
    m = dict(shoulder_width=L("left_shoulder", "right_shoulder"), torso_length=L("pelvis", "neck"),
             neck_to_head=L("neck", "head"), upper_arm_length=LR("shoulder", "elbow"),
             forearm_length=LR("elbow", "wrist"), hand_length=LR("wrist", "hand"))
    if all(n in ix for n in LEG_KEYPOINTS):
        m.update(hip_width=L("left_hip", "right_hip"), thigh_length=LR("hip", "knee"),
                 shin_length=LR("knee", "ankle"))
    if stature_mm is not None:
        s = stature_mm / 1750.0
    else:
        keys = ("torso_length", "neck_to_head", "upper_arm_length", "forearm_length")
        s = sum(m[k] for k in keys) / sum(getattr(d, k) for k in keys)
    sw = m["shoulder_width"] / d.shoulder_width
    m.update(head_radius=d.head_radius * s, torso_radius=d.torso_radius * sw,
             torso_depth_radius=d.torso_depth_radius * s, upper_arm_radius=d.upper_arm_radius * s,
             forearm_radius=d.forearm_radius * s, hand_radius=d.hand_radius * s,
             thigh_radius=d.thigh_radius * s, shin_radius=d.shin_radius * s)
    for k in ("hip_width", "thigh_length", "shin_length"):
        m.setdefault(k, getattr(d, k) * s)
    for k, v in m.items():
        if not (np.isfinite(v) and v > 0):
            raise RetargetError(f"subject_from_keypoints: measurement {k} = {v} (degenerate key points)")
    return SubjectMeasurements(**{k: float(v) for k, v in m.items()})


# --------------------------------------------------------------------------- inverse kinematics
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _zyx_from_matrix(R):
    """(yaw, pitch, roll) with R = Rz(yaw) Ry(pitch) Rx(roll); R [..., 3, 3]."""
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return yaw, pitch, roll


def _limb_angles(d, e, sign: float, knee: bool):
    """Analytic angles of a 3+1 DOF limb from unit directions (parent frame) of the upper
    segment d [T,3] and the lower segment e [T,3]; the body model's conventions
    (skeleton.py: flex about -y, abduction about sign*x, rotation about sign*z, elbow flex about
    -y (arms) or knee about +y (legs); the segment hangs along -z at zero).
    Returns two candidate solutions [(flex, abd, rot, bend)] (arrays [T])."""
    out = []
    for alt in (False, True):
        sa = np.clip(sign * d[:, 1], -1.0, 1.0)
        a = np.arcsin(sa)
        f = np.arctan2(d[:, 0], -d[:, 2])
        if alt:
            a = np.pi - a
            f = f + np.pi
            f = (f + np.pi) % (2 * np.pi) - np.pi
        Rp = _ry(-f) @ _rx(sign * a)
        el = np.einsum("tba,tb->ta", Rp, e)  # R^T e
        bend = np.arccos(np.clip(-el[:, 2], -1.0, 1.0))
        if knee:
            rot = sign * np.arctan2(-el[:, 1], -el[:, 0])
        else:
            rot = sign * np.arctan2(el[:, 1], el[:, 0])
        small = np.sin(bend) < 0.05  # straight limb: rotation unobservable
        rot = np.where(small, 0.0, rot)
        out.append((f, a, rot, bend))
    return out


@dataclass
class FitResult:
    """Batched IK result.

    q: [T, D] float32 fitted DOFs (rad; root translation mm, camera frame), within limits
        (root_yaw wrapped to [-pi, pi)).
    residual_mm: [T, K] distance of each model key point to its target.
    per_joint_mm: mean residual per key point name.
    """

    q: "torch.Tensor"
    residual_mm: "torch.Tensor"
    per_joint_mm: dict[str, float]
    keypoint_names: tuple[str, ...]
    iterations: int
    loss: float


def initial_guess(kp_cam_mm: np.ndarray, model, names=None, face_forward_cam: np.ndarray | None = None) -> np.ndarray:
    """A rough analytic q [T, D] (float64): the root from the pelvis, neck and shoulders, the
    limbs by closed-form angles in the (clamped) torso frame, the neck from the head direction
    (and the face direction when given)."""
    kp = np.asarray(kp_cam_mm, dtype=np.float64)
    names = tuple(names) if names is not None else tuple(model.keypoint_names)
    ix = {n: i for i, n in enumerate(names)}
    col = {n: i for i, n in enumerate(model.dof_names)}
    lo = model.lower.double().cpu().numpy()
    hi = model.upper.double().cpu().numpy()
    T = kp.shape[0]
    q = np.tile(model.rest_pose.double().cpu().numpy(), (T, 1))
    P = lambda n: kp[:, ix[n]]  # noqa: E731
    q[:, [col["root_tx"], col["root_ty"], col["root_tz"]]] = P("pelvis")
    up = _unit(P("neck") - P("pelvis"))
    lr = P("left_shoulder") - P("right_shoulder")
    if "left_hip" in ix and "right_hip" in ix:
        lr = lr + (P("left_hip") - P("right_hip"))
    left = _unit(lr - (lr * up).sum(-1, keepdims=True) * up)
    fwd = np.cross(left, up)
    Rcb = np.stack([fwd, left, up], axis=-1)  # columns: body axes in the camera frame
    Rloc = R_CAMERA_STAGE.T @ Rcb
    yaw, pitch, roll = _zyx_from_matrix(Rloc)
    yaw = np.unwrap(yaw)
    pitch = np.clip(pitch, lo[col["root_pitch"]], hi[col["root_pitch"]])
    roll = np.clip(roll, lo[col["root_roll"]], hi[col["root_roll"]])
    q[:, col["root_yaw"]], q[:, col["root_pitch"]], q[:, col["root_roll"]] = yaw, pitch, roll
    Rt = R_CAMERA_STAGE @ _rz(yaw) @ _ry(pitch) @ _rx(roll)  # torso frame actually used
    to_torso = lambda v: np.einsum("tba,tb->ta", Rt, v)  # noqa: E731

    # Neck: yaw from the face direction, pitch and roll from the head direction.
    h = _unit(to_torso(P("head") - P("neck")))
    ny = np.zeros(T)
    if face_forward_cam is not None and "neck_yaw" in col:
        fl = to_torso(np.asarray(face_forward_cam, dtype=np.float64))
        ny = np.clip(np.arctan2(fl[:, 1], fl[:, 0]), lo[col["neck_yaw"]], hi[col["neck_yaw"]])
    if "neck_yaw" in col:
        hl = np.einsum("tba,tb->ta", _rz(ny), h)
        q[:, col["neck_yaw"]] = ny
        q[:, col["neck_roll"]] = -np.arcsin(np.clip(hl[:, 1], -1, 1))
        q[:, col["neck_pitch"]] = np.arctan2(hl[:, 0], hl[:, 2])

    limbs = [("shoulder", "elbow", "wrist", "shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow", False)]
    if "left_hip" in ix and "left_hip_flex" in col:
        limbs.append(("hip", "knee", "ankle", "hip_flex", "hip_abd", "hip_rot", "knee", True))
    for a, b, c, fn, an, rn, bn, knee in limbs:
        for side, sign in (("left", 1.0), ("right", -1.0)):
            d = _unit(to_torso(P(f"{side}_{b}") - P(f"{side}_{a}")))
            e = _unit(to_torso(P(f"{side}_{c}") - P(f"{side}_{b}")))
            cols = [col[f"{side}_{fn}"], col[f"{side}_{an}"], col[f"{side}_{rn}"], col[f"{side}_{bn}"]]
            best, best_v = None, None
            for sol in _limb_angles(d, e, sign, knee):
                v = np.stack(sol, -1)
                viol = (np.maximum(lo[cols] - v, 0) + np.maximum(v - hi[cols], 0)).sum(-1)
                if best is None:
                    best, best_v = v, viol
                else:
                    take = viol < best_v - 1e-9
                    best = np.where(take[:, None], v, best)
                    best_v = np.minimum(viol, best_v)
            q[:, cols] = best
    keep = np.ones(model.D, dtype=bool)
    keep[col["root_yaw"]] = False
    q[:, keep] = np.clip(q[:, keep], lo[keep], hi[keep])
    return q


ACC_SCALE_RAD_S2 = 400.0
ACC_SCALE_MM_S2 = 20000.0
"""Accelerations that cost as much as a 10 mm key point error: weak smoothing that damps IK
jitter and ill-determined DOFs without biasing fast arm motions (a wave: ~50 rad/s^2)."""


def fit_body_model(kp_cam_mm, model, names=None, *, fps: float = 30.0,
                   face_forward_cam=None, face_weight: float = 0.3, smooth_weight: float = 1.0,
                   prior_weight: float = 1e-3, max_iter: int = 40, init=None,
                   joint_weights: dict[str, float] | None = None, method: str = "lm",
                   tol: float = 1e-7, num_threads: int | None = 1) -> FitResult:
    """Batched inverse kinematics of the BodyModel over all frames at once.

    Minimises over q [T, D], within the joint limits (the root yaw is periodic: free, wrapped
    to [-pi, pi) at the end; translations free)::

        sum_t sum_k w_k |kp_k(q_t) - target_tk|^2 / (10 mm)^2                     (key points)
      + face_weight   * sum_t |x_head(q_t) - face_t|^2 (100 mm / 10 mm)^2        (face direction)
      + smooth_weight * sum_t sum_d (d2q_td/dt2 / (ACC_SCALE_RAD_S2 | _MM_S2))^2  (smoothness)
      + prior_weight  * sum_t |q_t - q_init,t|^2 (rad, 100 mm)                   (unobservables)

    started from :func:`initial_guess` (or ``init``). ``method="lm"`` (default): box-constrained
    Levenberg-Marquardt. Its Jacobian comes from autograd through ``model.forward`` (one
    backward pass per key point coordinate, all frames at once: frames are independent); its
    normal equations, block-banded because the smoothness couples neighbouring frames, are
    solved by conjugate gradients preconditioned with the per-frame D x D blocks (batched
    inverses); DOFs at a limit that the gradient pushes outward are held (active set) and steps
    are clamped to the limits. ``max_iter`` LM iterations. ``method="lbfgs"``: torch LBFGS
    (strong Wolfe) on a sigmoid reparametrisation of the limits, ``max_iter`` iterations
    (use 200+).

    kp_cam_mm: [T, K, 3] targets in the camera frame (mm), columns named by ``names`` (default
        the model's key point order); key points the model lacks are ignored.
    face_forward_cam: optional [T, 3] unit face directions (camera frame); drive neck_yaw.
    tol: LM stops when an iteration lowers the loss by less than this fraction.
    num_threads: torch intra-op threads during the fit (restored afterwards); the fit is many
        small tensor operations, for which extra threads only add synchronisation (5x slower
        with 2 threads on a busy 2-core machine). None leaves the setting alone.
    """
    if num_threads is not None and num_threads != torch.get_num_threads():
        before = torch.get_num_threads()
        torch.set_num_threads(num_threads)
        try:
            return fit_body_model(kp_cam_mm, model, names, fps=fps, face_forward_cam=face_forward_cam,
                                  face_weight=face_weight, smooth_weight=smooth_weight,
                                  prior_weight=prior_weight, max_iter=max_iter, init=init,
                                  joint_weights=joint_weights, method=method, tol=tol, num_threads=None)
        finally:
            torch.set_num_threads(before)
    kp = np.asarray(kp_cam_mm, dtype=np.float64)
    names = tuple(names) if names is not None else tuple(model.keypoint_names)
    use = [n for n in model.keypoint_names if n in names]
    if not use:
        raise RetargetError("fit_body_model: no key point names in common with the model")
    if method not in ("lm", "lbfgs"):
        raise ValueError(f"method must be 'lm' or 'lbfgs', got {method!r}")
    ix = {n: i for i, n in enumerate(names)}
    T, D = kp.shape[0], model.D
    col = {n: i for i, n in enumerate(model.dof_names)}
    q_init = initial_guess(kp, model, names, face_forward_cam) if init is None else \
        np.asarray(init.detach().cpu().numpy() if hasattr(init, "detach") else init, dtype=np.float64)

    f64 = torch.float64
    dtype, dev = model.lower.dtype, model.lower.device
    yaw_c = col["root_yaw"]
    trans = [col["root_tx"], col["root_ty"], col["root_tz"]]
    scale = torch.ones(D, dtype=f64, device=dev)
    scale[trans] = 100.0  # variables x = q / scale: translations in units of 100 mm
    lo = model.lower.to(f64) / scale
    hi = model.upper.to(f64) / scale
    lo[yaw_c], hi[yaw_c] = -math.inf, math.inf  # periodic
    x0 = torch.as_tensor(q_init, dtype=f64, device=dev) / scale
    x0 = torch.minimum(torch.maximum(x0, lo), hi)

    sigma = 10.0
    target = torch.as_tensor(kp[:, [ix[n] for n in use]], dtype=f64, device=dev).reshape(T, -1)
    kp_sel = torch.tensor([model.keypoint_names.index(n) for n in use], device=dev)
    wk = torch.tensor([(joint_weights or {}).get(n, 1.0) for n in use], dtype=f64, device=dev)
    wcol = (wk.sqrt() / sigma).repeat_interleave(3)
    face = None
    if face_forward_cam is not None and face_weight > 0 and "head" in model.link_names:
        face = torch.as_tensor(np.asarray(face_forward_cam), dtype=f64, device=dev)
        head_link = model.link_names.index("head")
        target = torch.cat([target, face], 1)
        wcol = torch.cat([wcol, torch.full((3,), math.sqrt(face_weight) * 100.0 / sigma, dtype=f64, device=dev)])
    acc_scale = torch.full((D,), ACC_SCALE_RAD_S2, dtype=f64, device=dev)
    acc_scale[trans] = ACC_SCALE_MM_S2
    # residual weights in x units: smoothness sqrt(w) * fps^2 * scale / acc_scale, prior sqrt(w)
    c_s = math.sqrt(smooth_weight) * fps ** 2 * scale / acc_scale if T >= 3 and smooth_weight > 0 else None
    c_p = math.sqrt(prior_weight) if prior_weight > 0 else 0.0

    def outputs(x):  # [T, M] model outputs matching target's columns
        pose = model.forward((x * scale).to(dtype))
        parts = [pose.keypoints_mm[:, kp_sel].reshape(T, -1)]
        if face is not None:
            parts.append(pose.link_poses[:, head_link, :3, 0])
        return torch.cat(parts, 1).to(f64)

    def d2(v):  # second difference along time [T-2, D]
        return v[2:] - 2 * v[1:-1] + v[:-2]

    def d2t(u):  # adjoint of d2: [T-2, D] -> [T, D]
        out = torch.zeros(T, u.shape[1], dtype=u.dtype, device=u.device)
        out[:-2] += u
        out[1:-1] -= 2 * u
        out[2:] += u
        return out

    def loss_of(x):
        total = (((outputs(x) - target) * wcol) ** 2).sum()
        if c_s is not None:
            total = total + ((d2(x) * c_s) ** 2).sum()
        total = total + c_p ** 2 * ((x - x0) ** 2).sum()
        return total / T

    n_iter = 0
    if method == "lbfgs":
        finite = torch.isfinite(lo)
        span = torch.where(finite, hi - lo, 1.0)
        frac = ((x0 - torch.where(finite, lo, 0.0)) / span).clamp(1e-3, 1 - 1e-3)
        z = torch.where(finite, torch.log(frac) - torch.log1p(-frac), x0).requires_grad_(True)

        def to_x(z):
            return torch.where(finite, torch.where(finite, lo, 0.0) + span * torch.sigmoid(z), z)

        opt = torch.optim.LBFGS([z], lr=1.0, max_iter=max_iter, history_size=30, tolerance_grad=1e-9,
                                tolerance_change=1e-12, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            L = loss_of(to_x(z))
            L.backward()
            return L

        opt.step(closure)
        n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
        x = to_x(z).detach()
    else:
        x = x0.clone()
        mu = 1e-3
        with torch.no_grad():
            loss = float(loss_of(x))
        w6 = torch.full((T, 1), 6.0, dtype=f64, device=dev)  # diagonal of d2^T d2
        if T >= 3:
            w6[0] = w6[-1] = 1.0
            if T >= 4:
                w6[1] = w6[-2] = 5.0
        eye = torch.eye(D, dtype=f64, device=dev)
        for n_iter in range(1, max_iter + 1):
            # Jacobian of the outputs w.r.t. x, all frames at once: one backward pass per output
            # column (the sum over frames separates them, frames being independent).
            xv = x.detach().requires_grad_(True)
            out = outputs(xv)
            M = out.shape[1]
            if T <= 256:  # one vmapped backward pass (faster for short clips)
                go = torch.eye(M, dtype=f64, device=dev)[:, None, :].expand(M, T, M)
                (J,) = torch.autograd.grad(out, xv, grad_outputs=go, is_grads_batched=True)
                J = J.permute(1, 0, 2)
            else:
                J = torch.empty(T, M, D, dtype=f64, device=dev)
                for m_ in range(M):
                    (g,) = torch.autograd.grad(out[:, m_].sum(), xv, retain_graph=m_ < M - 1)
                    J[:, m_] = g
            with torch.no_grad():
                r = (out.detach() - target) * wcol  # [T, M]
                Jw = J * wcol[None, :, None]
                grad = torch.einsum("tmd,tm->td", Jw, r) + c_p ** 2 * (x - x0)
                diag_h = torch.full((T, D), c_p ** 2, dtype=f64, device=dev)
                if c_s is not None:
                    grad = grad + c_s * d2t(d2(x) * c_s)
                    diag_h = diag_h + w6 * c_s ** 2
                # active set: at a limit with the descent direction pointing outward
                held = ((x <= lo + 1e-9) & (grad > 0)) | ((x >= hi - 1e-9) & (grad < 0))
                free = (~held).to(f64)
                JtJ = Jw.transpose(1, 2) @ Jw  # [T, D, D]
                base = JtJ + torch.diag_embed(diag_h)
                # Marquardt damping with a floor, so weakly constrained DOFs cannot jump
                dg = torch.diagonal(base, dim1=1, dim2=2)
                dg = torch.maximum(dg, 1e-2 * dg.mean())
                fm = free[:, :, None] * free[:, None, :]

                def H(v, lam):
                    v = v * free
                    y = torch.einsum("tde,te->td", JtJ, v) + (lam * dg + c_p ** 2) * v
                    if c_s is not None:
                        y = y + c_s * d2t(d2(c_s * v))
                    return y * free

                accepted = False
                for _ in range(10):
                    P = (base + torch.diag_embed(mu * dg)) * fm + torch.diag_embed(1.0 - free)
                    Pinv = torch.linalg.inv(P)
                    step = _pcg(lambda v: H(v, mu), -grad * free,
                                lambda v: torch.einsum("tde,te->td", Pinv, v) * free)
                    x_new = torch.minimum(torch.maximum(x + step, lo), hi)
                    new_loss = float(loss_of(x_new))
                    if new_loss < loss:
                        accepted = True
                        break
                    mu *= 4.0
            if not accepted:
                break
            rel = (loss - new_loss) / max(loss, 1e-30)
            x, loss = x_new, new_loss
            mu = max(mu / 3.0, 1e-9)
            if rel < tol or loss < 1e-6:  # 1e-6: ~0.01 mm rms per frame
                break

    with torch.no_grad():
        final = float(loss_of(x))
        q = x * scale
        q[:, yaw_c] = torch.remainder(q[:, yaw_c] + math.pi, 2 * math.pi) - math.pi
        q = torch.minimum(torch.maximum(q, model.lower.to(f64)), model.upper.to(f64)).to(dtype)
        kfit = model.keypoints(q)[:, kp_sel].to(f64)
        res = torch.linalg.norm(kfit - target[:, : 3 * len(use)].reshape(T, -1, 3), dim=-1)
    per_joint = {n: float(res[:, i].mean()) for i, n in enumerate(use)}
    return FitResult(q.detach(), res.to(dtype), per_joint, tuple(use), n_iter, final)


def _pcg(A, b, Minv, max_iter: int = 60, rtol: float = 1e-5):
    """Preconditioned conjugate gradients for A x = b on [T, D] tensors (A, Minv callables)."""
    x = torch.zeros_like(b)
    r = b.clone()
    zv = Minv(r)
    p = zv.clone()
    rz = (r * zv).sum()
    b_norm = float(b.norm()) + 1e-30
    for _ in range(max_iter):
        Ap = A(p)
        alpha = rz / (p * Ap).sum()
        x = x + alpha * p
        r = r - alpha * Ap
        if float(r.norm()) < rtol * b_norm:
            break
        zv = Minv(r)
        rz_new = (r * zv).sum()
        p = zv + (rz_new / rz) * p
        rz = rz_new
    return x
