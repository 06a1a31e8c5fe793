"""Pinhole cameras with OpenCV's distortion model, and the stereo rig: projection,
undistortion, triangulation, epipolar geometry. Calibration files: :mod:`torchmocap.geometry.calib_io`.

Conventions (docs/conventions.md):
- Camera frame is OpenCV's: x right, y down, z forward. Units are millimetres and pixels.
- The world frame is the left camera's frame. ``X_right = R @ X_left + T`` (T in mm).
- Pixel (u, v) = (column, row), pixel centres at integer coordinates.
- Distortion coefficients follow OpenCV: (k1, k2, p1, p2[, k3[, k4, k5, k6]]).

Everything is batched over any number of leading dimensions. Projection is differentiable and
runs in the dtype of the camera (float32 on the hot path, float64 in tests and triangulation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchmocap.geometry.rotations import skew

__all__ = ["PinholeCamera", "StereoRig", "distort_normalized", "midpoint_of_rays"]


def midpoint_of_rays(d1, d2, c2):
    """``[..., 3]`` midpoints of the closest points of the rays ``s d1`` (from the origin) and
    ``c2 + t d2``; torch tensors or NumPy arrays alike (``StereoRig.triangulate``, and the
    float64 NumPy path of the blob stage, ``blobs.host_rig.HostRig``). Parallel rays give
    inf / nan."""
    # minimise |s d1 - (c2 + t d2)|^2 over s, t: 2x2 normal equations
    a = (d1 * d1).sum(-1)
    b = (d1 * d2).sum(-1)
    c = (d2 * d2).sum(-1)
    e = (d1 * c2).sum(-1)
    f = (d2 * c2).sum(-1)
    det = a * c - b * b
    s = (c * e - b * f) / det
    t = (b * e - a * f) / det
    return 0.5 * (s[..., None] * d1 + c2 + t[..., None] * d2)


def _pad_distortion(dist: torch.Tensor) -> torch.Tensor:
    """Pad OpenCV distortion coefficients (4, 5 or 8 of them) to the 8-coefficient model."""
    out = torch.zeros(8, dtype=dist.dtype, device=dist.device)
    out[: dist.numel()] = dist.reshape(-1)
    return out


def distort_normalized(xy: torch.Tensor, dist8: torch.Tensor) -> torch.Tensor:
    """Apply OpenCV's rational + tangential distortion to normalised coordinates.

    Args:
        xy: ``[..., 2]`` undistorted normalised image coordinates (x/z, y/z).
        dist8: ``[8]`` coefficients k1, k2, p1, p2, k3, k4, k5, k6.
    Returns:
        ``[..., 2]`` distorted normalised coordinates.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = dist8.unbind(0)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return torch.stack((xd, yd), dim=-1)


@dataclass(frozen=True)
class PinholeCamera:
    """One calibrated camera.

    Attributes:
        K: ``[3, 3]`` intrinsic matrix (pixels): fx, fy, cx, cy; like OpenCV, no skew.
        dist: ``[8]`` OpenCV distortion coefficients (zero padded).
        width, height: image size in pixels.
        R_cam_world: ``[3, 3]`` rotation from world (left camera) to this camera.
        t_cam_world_mm: ``[3]`` translation, ``X_cam = R_cam_world @ X_world + t_cam_world_mm``.
    """

    K: torch.Tensor
    dist: torch.Tensor
    width: int
    height: int
    R_cam_world: torch.Tensor
    t_cam_world_mm: torch.Tensor

    @staticmethod
    def create(K, dist, width: int, height: int, R_cam_world=None, t_cam_world_mm=None,
               dtype: torch.dtype = torch.float64) -> "PinholeCamera":
        """Build a camera from array-likes; identity pose when R/t are not given."""
        K = torch.as_tensor(np.asarray(K, dtype=np.float64), dtype=dtype)
        dist = _pad_distortion(torch.as_tensor(np.asarray(dist, dtype=np.float64), dtype=dtype))
        R = torch.eye(3, dtype=dtype) if R_cam_world is None else torch.as_tensor(
            np.asarray(R_cam_world, dtype=np.float64), dtype=dtype)
        t = torch.zeros(3, dtype=dtype) if t_cam_world_mm is None else torch.as_tensor(
            np.asarray(t_cam_world_mm, dtype=np.float64), dtype=dtype).reshape(3)
        return PinholeCamera(K, dist, int(width), int(height), R, t)

    def to(self, device=None, dtype=None) -> "PinholeCamera":
        f = lambda t: t.to(device=device, dtype=dtype)  # noqa: E731
        return PinholeCamera(f(self.K), f(self.dist), self.width, self.height,
                             f(self.R_cam_world), f(self.t_cam_world_mm))

    @property
    def center_world_mm(self) -> torch.Tensor:
        """``[3]`` camera centre in the world frame: ``-R^T t``."""
        return -(self.R_cam_world.T @ self.t_cam_world_mm)

    def world_to_camera(self, X_world: torch.Tensor) -> torch.Tensor:
        """``[..., 3]`` world points -> ``[..., 3]`` points in this camera's frame (mm)."""
        R = self.R_cam_world.to(X_world)
        return X_world @ R.T + self.t_cam_world_mm.to(X_world)

    def project_with_depth(self, X_world: torch.Tensor, min_depth_mm: float = 1.0):
        """Project world points to distorted pixels.

        Args:
            X_world: ``[..., 3]`` points in mm.
            min_depth_mm: depth used in the division for points at or behind the camera, so
                the result stays finite; callers mask those points with the returned depth.
        Returns:
            ``(uv [..., 2] pixels, z_mm [...])``.
        """
        Xc = self.world_to_camera(X_world)
        z = Xc[..., 2]
        xy = Xc[..., :2] / z.clamp(min=min_depth_mm).unsqueeze(-1)
        xy = distort_normalized(xy, self.dist.to(xy))
        K = self.K.to(xy)  # OpenCV's model: no skew term
        uv = xy * torch.stack((K[0, 0], K[1, 1])) + K[:2, 2]
        return uv, z

    def project(self, X_world: torch.Tensor) -> torch.Tensor:
        """``[..., 3]`` world points (mm) -> ``[..., 2]`` distorted pixel coordinates."""
        return self.project_with_depth(X_world)[0]

    def undistort(self, uv: torch.Tensor, iterations: int = 50) -> torch.Tensor:
        """Distorted pixels ``[..., 2]`` -> undistorted normalised coordinates ``[..., 2]``.

        Fixed-point iteration as in ``cv2.undistortPoints`` until the update is below 1e-13
        (mild distortion: ~8 iterations); where it has not converged within ``iterations``
        (strong distortion, far corners) two Newton steps with a numeric Jacobian follow, so
        round trips hold to ~1e-12 in float64 either way.
        """
        K_inv = torch.linalg.inv(self.K)
        ones = torch.ones_like(uv[..., :1])
        xy_d = (torch.cat((uv, ones), dim=-1) @ K_inv.T)[..., :2]
        if not bool((self.dist != 0).any()):
            return xy_d
        k1, k2, p1, p2, k3, k4, k5, k6 = self.dist.unbind(0)
        xy = xy_d.clone()
        converged = False
        for it in range(iterations):
            previous = xy
            x, y = xy[..., 0], xy[..., 1]
            r2 = x * x + y * y
            icdist = (1 + k4 * r2 + k5 * r2 * r2 + k6 * r2 ** 3) / (1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3)
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            xy = torch.stack(((xy_d[..., 0] - dx) * icdist, (xy_d[..., 1] - dy) * icdist), dim=-1)
            # not a hot path (blob centroids, rays): a host check to stop once converged
            if it % 2 == 1 and float((xy - previous).abs().max()) < 1e-13:
                converged = True
                break
        if converged and xy.dtype == torch.float64:
            return xy
        eps = 1e-7 if xy.dtype == torch.float64 else 1e-3
        for _ in range(2):  # Newton refinement with a numeric 2x2 Jacobian
            f0 = distort_normalized(xy, self.dist) - xy_d
            ex = torch.tensor([eps, 0.0], dtype=xy.dtype, device=xy.device)
            ey = torch.tensor([0.0, eps], dtype=xy.dtype, device=xy.device)
            jx = (distort_normalized(xy + ex, self.dist) - xy_d - f0) / eps
            jy = (distort_normalized(xy + ey, self.dist) - xy_d - f0) / eps
            a, c = jx[..., 0], jx[..., 1]
            b, d = jy[..., 0], jy[..., 1]
            det = a * d - b * c
            step_x = (d * f0[..., 0] - b * f0[..., 1]) / det
            step_y = (-c * f0[..., 0] + a * f0[..., 1]) / det
            xy = xy - torch.stack((step_x, step_y), dim=-1)
        return xy

    def ray_directions_world(self, uv: torch.Tensor) -> torch.Tensor:
        """``[..., 2]`` distorted pixels -> ``[..., 3]`` unnormalised ray directions in world."""
        xy = self.undistort(uv)
        d_cam = torch.cat((xy, torch.ones_like(xy[..., :1])), dim=-1)
        return d_cam @ self.R_cam_world  # R^T d for row vectors


@dataclass(frozen=True)
class StereoRig:
    """A calibrated stereo pair; the world frame is the left camera's frame.

    ``cameras`` are (left, right); the camera axis of batched results is the second to last.
    """

    left: PinholeCamera
    right: PinholeCamera

    @property
    def cameras(self) -> tuple[PinholeCamera, PinholeCamera]:
        return (self.left, self.right)

    @property
    def R(self) -> torch.Tensor:
        """``[3, 3]``: X_right = R X_left + T."""
        return self.right.R_cam_world

    @property
    def T_mm(self) -> torch.Tensor:
        """``[3]`` in mm."""
        return self.right.t_cam_world_mm

    @property
    def width(self) -> int:
        return self.left.width

    @property
    def height(self) -> int:
        return self.left.height

    @property
    def baseline_mm(self) -> float:
        return float(torch.linalg.norm(self.right.center_world_mm))

    @staticmethod
    def create(K1, D1, K2, D2, R, T_mm, width: int, height: int,
               dtype: torch.dtype = torch.float64) -> "StereoRig":
        left = PinholeCamera.create(K1, D1, width, height, dtype=dtype)
        right = PinholeCamera.create(K2, D2, width, height, R, T_mm, dtype=dtype)
        return StereoRig(left, right)

    @staticmethod
    def paper_default(width: int = 320, height: int = 240, baseline_mm: float = 110.0,
                      dtype: torch.dtype = torch.float64) -> "StereoRig":
        """The paper's rig: two cameras 110 mm apart, 320 x 240, ~44 degree horizontal view."""
        f = 390.0 * width / 320.0
        K = [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
        return StereoRig.create(K, [0.0] * 5, K, [0.0] * 5, np.eye(3), [-baseline_mm, 0.0, 0.0],
                                width, height, dtype=dtype)

    def to(self, device=None, dtype=None) -> "StereoRig":
        return StereoRig(self.left.to(device, dtype), self.right.to(device, dtype))

    def project_with_depth(self, X_world: torch.Tensor):
        """``[..., 3]`` -> ``(uv [..., 2, 2], z_mm [..., 2])``; camera axis second to last."""
        uv_l, z_l = self.left.project_with_depth(X_world)
        uv_r, z_r = self.right.project_with_depth(X_world)
        return torch.stack((uv_l, uv_r), dim=-2), torch.stack((z_l, z_r), dim=-1)

    def project(self, X_world: torch.Tensor) -> torch.Tensor:
        """``[..., 3]`` world points (mm) -> ``[..., 2, 2]`` pixels (camera, uv)."""
        return self.project_with_depth(X_world)[0]

    def triangulate(self, uv_left: torch.Tensor, uv_right: torch.Tensor) -> torch.Tensor:
        """Triangulate matched distorted pixels by the midpoint of the two rays.

        Args:
            uv_left, uv_right: ``[..., 2]`` pixels in the left and right images.
        Returns:
            ``[..., 3]`` points in the left camera frame (mm), computed in float64 and returned
            in the dtype of ``uv_left``.
        """
        out_dtype = uv_left.dtype
        rig = self.to(dtype=torch.float64)
        d1 = rig.left.ray_directions_world(uv_left.to(torch.float64))
        d2 = rig.right.ray_directions_world(uv_right.to(torch.float64))
        c2 = rig.right.center_world_mm.expand_as(d2)
        return midpoint_of_rays(d1, d2, c2).to(out_dtype)

    def fundamental_matrix(self) -> torch.Tensor:
        """``[3, 3]`` F for undistorted pixels: ``p_right^T F p_left = 0``."""
        E = skew(self.T_mm) @ self.R
        return torch.linalg.inv(self.right.K).T @ E @ torch.linalg.inv(self.left.K)

    def epipolar_distance(self, uv_left: torch.Tensor, uv_right: torch.Tensor) -> torch.Tensor:
        """Symmetric epipolar distance (px) of matched pixels, after undistortion.

        Args:
            uv_left, uv_right: ``[..., 2]`` distorted pixels (broadcastable).
        Returns:
            ``[...]`` mean of the distances of each point to the other's epipolar line.
        """
        rig = self.to(dtype=torch.float64)
        F = rig.fundamental_matrix()

        def undistorted_pixels(cam: PinholeCamera, uv):
            xy = cam.undistort(uv.to(torch.float64))
            return torch.cat((xy, torch.ones_like(xy[..., :1])), dim=-1) @ cam.K.T

        pl = undistorted_pixels(rig.left, uv_left)
        pr = undistorted_pixels(rig.right, uv_right)
        line_r = pl @ F.T  # epipolar lines in the right image
        line_l = pr @ F  # epipolar lines in the left image
        algebraic = (pr * line_r).sum(-1)
        d_r = algebraic.abs() / torch.linalg.norm(line_r[..., :2], dim=-1)
        d_l = algebraic.abs() / torch.linalg.norm(line_l[..., :2], dim=-1)
        return (0.5 * (d_r + d_l)).to(uv_left.dtype)
