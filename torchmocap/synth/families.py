"""Skeleton families: explicit, named mappings from BVH skeletons onto our key points.

One :class:`SkeletonFamily` per skeleton family: iClone CC (``CC_Base_*``), DAZ
(``hip/abdomen/chest/...``), the classic CMU 31-joint BVH (``Hips/LeftArm/LeftForeArm/...``) and
the "native" CMU 31-joint naming (``Hips/LeftShoulder/LeftElbow/LeftWrist/...``);
:func:`detect_family` picks the one whose joints a file has. Key point names:
:data:`torchmocap.synth.keypoints.ALL_KEYPOINTS`.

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

from torchmocap.synth.bvh import BvhMotion

__all__ = [
    "KeypointRule", "HeadFromEyes", "SkeletonFamily", "FAMILIES", "ICLONE_CC", "DAZ", "CMU31", "CMU31_NATIVE",
    "RetargetError", "detect_family", "resolve_family", "unit_vectors", "HEAD_CENTRE_ABOVE_SKULL_BASE_MM",
    "HEAD_CENTRE_FORWARD_MM", "EYES_ELEVATION_RAD", "DAZ_ASSUMED_STATURE_MM", "EYE_HEIGHT_FRACTION", "CMU_UNIT_MM",
]

HEAD_CENTRE_ABOVE_SKULL_BASE_MM = 85.0
"""Head centre above the atlanto-occipital joint (adult head: ~230 mm chin to crown, the joint
about 1/3 up from the chin and a little behind the centre)."""
HEAD_CENTRE_FORWARD_MM = 10.0
"""Head centre in front of the skull-base joint, along the head's forward axis (mm)."""
EYES_ELEVATION_RAD = math.pi / 4
"""Angle of the eyes above the head's forward axis, seen from the skull-base joint."""
DAZ_ASSUMED_STATURE_MM = 1700.0
"""Stature (mm) a DAZ clip (a file without a unit) is scaled to."""
EYE_HEIGHT_FRACTION = 0.936
"""Eye height / stature for adults (anthropometric tables, both sexes)."""


class RetargetError(ValueError):
    """A BVH skeleton that no family fits, or a mapping that gives implausible body sizes."""


def unit_vectors(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """``v [..., 3]`` divided by its length (lengths below ``eps`` count as ``eps``)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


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
        y = unit_vectors(EL - ER)
        v = 0.5 * (EL + ER) - H
        n = unit_vectors(v - (v * y).sum(-1, keepdims=True) * y)
        m = np.cross(y, n)  # n rotated by +90 deg about y (toward forward / down)
        c, s = math.cos(self.elevation_rad), math.sin(self.elevation_rad)
        return n * c + m * s, n * s - m * c


@dataclass(frozen=True)
class SkeletonFamily:
    """A named mapping from one BVH skeleton family onto our key points.

    mm_per_unit: file unit in mm, or None to scale by the stature estimate to ``assumed_stature_mm``.
    up_axis: the file's vertical axis ("y" for all families here).
    stature_ref: joints whose mean height above the feet, divided by ``stature_fraction``,
        estimates the stature (see :func:`torchmocap.synth.retarget.stature_units`).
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
"""The CMU ASF length unit (mm): 1 unit = 1 / 0.45 inch."""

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


def resolve_family(motion: BvhMotion, family: SkeletonFamily | str | None = None) -> SkeletonFamily:
    """``family`` (a :class:`SkeletonFamily`, its name, or None to detect it from the joint
    names), checked against the joints of ``motion``; RetargetError otherwise."""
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
    return fam
