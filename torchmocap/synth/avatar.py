"""The synthetic renderer's own body: shape, colours and primitives from key points.

Deliberately not the tracker's body model: a rounded, tapered body (round cones and ellipsoids
from :mod:`torchmocap.synth.raycast`) built from the 11 (or 17) key points of one frame, in the
order :data:`torchmocap.synth.keypoints.ALL_KEYPOINTS` (the tracker's joints, then the legs).
Body axes: forward (toward the camera at rest), the subject's own left, up. Every hit carries a
body part (:data:`PART_NAMES`) for masks and tests.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchmocap.synth.keypoints import ALL_KEYPOINTS
from torchmocap.synth.raycast import Ellipsoid, RoundCone, normalize

__all__ = ["PART_NAMES", "PART", "SKIN_PARTS", "SHIRT_PARTS", "BodyShape", "Appearance", "Clothing", "body_primitives"]

_KP = {n: i for i, n in enumerate(ALL_KEYPOINTS)}

PART_NAMES = ("torso", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
              "face", "hair", "neck", "left_hand", "right_hand", "trousers", "shoes",
              "skin_distractor", "shirt_distractor", "other_distractor", "left_bare_arm", "right_bare_arm")
"""What a pixel shows; ``RenderResult.part`` holds indices into this tuple (-1: wall or floor).
``*_bare_arm``: the skin-coloured arm below a short sleeve (:class:`Clothing`)."""
PART = {n: i for i, n in enumerate(PART_NAMES)}
SHIRT_PARTS = tuple(PART[n] for n in ("torso", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm"))
"""Part indices of the shirt-coloured body parts."""
SKIN_PARTS = tuple(PART[n] for n in ("face", "neck", "left_hand", "right_hand", "left_bare_arm", "right_bare_arm"))
"""Part indices of the skin-coloured body parts."""


@dataclass(frozen=True)
class BodyShape:
    """The renderer's own body dimensions (mm), deliberately a little off the tracker's model.

    Build with :meth:`from_subject` from the subject measurements the tracker assumes.
    """

    torso_length: float = 480.0
    shoulder_width: float = 360.0
    waist_half_width: float = 143.0
    chest_half_width: float = 157.0
    torso_depth_ratio: float = 0.73
    shoulder_radius: float = 56.0
    upper_arm_radius_top: float = 54.0
    upper_arm_radius_bottom: float = 44.0
    forearm_radius_top: float = 43.0
    forearm_radius_bottom: float = 30.0
    hand_half_length: float = 84.0
    hand_half_width: float = 43.0
    hand_half_thickness: float = 24.0
    hand_length: float = 80.0
    head_radii: tuple[float, float, float] = (104.0, 86.0, 116.0)
    """Head ellipsoid semi-axes (forward, left, up)."""
    neck_radius: float = 47.0
    hip_width: float = 200.0
    thigh_radius_top: float = 80.0
    thigh_radius_bottom: float = 58.0
    shin_radius_top: float = 56.0
    shin_radius_bottom: float = 42.0
    thigh_length: float = 430.0
    shin_length: float = 420.0

    @staticmethod
    def from_subject(subject=None) -> "BodyShape":
        """From a SubjectMeasurements (or a dict of its keys; None: defaults)."""
        g = (lambda k, dflt: float(subject.get(k, dflt))) if isinstance(subject, dict) else \
            (lambda k, dflt: float(getattr(subject, k, dflt)))
        tr = g("torso_radius", 150.0)
        td = g("torso_depth_radius", 105.0)
        ua = g("upper_arm_radius", 50.0)
        fa = g("forearm_radius", 40.0)
        hr = g("hand_radius", 45.0)
        head = g("head_radius", 105.0)
        hl = g("hand_length", 80.0)
        return BodyShape(
            torso_length=g("torso_length", 480.0), shoulder_width=g("shoulder_width", 360.0),
            waist_half_width=0.95 * tr, chest_half_width=1.05 * tr,
            torso_depth_ratio=1.06 * td / tr, shoulder_radius=1.12 * ua,
            upper_arm_radius_top=1.08 * ua, upper_arm_radius_bottom=1.05 * fa * 1.05,
            forearm_radius_top=1.07 * fa, forearm_radius_bottom=0.75 * fa,
            hand_half_length=1.05 * hl, hand_half_width=0.95 * hr, hand_half_thickness=0.55 * hr,
            hand_length=hl,
            head_radii=(0.99 * head, 0.82 * head, 1.1 * head), neck_radius=0.45 * head,
            hip_width=g("hip_width", 200.0),
            thigh_radius_top=0.95 * g("thigh_radius", 75.0), thigh_radius_bottom=1.05 * g("shin_radius", 55.0),
            shin_radius_top=1.02 * g("shin_radius", 55.0), shin_radius_bottom=0.76 * g("shin_radius", 55.0),
            thigh_length=g("thigh_length", 430.0), shin_length=g("shin_length", 420.0),
        )


def _rgb(c) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return c / 255.0 if c.max() > 1.0 else c


@dataclass(frozen=True)
class Appearance:
    """Colours (sRGB 0..255): a solid long-sleeve shirt, skin, hair, dark trousers."""

    shirt_rgb: tuple[int, int, int] = (30, 70, 200)
    skin_rgb: tuple[int, int, int] = (224, 172, 138)
    hair_rgb: tuple[int, int, int] = (58, 40, 27)
    trousers_rgb: tuple[int, int, int] = (46, 46, 54)
    shoes_rgb: tuple[int, int, int] = (28, 26, 26)
    eyes_rgb: tuple[int, int, int] = (70, 48, 40)
    lips_rgb: tuple[int, int, int] = (176, 96, 90)


@dataclass(frozen=True)
class Clothing:
    """How the shirt is cut. The defaults are the long-sleeved, tight shirt of every level
    (the same primitives as without a :class:`Clothing`)."""

    hem_drop: float = 0.06
    """The shirt's hem below the pelvis key point, in torso lengths (pelvis to neck)."""
    skirt_half_width: float = 0.0
    """A loose shirt hanging straight from the waist to the hem: its half width (mm; the depth
    follows ``BodyShape.torso_depth_ratio``); 0: none (a tight shirt)."""
    sleeves: str = "long"
    """``long`` (shirt-coloured down to the wrist) or ``short`` (skin-coloured forearms)."""
    sleeve_cover: float = 1.0
    """Short sleeves: the part of the shoulder-elbow segment the sleeve covers (0..1)."""
    sleeve_flare: float = 1.08
    """Short sleeves: the sleeve's radius at its open end over the upper arm's radius there."""
    bare_arm_ratio: float = 0.9
    """Short sleeves: the bare upper arm's radius over the sleeve's (``BodyShape``'s upper arm)."""
    belly_mm: float = 0.0
    """Forward bulge of the belly beyond the torso's elliptic front (mm; 0: none)."""


def _frame_from(up: np.ndarray, left_hint: np.ndarray, fwd_hint: np.ndarray | None = None) -> np.ndarray:
    """Right-handed body axes ``[3,3]`` (columns forward, left, up) from an up and a left hint."""
    u = normalize(up)
    lft = left_hint - (left_hint @ u) * u
    if np.linalg.norm(lft) < 1e-6:
        lft = np.cross(u, fwd_hint if fwd_hint is not None else np.array([0.0, 0.0, -1.0]))
    lft = normalize(lft)
    f = np.cross(lft, u)
    return np.stack((f, lft, u), axis=1)


def _head_shader(app: Appearance, hairline=(0.06, 0.42, 0.6)):
    """Face vs hair on the head ellipsoid, by the hit's unit-sphere position (fwd, left, up)."""
    skin, hair = _rgb(app.skin_rgb), _rgb(app.hair_rgb)
    eyes, lips = _rgb(app.eyes_rgb), _rgb(app.lips_rgb)
    side, front, back = hairline
    eye_dirs = normalize(np.array([[0.93, 0.34, 0.14], [0.93, -0.34, 0.14]]))
    mouth_dir = normalize(np.array([0.93, 0.0, -0.42]))

    def shade(u):
        uf, ul, uu = u[..., 0], u[..., 1], u[..., 2]
        h = np.where(uf > 0, side + (front - side) * uf, side + back * uf)  # hair above h
        is_hair = uu > h
        alb = np.where(is_hair[..., None], hair, skin)
        un = normalize(u)
        for e in eye_dirs:
            alb = np.where((un @ e > 0.9955)[..., None] & ~is_hair[..., None], eyes, alb)
        m = un - (un @ mouth_dir)[..., None] * mouth_dir
        mouth = (un @ mouth_dir > 0.97) & (np.abs(m[..., 2]) < 0.05)
        alb = np.where(mouth[..., None], lips, alb)
        part = np.where(is_hair, PART["hair"], PART["face"])
        return alb, part

    return shade


def body_primitives(keypoints_mm, shape: BodyShape | None = None, appearance: Appearance | None = None,
                    head_axes=None, world_down=(0.0, 1.0, 0.0), clothing: Clothing | None = None) -> list:
    """The renderer's body for one frame.

    Args:
        keypoints_mm: ``[11, 3]`` or ``[17, 3]`` key points in the world frame
            (order :data:`~torchmocap.synth.keypoints.ALL_KEYPOINTS`). Without leg key points,
            legs hang straight down along ``world_down`` from hip points beside the pelvis.
        shape: the renderer's body dimensions (default :class:`BodyShape`).
        appearance: colours.
        head_axes: ``[3, 3]`` head orientation (columns forward, left, up in the world); when
            None it follows the torso, with up along neck -> head.
        world_down: unit "down" of the room in the world frame (for legs without key points).
        clothing: the shirt's cut (default :class:`Clothing`: long sleeves, tight).
    Returns:
        list of :class:`RoundCone` / :class:`Ellipsoid`.
    """
    s = shape or BodyShape()
    app = appearance or Appearance()
    cl = clothing or Clothing()
    k = np.asarray(keypoints_mm, dtype=np.float64)
    P, N, Hc = k[_KP["pelvis"]], k[_KP["neck"]], k[_KP["head"]]
    LS, RS = k[_KP["left_shoulder"]], k[_KP["right_shoulder"]]
    F = _frame_from(N - P, LS - RS)
    f, lft, u = F[:, 0], F[:, 1], F[:, 2]
    L = float(np.linalg.norm(N - P))
    shirt, skin = _rgb(app.shirt_rgb), _rgb(app.skin_rgb)
    trousers, shoes = _rgb(app.trousers_rgb), _rgb(app.shoes_rgb)
    # elliptic warp: world offset -> (left, forward * ratio^-1, up) coordinates (torso frame)
    warp = np.diag([1.0, 1.0 / s.torso_depth_ratio, 1.0]) @ np.stack((lft, f, u))
    prims: list = []
    hem = (u, float(u @ P) - cl.hem_drop * L)
    prims.append(RoundCone(P + 0.10 * L * u, N - 0.21 * L * u, s.waist_half_width, s.chest_half_width,
                           PART["torso"], shirt, warp=warp, clip=hem))
    if cl.skirt_half_width > 0:  # a loose shirt hangs straight down to its hem
        prims.append(RoundCone(P + 0.12 * L * u, P - cl.hem_drop * L * u, cl.skirt_half_width,
                               1.02 * cl.skirt_half_width, PART["torso"], shirt, warp=warp, clip=hem))
    if cl.belly_mm > 0:
        depth = s.torso_depth_ratio * s.waist_half_width
        prims.append(Ellipsoid(P + 0.32 * L * u + (0.1 * depth + cl.belly_mm) * f, np.stack((f, lft, u), 1),
                               np.array([0.9 * depth, 0.92 * s.waist_half_width, 0.3 * L]), PART["torso"], shirt))
    for side in ("left", "right"):
        S = k[_KP[f"{side}_shoulder"]]
        E, Wr, Hd = k[_KP[f"{side}_elbow"]], k[_KP[f"{side}_wrist"]], k[_KP[f"{side}_hand"]]
        # shoulder girdle: from the shoulder toward the sternum, a little lower and flattened
        prims.append(RoundCone(S - 0.03 * L * u, N + 0.0 * L * u - 0.02 * L * f, s.shoulder_radius, 0.78 * s.shoulder_radius,
                               PART["torso"], shirt, warp=np.diag([1.0, 1.0 / 0.85, 1.0]) @ np.stack((lft, f, u))))
        if cl.sleeves == "short":
            prims += _short_sleeve(S, E, Wr, s, cl, side, shirt, skin)
        else:
            prims.append(RoundCone(S, E, s.upper_arm_radius_top, s.upper_arm_radius_bottom,
                                   PART[f"{side}_upper_arm"], shirt))
            prims.append(RoundCone(E, Wr, s.forearm_radius_top, s.forearm_radius_bottom,
                                   PART[f"{side}_forearm"], shirt))
        ax = Hd - Wr
        if np.linalg.norm(ax) < 1e-6:
            ax = Wr - E
        ax = normalize(ax)
        # palm faces the body's side: thickness axis = torso left, made orthogonal to the hand
        thick = lft - (lft @ ax) * ax
        if np.linalg.norm(thick) < 0.2:
            thick = f - (f @ ax) * ax
        thick = normalize(thick)
        wide = np.cross(ax, thick)
        centre = Wr + ax * (0.97 * s.hand_length)
        prims.append(Ellipsoid(centre, np.stack((ax, wide, thick), 1),
                               np.array([s.hand_half_length, s.hand_half_width, s.hand_half_thickness]),
                               PART[f"{side}_hand"], skin))
    # neck and head
    if head_axes is None:
        HA = _frame_from(Hc - N, LS - RS)
    else:
        HA = np.asarray(head_axes, dtype=np.float64)
    hf, hu = HA[:, 0], HA[:, 2]
    rf, rl, ru = s.head_radii
    prims.append(RoundCone(N - 0.04 * L * u, Hc - 0.55 * ru * hu - 0.15 * rf * hf, s.neck_radius * 1.05,
                           s.neck_radius, PART["neck"], skin))
    head_c = Hc - 0.04 * rf * hf + 0.02 * ru * hu
    prims.append(Ellipsoid(head_c, HA, np.array([rf, rl, ru]), PART["face"], skin, shader=_head_shader(app)))
    # hair volume: a slightly larger shell, visible only above the hairline
    hairline = (0.10, 0.45, 0.62)

    def hair_keep(uu_, hl=hairline):
        uf, uz = uu_[..., 0], uu_[..., 2]
        h = np.where(uf > 0, hl[0] + (hl[1] - hl[0]) * uf, hl[0] + hl[2] * uf)
        return uz > h

    prims.append(Ellipsoid(head_c + 0.03 * ru * hu - 0.04 * rf * hf, HA, np.array([rf * 1.03, rl * 1.06, ru * 1.03]),
                           PART["hair"], _rgb(app.hair_rgb), keep=hair_keep))
    # trousers: hips and legs
    prims.append(RoundCone(P + 0.08 * L * u, P - 0.13 * L * u, 0.9 * s.waist_half_width, 0.97 * s.waist_half_width,
                           PART["trousers"], trousers, warp=warp))
    down = normalize(np.asarray(world_down, dtype=np.float64))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        if k.shape[0] >= 17:
            hip, knee, ankle = k[_KP[f"{side}_hip"]], k[_KP[f"{side}_knee"]], k[_KP[f"{side}_ankle"]]
        else:
            hip = P + sign * 0.45 * s.hip_width * lft - 0.06 * L * u
            knee = hip + s.thigh_length * down
            ankle = knee + s.shin_length * down
        prims.append(RoundCone(hip, knee, s.thigh_radius_top, s.thigh_radius_bottom, PART["trousers"], trousers))
        prims.append(RoundCone(knee, ankle, s.shin_radius_top, s.shin_radius_bottom, PART["trousers"], trousers))
        fwd_floor = f - (f @ down) * down
        fwd_floor = normalize(fwd_floor) if np.linalg.norm(fwd_floor) > 1e-3 else f
        side_ax = normalize(np.cross(down, fwd_floor))
        prims.append(Ellipsoid(ankle + 0.9 * s.shin_radius_bottom * down + 45.0 * fwd_floor,
                               np.stack((fwd_floor, side_ax, -down), 1), np.array([120.0, 48.0, 40.0]),
                               PART["shoes"], shoes))
    return prims


def _short_sleeve(S, E, Wr, s: BodyShape, cl: Clothing, side: str, shirt, skin) -> list:
    """A short sleeve over a bare upper arm, and a bare forearm: shoulder ``S``, elbow ``E``,
    wrist ``Wr`` ``[3]`` (mm)."""
    ax = normalize(E - S)
    end = S + cl.sleeve_cover * (E - S)
    r_end = s.upper_arm_radius_top + cl.sleeve_cover * (s.upper_arm_radius_bottom - s.upper_arm_radius_top)
    bare = cl.bare_arm_ratio
    return [RoundCone(S, end, s.upper_arm_radius_top, cl.sleeve_flare * r_end, PART[f"{side}_upper_arm"], shirt,
                      clip=(-ax, -float(ax @ end))),
            RoundCone(S, E, bare * s.upper_arm_radius_top, bare * s.upper_arm_radius_bottom,
                      PART[f"{side}_bare_arm"], skin),
            RoundCone(E, Wr, bare * s.forearm_radius_top, bare * s.forearm_radius_bottom, PART[f"{side}_bare_arm"], skin)]
