"""Tables of the articulated body models: joints (DOFs), key points and body primitives.

A model is data, not code: the 17-DOF upper body of the paper and the 25-DOF full body are two
``SkeletonSpec`` tables read by the same URDF builder, kinematics and edge code.

Body frame (every link at rest): x forward (toward the camera when facing it), y the subject's
own left, z up. The root sits at the pelvis; its three translations are along the *camera*
axes (mm) and a fixed base rotation turns the body frame to face the camera, so the rest pose is
a person standing upright facing the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from torchmocap.body.subject import SubjectMeasurements

__all__ = ["Dof", "Segment", "Keypoint", "Primitive", "SkeletonSpec", "UPPER_BODY_17", "FULL_BODY_25",
           "SKELETONS", "R_CAMERA_BODY"]

Vec3 = tuple[float, float, float]
Offset = Callable[[SubjectMeasurements], Vec3]

# Columns: the body's forward (x), left (y) and up (z) axes in the camera frame, for a person
# facing the camera: forward = -z_cam, left = +x_cam (image right), up = -y_cam.
R_CAMERA_BODY = ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0))


@dataclass(frozen=True)
class Dof:
    """One degree of freedom: a revolute (rad) or prismatic (mm) joint about/along ``axis``."""

    name: str
    axis: Vec3
    lower: float
    upper: float
    rest: float = 0.0
    kind: str = "revolute"
    noise: float = 0.05
    """Per-frame propagation noise standard deviation (rad or mm) before amplification."""


@dataclass(frozen=True)
class Segment:
    """A rigid link attached to ``parent`` at ``origin`` (in the parent's frame) by ``dofs``.

    Several DOFs at one origin become a chain of joints applied in the listed order.
    """

    link: str
    parent: str
    origin: Offset
    dofs: tuple[Dof, ...]


@dataclass(frozen=True)
class Keypoint:
    """A named 3D point fixed in ``link``'s frame."""

    name: str
    link: str
    offset: Offset


@dataclass(frozen=True)
class Primitive:
    """A body part: an elliptic truncated cone from ``a`` to ``b`` in ``link``'s frame.

    Radii are (lateral, depth) at each end, with lateral along ``lateral_axis`` (link frame) and
    depth along the third axis. Round cones have equal radii. ``garment`` tells which colour
    covers the part: only ``shirt`` parts produce silhouette edges by default.
    """

    name: str
    link: str
    a: Offset
    b: Offset
    radii_a: Callable[[SubjectMeasurements], tuple[float, float]]
    radii_b: Callable[[SubjectMeasurements], tuple[float, float]]
    lateral_axis: Vec3
    garment: str
    kind: str = "cone"
    """``cone`` (a to b) or ``sphere`` (centre a, radius radii_a[0]; b unused)."""
    caps: tuple[str, ...] = ()
    """Ends ("a", "b") where the garment ends across the part (the shirt's hem): the outer arc
    of their rims is sampled as silhouette edges too (``body.edges``)."""


@dataclass(frozen=True)
class SkeletonSpec:
    name: str
    segments: tuple[Segment, ...]
    keypoints: tuple[Keypoint, ...]
    primitives: tuple[Primitive, ...]
    blob_points: tuple[Keypoint, ...] = ()
    """Where the skin blobs' triangulated centroids sit on the model (head, left hand, right
    hand): the head's blob is the face, a little in front of and below the head centre, since
    hair covers the top and back of the head."""

    @property
    def dofs(self) -> tuple[Dof, ...]:
        return tuple(d for s in self.segments for d in s.dofs)


def _root_segment() -> Segment:
    return Segment("pelvis", "camera", lambda s: (0.0, 0.0, 0.0), (
        Dof("root_tx", (1, 0, 0), -2500.0, 2500.0, 0.0, "prismatic", noise=15.0),
        Dof("root_ty", (0, 1, 0), -2000.0, 2000.0, 250.0, "prismatic", noise=15.0),
        Dof("root_tz", (0, 0, 1), 800.0, 6000.0, 2500.0, "prismatic", noise=20.0),
        # rotations about the body's own axes (after the fixed base rotation): turn, lean, tilt
        Dof("root_yaw", (0, 0, 1), -math.pi, math.pi, 0.0, noise=0.08),
        Dof("root_pitch", (0, 1, 0), -0.7, 0.7, 0.0, noise=0.02),
        Dof("root_roll", (1, 0, 0), -0.5, 0.5, 0.0, noise=0.02),
    ))


def _arm_segments(side: str) -> tuple[Segment, ...]:
    sign = 1.0 if side == "left" else -1.0
    return (
        Segment(f"{side}_upper_arm", "pelvis",
                lambda s: (0.0, sign * s.shoulder_width / 2, s.torso_length), (
                    # flex > 0 lifts the arm forward, abd > 0 lifts it sideways away from the body
                    Dof(f"{side}_shoulder_flex", (0, -1, 0), -1.0, 3.1, 0.0, noise=0.08),
                    Dof(f"{side}_shoulder_abd", (sign, 0, 0), -0.4, 2.9, 0.15, noise=0.08),
                    Dof(f"{side}_shoulder_rot", (0, 0, sign), -1.6, 1.6, 0.0, noise=0.08),
                )),
        Segment(f"{side}_forearm", f"{side}_upper_arm", lambda s: (0.0, 0.0, -s.upper_arm_length), (
            # 2.5 rad (145 deg) is about the most a clothed arm bends
            Dof(f"{side}_elbow", (0, -1, 0), 0.0, 2.5, 0.2, noise=0.1),
        )),
    )


def _leg_segments(side: str) -> tuple[Segment, ...]:
    sign = 1.0 if side == "left" else -1.0
    return (
        Segment(f"{side}_thigh", "pelvis", lambda s: (0.0, sign * s.hip_width / 2, 0.0), (
            Dof(f"{side}_hip_flex", (0, -1, 0), -0.6, 2.2, 0.0, noise=0.06),
            Dof(f"{side}_hip_abd", (sign, 0, 0), -0.4, 1.2, 0.0, noise=0.04),
            Dof(f"{side}_hip_rot", (0, 0, sign), -0.8, 0.8, 0.0, noise=0.04),
        )),
        Segment(f"{side}_shin", f"{side}_thigh", lambda s: (0.0, 0.0, -s.thigh_length), (
            Dof(f"{side}_knee", (0, 1, 0), 0.0, 2.6, 0.0, noise=0.08),
        )),
    )


_NECK = Segment("head", "pelvis", lambda s: (0.0, 0.0, s.torso_length), (
    Dof("neck_yaw", (0, 0, 1), -1.3, 1.3, 0.0, noise=0.05),
    Dof("neck_pitch", (0, 1, 0), -0.7, 0.9, 0.0, noise=0.04),
    Dof("neck_roll", (1, 0, 0), -0.6, 0.6, 0.0, noise=0.04),
))


def _arm_keypoints(side: str) -> tuple[Keypoint, ...]:
    return (
        Keypoint(f"{side}_shoulder", f"{side}_upper_arm", lambda s: (0.0, 0.0, 0.0)),
        Keypoint(f"{side}_elbow", f"{side}_forearm", lambda s: (0.0, 0.0, 0.0)),
        Keypoint(f"{side}_wrist", f"{side}_forearm", lambda s: (0.0, 0.0, -s.forearm_length)),
        Keypoint(f"{side}_hand", f"{side}_forearm", lambda s: (0.0, 0.0, -s.forearm_length - s.hand_length)),
    )


def _leg_keypoints(side: str) -> tuple[Keypoint, ...]:
    return (
        Keypoint(f"{side}_hip", f"{side}_thigh", lambda s: (0.0, 0.0, 0.0)),
        Keypoint(f"{side}_knee", f"{side}_shin", lambda s: (0.0, 0.0, 0.0)),
        Keypoint(f"{side}_ankle", f"{side}_shin", lambda s: (0.0, 0.0, -s.shin_length)),
    )


_ORIGIN: Offset = lambda s: (0.0, 0.0, 0.0)  # noqa: E731

# the torso's shirt reaches from its hem, a little below the pelvis joint, to the shoulders; it
# narrows from the waist down to the hem, and the hem is a silhouette edge across it (a cap)
_WAIST = Primitive("waist", "pelvis", lambda s: (0.0, 0.0, -s.shirt_hem_below_pelvis),
                   lambda s: (0.0, 0.0, s.waist_height),
                   lambda s: (s.hem_width_ratio * s.torso_radius, s.hem_width_ratio * s.torso_depth_radius),
                   lambda s: (s.torso_radius, s.torso_depth_radius), (0, 1, 0), "shirt", caps=("a",))
_TORSO = Primitive("torso", "pelvis", lambda s: (0.0, 0.0, s.waist_height),
                   lambda s: (0.0, 0.0, s.torso_length),
                   lambda s: (s.torso_radius, s.torso_depth_radius),
                   lambda s: (s.torso_radius, s.torso_depth_radius), (0, 1, 0), "shirt")
_HEAD = Primitive("head", "head", lambda s: (0.0, 0.0, s.neck_to_head), lambda s: (0.0, 0.0, s.neck_to_head),
                  lambda s: (s.head_radius,) * 2, lambda s: (s.head_radius,) * 2, (0, 1, 0), "skin", "sphere")


def _arm_primitives(side: str) -> tuple[Primitive, ...]:
    return (
        Primitive(f"{side}_upper_arm", f"{side}_upper_arm", _ORIGIN, lambda s: (0.0, 0.0, -s.upper_arm_length),
                  lambda s: (s.upper_arm_radius,) * 2, lambda s: (s.forearm_radius * 1.05,) * 2, (0, 1, 0), "shirt"),
        Primitive(f"{side}_forearm", f"{side}_forearm", _ORIGIN, lambda s: (0.0, 0.0, -s.forearm_length),
                  lambda s: (s.forearm_radius,) * 2, lambda s: (s.forearm_radius * 0.8,) * 2, (0, 1, 0), "shirt"),
        Primitive(f"{side}_hand", f"{side}_forearm", lambda s: (0.0, 0.0, -s.forearm_length - s.hand_length),
                  lambda s: (0.0, 0.0, -s.forearm_length - s.hand_length),
                  lambda s: (s.hand_radius,) * 2, lambda s: (s.hand_radius,) * 2, (1, 0, 0), "skin", "sphere"),
    )


def _leg_primitives(side: str) -> tuple[Primitive, ...]:
    return (
        Primitive(f"{side}_thigh", f"{side}_thigh", _ORIGIN, lambda s: (0.0, 0.0, -s.thigh_length),
                  lambda s: (s.thigh_radius,) * 2, lambda s: (s.shin_radius * 1.1,) * 2, (0, 1, 0), "trousers"),
        Primitive(f"{side}_shin", f"{side}_shin", _ORIGIN, lambda s: (0.0, 0.0, -s.shin_length),
                  lambda s: (s.shin_radius,) * 2, lambda s: (s.shin_radius * 0.75,) * 2, (0, 1, 0), "trousers"),
    )


_UPPER_KEYPOINTS = (
    Keypoint("pelvis", "pelvis", _ORIGIN),
    Keypoint("neck", "pelvis", lambda s: (0.0, 0.0, s.torso_length)),
    Keypoint("head", "head", lambda s: (0.0, 0.0, s.neck_to_head)),
    *_arm_keypoints("left"),
    *_arm_keypoints("right"),
)

_BLOB_POINTS = (
    # The centroid of a skin region in each image is about the projection of the centre of the
    # skin-covered cap (the head's contour passes near its centre plane), so the triangulated
    # face sits only a little in front of the head centre, and below it (hair covers the top).
    Keypoint("face", "head", lambda s: (s.face_forward_ratio * s.head_radius, 0.0,
                                      s.neck_to_head - s.face_drop_ratio * s.head_radius)),
    Keypoint("left_hand", "left_forearm", lambda s: (0.0, 0.0, -s.forearm_length - s.hand_length)),
    Keypoint("right_hand", "right_forearm", lambda s: (0.0, 0.0, -s.forearm_length - s.hand_length)),
)

UPPER_BODY_17 = SkeletonSpec(
    "upper17",
    (_root_segment(), _NECK, *_arm_segments("left"), *_arm_segments("right")),
    _UPPER_KEYPOINTS,
    (_WAIST, _TORSO, *_arm_primitives("left"), *_arm_primitives("right"), _HEAD),
    _BLOB_POINTS,
)

FULL_BODY_25 = SkeletonSpec(
    "full25",
    UPPER_BODY_17.segments + (*_leg_segments("left"), *_leg_segments("right")),
    _UPPER_KEYPOINTS + (*_leg_keypoints("left"), *_leg_keypoints("right")),
    UPPER_BODY_17.primitives + (*_leg_primitives("left"), *_leg_primitives("right")),
    _BLOB_POINTS,
)

SKELETONS = {spec.name: spec for spec in (UPPER_BODY_17, FULL_BODY_25)}
