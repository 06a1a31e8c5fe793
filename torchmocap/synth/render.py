"""An independent stereo ray caster for the synthetic scenes: backdrop, lighting, renderer.

It shares NO geometry with the tracker: it does not use ``torchmocap.body.edges`` or the
tracker's body primitives. Its primitives (:mod:`torchmocap.synth.raycast`) make the body of
:mod:`torchmocap.synth.avatar`; :class:`StereoRenderer` casts one ray per (sub)pixel of every
camera against them and a :class:`Backdrop`: a textured back wall plane ``z = wall_z_mm`` and a
floor plane ``y = floor_y_mm`` in the world frame, so both cameras see consistent parallax.

Each primitive only visits the rays of a pixel rectangle that bounds it in both cameras (found
from the per-pixel undistorted ray slopes, so lens distortion cannot make the bound too small).
Occlusion is by the nearest hit; shading is Lambert plus ambient (:class:`Lighting`).
Conventions: those of :mod:`torchmocap.synth.raycast`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from torchmocap.synth.raycast import CameraModel, camera_rays, normalize

__all__ = ["Backdrop", "Lighting", "RenderResult", "StereoRenderer"]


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
        l = normalize(np.asarray(light.direction, dtype=np.float64)).astype(np.float32)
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
