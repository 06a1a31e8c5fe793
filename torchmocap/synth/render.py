"""An independent stereo ray caster for the synthetic scenes (DESIGN.md §6).

This module shares NO geometry with the tracker: it does not use ``torchmocap.body.edges``
or the tracker's body primitives. It builds its own rounded, tapered body from the 11 (or 17)
camera-frame key points and casts one ray per pixel of both cameras.

Conventions (DESIGN.md §3):
- World frame: the rig's frame at rest (for a static rig: the left camera frame). Camera frame
  is OpenCV's (x right, y down, z forward); ``X_cam = R_cam_world @ X_world + t_cam_world``.
- Millimetres, pixels, radians. Pixel (u, v) = (column, row); pixel centres at integers.
- Key point order: :data:`KEYPOINT_NAMES` (the tracker's joint order, DESIGN.md §5).
- Body axes: forward (toward the camera at rest), the subject's own left, up.

Geometry (all analytic ray intersections, numpy float64, vectorised over pixels and cameras):
- :class:`RoundCone`: the convex hull of two spheres (a tapered capsule), optionally seen
  through a linear warp (elliptic cross sections: the torso) and clipped by a plane.
- :class:`Ellipsoid`: head, hair, hands, shoes, distractors.
- :class:`Backdrop`: a textured back wall plane ``z = wall_z_mm`` and a floor plane
  ``y = floor_y_mm`` in the world frame, so both cameras see consistent parallax.

Each primitive only visits the rays of a pixel rectangle that bounds it in both cameras (found
from the per-pixel undistorted ray slopes, so lens distortion cannot make the bound too small).
Occlusion is by the nearest hit; shading is Lambert plus ambient.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "KEYPOINT_NAMES", "PART_NAMES", "SKIN_PARTS", "SHIRT_PARTS",
    "CameraModel", "camera_rays", "rig_cameras",
    "RoundCone", "Ellipsoid", "Backdrop", "Lighting", "BodyShape", "Appearance",
    "body_primitives", "StereoRenderer", "RenderResult",
]

KEYPOINT_NAMES = ("pelvis", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
                  "right_shoulder", "right_elbow", "right_wrist", "right_hand",
                  "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
_KP = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

PART_NAMES = ("torso", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
              "face", "hair", "neck", "left_hand", "right_hand", "trousers", "shoes",
              "skin_distractor", "shirt_distractor", "other_distractor")
PART = {n: i for i, n in enumerate(PART_NAMES)}
SHIRT_PARTS = tuple(PART[n] for n in ("torso", "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm"))
SKIN_PARTS = tuple(PART[n] for n in ("face", "neck", "left_hand", "right_hand"))


# ---------------------------------------------------------------------------------------------
# Cameras and rays

@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera (numpy): ``K [3,3]``, OpenCV ``dist [8]``, image size (px)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    @staticmethod
    def from_pinhole(cam) -> "CameraModel":
        """From a :class:`torchmocap.geometry.camera.PinholeCamera` (intrinsics only)."""
        K = cam.K.detach().cpu().double().numpy().copy()
        dist = np.zeros(8)
        d = cam.dist.detach().cpu().double().numpy().ravel()
        dist[: d.size] = d
        return CameraModel(K, dist, int(cam.width), int(cam.height))


def _pose(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
    return T


def rig_cameras(rig) -> tuple[list[CameraModel], np.ndarray]:
    """A :class:`torchmocap.geometry.camera.StereoRig` -> (camera models, ``T_cam_world [2,4,4]``)."""
    cams, poses = [], []
    for cam in rig.cameras:
        cams.append(CameraModel.from_pinhole(cam))
        poses.append(_pose(cam.R_cam_world.detach().cpu().double().numpy(),
                           cam.t_cam_world_mm.detach().cpu().double().numpy()))
    return cams, np.stack(poses)


def camera_rays(cam: CameraModel, supersample: int = 1) -> np.ndarray:
    """Unit ray directions in the camera frame for every (sub)pixel: ``[H*s, W*s, 3]`` float64.

    Rays come from undistorting the pixel positions with OpenCV's iterative inverse of the
    distortion model (many iterations, so the round trip is exact to ~1e-6 px for mild lenses).
    Sub-pixel sample ``i`` of pixel ``u`` sits at ``u + (i + 0.5) / s - 0.5``.
    """
    import cv2

    s = int(supersample)
    us = (np.arange(cam.width * s) + 0.5) / s - 0.5
    vs = (np.arange(cam.height * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(us, vs)
    pts = np.stack((uu, vv), -1).reshape(-1, 1, 2).astype(np.float64)
    if np.any(cam.dist != 0):
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-10)
        xy = cv2.undistortPoints(pts, cam.K, cam.dist, None, None, None, crit).reshape(-1, 2)
    else:
        Kinv = np.linalg.inv(cam.K)
        xy = (np.concatenate((pts.reshape(-1, 2), np.ones((pts.shape[0], 1))), 1) @ Kinv.T)[:, :2]
    d = np.concatenate((xy, np.ones((xy.shape[0], 1))), 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d.reshape(cam.height * s, cam.width * s, 3)


# ---------------------------------------------------------------------------------------------
# Primitives

def _normalize(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.maximum(n, 1e-12)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...k,...k->...", a, b)


def _dot_rays(d: np.ndarray, o: np.ndarray) -> np.ndarray:
    """``d [..., 3] . o`` for per-camera vectors ``o [C, 1, 1, 3]`` (or one ``[3]``), by matmul."""
    o = np.asarray(o)
    if o.ndim == 1:
        return d @ o
    if o.ndim == 4 and d.ndim == 4 and o.shape[1:3] == (1, 1):
        return (d @ o.reshape(o.shape[0], 1, 3, 1))[..., 0]
    return _dot(d, o)


def _round_cone_t(o, d, pb, ra, rb):
    """Ray distance of the first hit of rays with the round cone from the ORIGIN to ``pb``.

    The round cone is the convex hull of the spheres (0, ra) and (pb, rb) (equivalently the
    union of the spheres with linearly interpolated centre and radius). Analytic: the lateral
    cone surface, else the nearer of the two end spheres.
    Args:
        o: ``[..., 3]`` ray origins (``[C, 1, 1, 3]`` per camera, or ``[3]``), d: ``[..., 3]``
            unit directions.
    Returns:
        ``t [...]`` (inf on a miss or behind the origin).
    """
    ba = pb
    ob = o - pb
    rr = ra - rb
    m0 = float(ba @ ba)
    m1 = o @ ba
    m2 = d @ ba
    m3 = _dot_rays(d, o)
    m5 = _dot(o, o)
    m6 = _dot_rays(d, ob)
    m7 = _dot(ob, ob)
    d2 = m0 - rr * rr
    k2 = d2 - m2 * m2
    k1 = d2 * m3 - m1 * m2 + m2 * rr * ra
    k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra
    h = k1 * k1 - k0 * k2
    with np.errstate(invalid="ignore", divide="ignore"):
        t_body = (-np.sqrt(np.maximum(h, 0.0)) - k1) / k2
        y = m1 - ra * rr + t_body * m2
        body = (h >= 0) & (y > 0) & (y < d2) & (k2 > 1e-12)
        h1 = m3 * m3 - m5 + ra * ra
        h2 = m6 * m6 - m7 + rb * rb
        t1 = np.where(h1 > 0, -m3 - np.sqrt(np.maximum(h1, 0)), np.inf)
        t2 = np.where(h2 > 0, -m6 - np.sqrt(np.maximum(h2, 0)), np.inf)
    t = np.where(body, t_body, np.minimum(t1, t2))
    return np.where(t > 0, t, np.inf)


def _round_cone_normal(p, pb, ra, rb):
    """Outward unit normals ``[..., 3]`` at surface points ``p`` of the round cone (0, pb)."""
    rr = ra - rb
    d2 = float(pb @ pb) - rr * rr
    y = p @ pb - ra * rr
    n_body = d2 * p - pb * y[..., None]
    n_cap = np.where((y >= d2)[..., None], p - pb, p)
    body = (y > 0) & (y < d2)
    return _normalize(np.where(body[..., None], n_body, n_cap))


class _Primitive:
    """Shared interface: ``hit_distance(o, d) -> t``, ``surface(p) -> (n, albedo, part)``."""

    shader = None

    def intersect(self, o, d):
        """Convenience (tests): ``(t [...], n [..., 3], albedo [..., 3], part [...])``; n, albedo
        and part are only meaningful where t is finite."""
        t = self.hit_distance(o, d)
        p = o + np.where(np.isfinite(t), t, 0.0)[..., None] * d
        n, alb, part = self.surface(p)
        return t, n, np.broadcast_to(alb, p.shape), np.broadcast_to(part, t.shape)


@dataclass
class RoundCone(_Primitive):
    """A tapered capsule from ``a`` (radius ``ra``) to ``b`` (radius ``rb``), world frame, mm.

    ``warp`` [3,3] (optional) maps world offsets from ``a`` into a space where the shape is a
    plain round cone from 0 to ``warp @ (b - a)``: an anisotropic scale gives elliptic cross
    sections. ``clip = (n, c)`` keeps only surface points with ``n . p >= c``.
    """

    a: np.ndarray
    b: np.ndarray
    ra: float
    rb: float
    part: int
    albedo: np.ndarray
    warp: np.ndarray | None = None
    clip: tuple[np.ndarray, float] | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        r = max(self.ra, self.rb)
        if self.warp is not None:  # bound by the largest stretch of the inverse warp
            r *= max(1.0, 1.0 / np.linalg.svd(self.warp, compute_uv=False).min())
        return np.minimum(a - r, b - r), np.maximum(a + r, b + r)

    def hit_distance(self, o, d):
        a = np.asarray(self.a, float)
        if self.warp is None:
            t = _round_cone_t(o - a, d, np.asarray(self.b, float) - a, self.ra, self.rb)
        else:
            W = self.warp
            dq = d @ W.T
            L = np.linalg.norm(dq, axis=-1)
            t = _round_cone_t((o - a) @ W.T, dq / L[..., None], W @ (np.asarray(self.b, float) - a),
                              self.ra, self.rb) / L
        if self.clip is not None:
            cn, c = np.asarray(self.clip[0], float), float(self.clip[1])
            with np.errstate(invalid="ignore"):
                side = o @ cn + np.where(np.isfinite(t), t, 0.0) * (d @ cn)
            t = np.where(side >= c, t, np.inf)
        return t

    def surface(self, p):
        a = np.asarray(self.a, float)
        if self.warp is None:
            n = _round_cone_normal(p - a, np.asarray(self.b, float) - a, self.ra, self.rb)
        else:
            W = self.warp
            n = _normalize(_round_cone_normal((p - a) @ W.T, W @ (np.asarray(self.b, float) - a), self.ra, self.rb) @ W)
        return n, self.albedo, self.part


@dataclass
class Ellipsoid(_Primitive):
    """An ellipsoid: ``center`` [3], ``axes`` [3,3] (columns: unit local axes in the world),
    semi-axes ``radii`` [3] (mm).

    ``shader(u) -> (albedo [...,3], part [...])`` (optional) colours a hit by its position
    ``u`` on the unit sphere of the local frame (e.g. hair vs face); ``keep(u) -> bool [...]``
    (optional) discards hits (rays go on to what lies behind).
    """

    center: np.ndarray
    axes: np.ndarray
    radii: np.ndarray
    part: int
    albedo: np.ndarray
    shader: Callable | None = None
    keep: Callable | None = None

    def bounds(self):
        c = np.asarray(self.center, float)
        ext = np.abs(np.asarray(self.axes, float)) @ np.asarray(self.radii, float)
        return c - ext, c + ext

    def _M(self):
        return (np.asarray(self.axes, float) / np.asarray(self.radii, float)).T  # local = M (p - c)

    def hit_distance(self, o, d):
        M = self._M()
        ol = (o - np.asarray(self.center, float)) @ M.T
        dl = d @ M.T
        A = _dot(dl, dl)
        B = _dot_rays(dl, ol)
        Cc = _dot(ol, ol) - 1.0
        disc = B * B - A * Cc
        with np.errstate(invalid="ignore"):
            t = (-B - np.sqrt(np.maximum(disc, 0.0))) / A
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        if self.keep is not None:
            u = ol + np.where(np.isfinite(t), t, 0.0)[..., None] * dl
            t = np.where(self.keep(u), t, np.inf)
        return t

    def surface(self, p):
        M = self._M()
        u = (p - np.asarray(self.center, float)) @ M.T
        n = _normalize(u @ M)
        if self.shader is not None:
            alb, part = self.shader(u)
            return n, alb, part
        return n, self.albedo, self.part


# ---------------------------------------------------------------------------------------------
# Background

@dataclass
class Backdrop:
    """Back wall ``z = wall_z_mm`` and optional floor ``y = floor_y_mm`` (world frame, mm).

    Textures are RGB uint8 images; texel (0, 0) centre sits at ``*_origin_mm`` and each texel
    is ``*_mm_per_texel`` wide. The wall texture is indexed by (x, y), the floor's by (x, z).
    A missing texture means the flat colour ``*_rgb`` (0..1).
    """

    wall_z_mm: float = 4500.0
    wall_rgb: tuple[float, float, float] = (0.80, 0.80, 0.80)
    wall_texture: np.ndarray | None = None
    wall_origin_mm: tuple[float, float] = (0.0, 0.0)
    wall_mm_per_texel: float = 5.0
    floor_y_mm: float | None = None
    floor_rgb: tuple[float, float, float] = (0.74, 0.74, 0.74)
    floor_texture: np.ndarray | None = None
    floor_origin_mm: tuple[float, float] = (0.0, 0.0)
    floor_mm_per_texel: float = 5.0

    def sample(self, o: np.ndarray, d: np.ndarray):
        """Rays ``o [C,3]``, ``d [C,H,W,3]`` -> (albedo [C,H,W,3] float32 0..1, normal kind
        [C,H,W] (0 wall, 1 floor), ray distance [C,H,W])."""
        import cv2

        C, H, W, _ = d.shape
        albedo = np.empty((C, H, W, 3), np.float32)
        kind = np.zeros((C, H, W), np.int8)
        dist = np.empty((C, H, W), np.float64)
        for c in range(C):
            ox, oy, oz = (float(v) for v in o[c])
            dx, dy, dz = d[c, ..., 0], d[c, ..., 1], d[c, ..., 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_wall = (self.wall_z_mm - oz) / dz
            t_wall[~(t_wall > 0)] = 1e9
            albedo[c] = self._lookup(self.wall_texture, self.wall_rgb, ox + t_wall * dx, oy + t_wall * dy,
                                     self.wall_origin_mm, self.wall_mm_per_texel)
            dist[c] = t_wall
            if self.floor_y_mm is None:
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                t_floor = (self.floor_y_mm - oy) / dy
            floor = (dy > 1e-9) & (t_floor > 0) & (t_floor < t_wall)
            if floor.any():
                rows = np.nonzero(floor.any(axis=1))[0]
                r0, r1 = int(rows[0]), int(rows[-1]) + 1  # the floor is seen in these rows
                tf = np.where(floor[r0:r1], t_floor[r0:r1], 0.0)
                fa = self._lookup(self.floor_texture, self.floor_rgb, ox + tf * dx[r0:r1], oz + tf * dz[r0:r1],
                                  self.floor_origin_mm, self.floor_mm_per_texel)
                m = floor[r0:r1]
                albedo[c, r0:r1][m] = fa[m]
                kind[c, r0:r1][m] = 1
                dist[c, r0:r1][m] = tf[m]
        return albedo, kind, dist

    @staticmethod
    def _lookup(tex, rgb, x, y, origin, mm_per_texel):
        import cv2

        if tex is None:
            return np.broadcast_to(np.asarray(rgb, np.float32), x.shape + (3,))
        s = 1.0 / mm_per_texel
        mu = ((x - origin[0]) * s).astype(np.float32)
        mv = ((y - origin[1]) * s).astype(np.float32)
        out = cv2.remap(tex, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        return out.astype(np.float32) * np.float32(1.0 / 255.0)


@dataclass(frozen=True)
class Lighting:
    """Lambert + ambient: ``rgb = albedo * color * (ambient + diffuse * max(0, n . l))``.

    ``direction`` points from the surfaces toward the light (world frame; need not be unit).
    """

    direction: tuple[float, float, float] = (-0.35, -0.55, -0.75)
    ambient: float = 0.45
    diffuse: float = 0.65
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


# ---------------------------------------------------------------------------------------------
# The body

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


def _frame_from(up: np.ndarray, left_hint: np.ndarray, fwd_hint: np.ndarray | None = None) -> np.ndarray:
    """Right-handed body axes ``[3,3]`` (columns forward, left, up) from an up and a left hint."""
    u = _normalize(up)
    lft = left_hint - (left_hint @ u) * u
    if np.linalg.norm(lft) < 1e-6:
        lft = np.cross(u, fwd_hint if fwd_hint is not None else np.array([0.0, 0.0, -1.0]))
    lft = _normalize(lft)
    f = np.cross(lft, u)
    return np.stack((f, lft, u), axis=1)


def _head_shader(app: Appearance, hairline=(0.06, 0.42, 0.6)):
    """Face vs hair on the head ellipsoid, by the hit's unit-sphere position (fwd, left, up)."""
    skin, hair = _rgb(app.skin_rgb), _rgb(app.hair_rgb)
    eyes, lips = _rgb(app.eyes_rgb), _rgb(app.lips_rgb)
    side, front, back = hairline
    eye_dirs = _normalize(np.array([[0.93, 0.34, 0.14], [0.93, -0.34, 0.14]]))
    mouth_dir = _normalize(np.array([0.93, 0.0, -0.42]))

    def shade(u):
        uf, ul, uu = u[..., 0], u[..., 1], u[..., 2]
        h = np.where(uf > 0, side + (front - side) * uf, side + back * uf)  # hair above h
        is_hair = uu > h
        alb = np.where(is_hair[..., None], hair, skin)
        un = _normalize(u)
        for e in eye_dirs:
            alb = np.where((un @ e > 0.9955)[..., None] & ~is_hair[..., None], eyes, alb)
        m = un - (un @ mouth_dir)[..., None] * mouth_dir
        mouth = (un @ mouth_dir > 0.97) & (np.abs(m[..., 2]) < 0.05)
        alb = np.where(mouth[..., None], lips, alb)
        part = np.where(is_hair, PART["hair"], PART["face"])
        return alb, part

    return shade


def body_primitives(keypoints_mm, shape: BodyShape | None = None, appearance: Appearance | None = None,
                    head_axes=None, world_down=(0.0, 1.0, 0.0)) -> list:
    """The renderer's body for one frame.

    Args:
        keypoints_mm: ``[11, 3]`` or ``[17, 3]`` key points in the world frame
            (order :data:`KEYPOINT_NAMES`). Without leg key points, legs hang straight down
            along ``world_down`` from hip points beside the pelvis.
        shape: the renderer's body dimensions (default :class:`BodyShape`).
        appearance: colours.
        head_axes: ``[3, 3]`` head orientation (columns forward, left, up in the world); when
            None it follows the torso, with up along neck -> head.
        world_down: unit "down" of the room in the world frame (for legs without key points).
    Returns:
        list of :class:`RoundCone` / :class:`Ellipsoid`.
    """
    s = shape or BodyShape()
    app = appearance or Appearance()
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
    hem = (u, float(u @ P) - 0.06 * L)
    prims.append(RoundCone(P + 0.10 * L * u, N - 0.21 * L * u, s.waist_half_width, s.chest_half_width,
                           PART["torso"], shirt, warp=warp, clip=hem))
    for side in ("left", "right"):
        S = k[_KP[f"{side}_shoulder"]]
        E, Wr, Hd = k[_KP[f"{side}_elbow"]], k[_KP[f"{side}_wrist"]], k[_KP[f"{side}_hand"]]
        # shoulder girdle: from the shoulder toward the sternum, a little lower and flattened
        prims.append(RoundCone(S - 0.03 * L * u, N + 0.0 * L * u - 0.02 * L * f, s.shoulder_radius, 0.78 * s.shoulder_radius,
                               PART["torso"], shirt, warp=np.diag([1.0, 1.0 / 0.85, 1.0]) @ np.stack((lft, f, u))))
        prims.append(RoundCone(S, E, s.upper_arm_radius_top, s.upper_arm_radius_bottom,
                               PART[f"{side}_upper_arm"], shirt))
        prims.append(RoundCone(E, Wr, s.forearm_radius_top, s.forearm_radius_bottom,
                               PART[f"{side}_forearm"], shirt))
        ax = Hd - Wr
        if np.linalg.norm(ax) < 1e-6:
            ax = Wr - E
        ax = _normalize(ax)
        # palm faces the body's side: thickness axis = torso left, made orthogonal to the hand
        thick = lft - (lft @ ax) * ax
        if np.linalg.norm(thick) < 0.2:
            thick = f - (f @ ax) * ax
        thick = _normalize(thick)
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
    down = _normalize(np.asarray(world_down, dtype=np.float64))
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
        fwd_floor = _normalize(fwd_floor) if np.linalg.norm(fwd_floor) > 1e-3 else f
        side_ax = _normalize(np.cross(down, fwd_floor))
        prims.append(Ellipsoid(ankle + 0.9 * s.shin_radius_bottom * down + 45.0 * fwd_floor,
                               np.stack((fwd_floor, side_ax, -down), 1), np.array([120.0, 48.0, 40.0]),
                               PART["shoes"], shoes))
    return prims


# ---------------------------------------------------------------------------------------------
# The renderer

@dataclass
class RenderResult:
    """One rendered stereo frame.

    Attributes:
        rgb: ``[C, H, W, 3]`` float32 linear-ish sRGB in 0..255 (not yet clipped or quantised).
        depth_mm: ``[C, H, W]`` z of the nearest surface in each camera's frame (wall included).
        part: ``[C, H, W]`` int16 index into :data:`PART_NAMES`, -1 for wall/floor.
    """

    rgb: np.ndarray
    depth_mm: np.ndarray
    part: np.ndarray


class StereoRenderer:
    """Ray casts primitives in front of a :class:`Backdrop` for C calibrated cameras.

    Args:
        cameras: intrinsics of each camera (all the same image size).
        backdrop: wall/floor; default a flat light grey wall.
        supersample: rays per pixel along each axis (1: one ray through each pixel centre);
            samples are box-averaged into the output pixel.
    """

    def __init__(self, cameras: Sequence[CameraModel], backdrop: Backdrop | None = None, supersample: int = 1):
        self.cameras = list(cameras)
        self.backdrop = backdrop or Backdrop()
        self.ss = int(supersample)
        self.rays_cam = np.stack([camera_rays(c, self.ss) for c in self.cameras])  # [C,H,W,3]
        slope_x = self.rays_cam[..., 0] / self.rays_cam[..., 2]
        slope_y = self.rays_cam[..., 1] / self.rays_cam[..., 2]
        # per column / row extreme slopes, to turn a 3D box into a conservative pixel range
        self._col_lo, self._col_hi = slope_x.min(1), slope_x.max(1)  # [C, W]
        self._row_lo, self._row_hi = slope_y.min(2), slope_y.max(2)  # [C, H]
        self._cache_key = None
        self._cache = None
        self._bg_shaded_key = None
        self._bg_shaded = None

    @property
    def size(self) -> tuple[int, int]:
        return self.cameras[0].width, self.cameras[0].height

    def _world_rays(self, T_cam_world: np.ndarray):
        key = T_cam_world.tobytes()
        if key != self._cache_key:
            R = T_cam_world[:, :3, :3]
            t = T_cam_world[:, :3, 3]
            o = -np.einsum("cji,cj->ci", R, t)  # centres: -R^T t
            d = np.stack([self.rays_cam[c] @ R[c] for c in range(R.shape[0])])  # R^T d
            bg = self.backdrop.sample(o, d)
            self._cache_key, self._cache = key, (o, d, bg)
        return self._cache

    def _pixel_rect(self, lo, hi, T_cam_world):
        """Union over cameras of the pixel rectangles that can see the box [lo, hi] (world)."""
        corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T  # [8,3]
        Hs, Ws = self.rays_cam.shape[1:3]
        x0, x1, y0, y1 = Ws, 0, Hs, 0
        for c in range(len(self.cameras)):
            Xc = corners @ T_cam_world[c, :3, :3].T + T_cam_world[c, :3, 3]
            if np.any(Xc[:, 2] < 1.0):
                return 0, Ws, 0, Hs
            sx, sy = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
            cols = np.nonzero((self._col_hi[c] >= sx.min()) & (self._col_lo[c] <= sx.max()))[0]
            rows = np.nonzero((self._row_hi[c] >= sy.min()) & (self._row_lo[c] <= sy.max()))[0]
            if cols.size == 0 or rows.size == 0:
                continue
            x0, x1 = min(x0, cols[0]), max(x1, cols[-1] + 1)
            y0, y1 = min(y0, rows[0]), max(y1, rows[-1] + 1)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, x1, y0, y1

    def render(self, primitives: Sequence, T_cam_world, lighting: Lighting | None = None) -> RenderResult:
        """Render one frame.

        Args:
            primitives: :class:`RoundCone` / :class:`Ellipsoid` in the world frame.
            T_cam_world: ``[C, 4, 4]`` pose of each camera (world -> camera).
            lighting: :class:`Lighting` (default one).
        Returns:
            :class:`RenderResult` at the output resolution.
        """
        light = lighting or Lighting()
        T = np.asarray(T_cam_world, dtype=np.float64)
        o, d, (bg_albedo, bg_floor, bg_t) = self._world_rays(T)
        C, Hs, Ws, _ = d.shape
        l = _normalize(np.asarray(light.direction, dtype=np.float64)).astype(np.float32)
        tint = np.asarray(light.color, np.float32) * 255.0
        bg_key = (l.tobytes(), float(light.ambient), float(light.diffuse), tint.tobytes())
        if self._bg_shaded_key != (self._cache_key, bg_key):
            n_bg = np.where(bg_floor[..., None] == 1, np.float32([0, -1, 0]), np.float32([0, 0, -1]))
            shade = light.ambient + light.diffuse * np.maximum(n_bg @ l, 0.0)
            self._bg_shaded = (bg_albedo * shade[..., None] * tint).astype(np.float32)
            self._bg_shaded_key = (self._cache_key, bg_key)
        # pixel rectangles of every primitive, and their union: only that region is shaded
        rects = []
        for prim in primitives:
            lo, hi = prim.bounds()
            rect = self._pixel_rect(lo, hi, T)
            if rect is not None:
                rects.append((prim, rect))
        rgb = self._bg_shaded.copy()
        tbuf = bg_t.copy()
        part = np.full((C, Hs, Ws), -1, np.int16)
        if rects:
            normal = np.empty((C, Hs, Ws, 3), np.float32)  # valid where hit
            albedo = np.empty((C, Hs, Ws, 3), np.float32)
            hit = np.zeros((C, Hs, Ws), bool)
            oc = o[:, None, None, :]
            for prim, (x0, x1, y0, y1) in rects:
                ds = d[:, y0:y1, x0:x1]
                t = prim.hit_distance(oc, ds)
                tb = tbuf[:, y0:y1, x0:x1]
                better = t < tb
                if not better.any():
                    continue
                idx = np.nonzero(better)
                win = (slice(None), slice(y0, y1), slice(x0, x1))
                ts = t[idx]
                tb[idx] = ts
                p = o[idx[0]] + ts[:, None] * ds[idx]
                n, alb, prt = prim.surface(p)
                normal[win][idx] = n
                albedo[win][idx] = alb
                part[win][idx] = prt
                hit[win][idx] = True
            hi = np.nonzero(hit)
            shade = light.ambient + light.diffuse * np.maximum(normal[hi] @ l, 0.0)
            rgb[hi] = albedo[hi] * shade[:, None] * tint
        depth = tbuf * self.rays_cam[..., 2]  # ray distance -> camera z (float64)
        if self.ss > 1:
            s = self.ss
            H, W = Hs // s, Ws // s
            rgb = rgb.reshape(C, H, s, W, s, 3).mean(axis=(2, 4))
            depth = depth[:, s // 2::s, s // 2::s]
            part = part[:, s // 2::s, s // 2::s]
        return RenderResult(rgb.astype(np.float32), depth, part)
