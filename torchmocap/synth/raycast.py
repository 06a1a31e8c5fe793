"""The synthetic renderer's geometry: camera rays and analytic ray-primitive intersections.

Independent of the tracker's geometry (it does not use ``torchmocap.body.edges`` or the
tracker's body primitives). Conventions (``docs/conventions.md``): the world frame is the rig's
frame at rest (for a static rig: the left camera frame); camera frames are OpenCV's (x right,
y down, z forward), ``X_cam = R_cam_world @ X_world + t_cam_world``; millimetres, pixels,
radians; pixel (u, v) = (column, row), pixel centres at integers.

All analytic ray intersections, numpy float64, vectorised over pixels and cameras:

- :func:`camera_rays`: one unit ray per (sub)pixel, from the camera's distortion model.
- :class:`RoundCone`: the convex hull of two spheres (a tapered capsule), optionally seen
  through a linear warp (elliptic cross sections: the torso) and clipped by a plane.
- :class:`Ellipsoid`: head, hair, hands, shoes, distractors.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

__all__ = ["CameraModel", "camera_rays", "rig_cameras", "normalize", "RoundCone", "Ellipsoid"]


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

def normalize(v: np.ndarray) -> np.ndarray:
    """``v [..., 3]`` over its length (at least 1e-12); zero vectors stay zero."""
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
    return normalize(np.where(body[..., None], n_body, n_cap))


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
            n = normalize(_round_cone_normal((p - a) @ W.T, W @ (np.asarray(self.b, float) - a), self.ra, self.rb) @ W)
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
        n = normalize(u @ M)
        if self.shader is not None:
            alb, part = self.shader(u)
            return n, alb, part
        return n, self.albedo, self.part
