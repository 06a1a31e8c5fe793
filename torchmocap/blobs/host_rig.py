"""The stereo rig's blob-stage geometry in float64 NumPy: undistortion, symmetric epipolar
distance and midpoint triangulation of the few blob centroids of a frame.

A frame has at most a few dozen centroid pairs; on tensors that small every torch op costs more
than its arithmetic (``geometry.camera``'s undistortion is ~25 ops an iteration, with a host
check every second one). :class:`HostRig` runs the same formulas, in the same order, on NumPy
arrays: the same fixed-point iteration and stopping rule as ``PinholeCamera.undistort`` (so the
same number of iterations for the same points), the inverse intrinsics and the fundamental
matrix taken from the torch rig once. Matrix products are written out term by term (BLAS may
fuse them), so results agree with the torch rig to float64 rounding (``tests/blobs/test_host_rig.py``).
"""

from __future__ import annotations

import numpy as np
import torch

from torchmocap.geometry.camera import distort_normalized, midpoint_of_rays

__all__ = ["HostRig"]


def _distort(x: np.ndarray, y: np.ndarray, dist8: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """``geometry.camera.distort_normalized`` of normalised ``x, y [...]`` (float64)."""
    xy = distort_normalized(torch.from_numpy(np.stack((x, y), axis=-1)), dist8).numpy()
    return xy[..., 0], xy[..., 1]


class _HostCamera:
    """One camera's intrinsics and distortion as float64 arrays."""

    def __init__(self, cam):
        cam = cam.to(device="cpu", dtype=torch.float64)
        # Python floats: NumPy arithmetic with them is the same, and quicker than with NumPy scalars
        self.K = cam.K.tolist()
        self.K_inv = torch.linalg.inv(cam.K).tolist()
        self.dist = tuple(cam.dist.tolist())
        self.dist8 = cam.dist  # the torch coefficients, for the rare Newton steps
        self.distorted = bool((cam.dist != 0).any())

    def undistort(self, uv: np.ndarray, iterations: int = 50) -> np.ndarray:
        """Distorted pixels ``[..., 2]`` -> undistorted normalised coordinates ``[..., 2]``
        (``PinholeCamera.undistort``: fixed point until the update is below 1e-13, checked
        every second iteration; two Newton steps where it has not converged)."""
        Ki = self.K_inv
        u, v = uv[..., 0], uv[..., 1]
        xd = u * Ki[0][0] + v * Ki[0][1] + Ki[0][2]
        yd = u * Ki[1][0] + v * Ki[1][1] + Ki[1][2]
        if not self.distorted:
            return np.stack((xd, yd), axis=-1)
        k1, k2, p1, p2, k3, k4, k5, k6 = self.dist
        x, y = xd, yd
        converged = False
        for it in range(iterations):
            px, py = x, y
            r2 = x * x + y * y
            icdist = (1 + k4 * r2 + k5 * r2 * r2 + k6 * (r2 * r2 * r2)) / \
                (1 + k1 * r2 + k2 * r2 * r2 + k3 * (r2 * r2 * r2))
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x, y = (xd - dx) * icdist, (yd - dy) * icdist
            if it % 2 == 1 and max(np.abs(x - px).max(initial=0.0), np.abs(y - py).max(initial=0.0)) < 1e-13:
                converged = True
                break
        if not converged:
            eps = 1e-7
            for _ in range(2):  # Newton refinement with a numeric 2x2 Jacobian
                f0x, f0y = _distort(x, y, self.dist8)
                f0x, f0y = f0x - xd, f0y - yd
                ax, cx = _distort(x + eps, y, self.dist8)
                bx, dy_ = _distort(x, y + eps, self.dist8)
                a, c = (ax - xd - f0x) / eps, (cx - yd - f0y) / eps
                b, d = (bx - xd - f0x) / eps, (dy_ - yd - f0y) / eps
                det = a * d - b * c
                x, y = x - (d * f0x - b * f0y) / det, y - (-c * f0x + a * f0y) / det
        return np.stack((x, y), axis=-1)

    def undistorted_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels ``[..., 2]`` -> undistorted homogeneous pixels ``[..., 3]``."""
        xy = self.undistort(uv)
        K = self.K
        x, y = xy[..., 0], xy[..., 1]
        return np.stack((x * K[0][0] + y * K[0][1] + K[0][2], x * K[1][0] + y * K[1][1] + K[1][2],
                         x * K[2][0] + y * K[2][1] + K[2][2]), axis=-1)


def _rows_times(P: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``P [..., 3] @ M [3, 3]`` (nested lists), term by term."""
    return np.stack([P[..., 0] * M[0][j] + P[..., 1] * M[1][j] + P[..., 2] * M[2][j] for j in range(3)], axis=-1)


class HostRig:
    """``HostRig(rig)``: the blob stage's ``epipolar_distance`` and ``triangulate`` of
    ``geometry.camera.StereoRig`` on float64 NumPy arrays (pixels ``[..., 2]``)."""

    def __init__(self, rig):
        rig64 = rig.to(device="cpu", dtype=torch.float64)
        self.rig64 = rig64
        """The rig as float64 CPU tensors."""
        self.left, self.right = _HostCamera(rig64.left), _HostCamera(rig64.right)
        F = rig64.fundamental_matrix()
        self.F, self.F_T = F.tolist(), F.T.tolist()
        self.R = rig64.R.tolist()  # X_right = R X_left + T
        self.T_mm = rig64.T_mm.tolist()
        self.left_R = rig64.left.R_cam_world.tolist()
        self.right_R = rig64.right.R_cam_world.tolist()
        self.c2 = rig64.right.center_world_mm.numpy().copy()

    def epipolar_distance(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """``[...]`` symmetric epipolar distance (px) of distorted pixel pairs ``[..., 2]``
        (``StereoRig.epipolar_distance``)."""
        pl = self.left.undistorted_pixels(uv_left)
        pr = self.right.undistorted_pixels(uv_right)
        line_r = _rows_times(pl, self.F_T)  # epipolar lines in the right image
        line_l = _rows_times(pr, self.F)  # epipolar lines in the left image
        algebraic = pr[..., 0] * line_r[..., 0] + pr[..., 1] * line_r[..., 1] + pr[..., 2] * line_r[..., 2]
        d_r = np.abs(algebraic) / np.sqrt(line_r[..., 0] ** 2 + line_r[..., 1] ** 2)
        d_l = np.abs(algebraic) / np.sqrt(line_l[..., 0] ** 2 + line_l[..., 1] ** 2)
        return 0.5 * (d_r + d_l)

    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """``[..., 3]`` midpoints of the rays of distorted pixel pairs ``[..., 2]``, in the left
        camera frame (mm; ``StereoRig.triangulate``)."""
        xl = self.left.undistort(uv_left)
        xr = self.right.undistort(uv_right)
        d1 = _rows_times(np.concatenate((xl, np.ones_like(xl[..., :1])), axis=-1), self.left_R)
        d2 = _rows_times(np.concatenate((xr, np.ones_like(xr[..., :1])), axis=-1), self.right_R)
        with np.errstate(divide="ignore", invalid="ignore"):
            return midpoint_of_rays(d1, d2, self.c2)

    def right_depth(self, X_mm: np.ndarray) -> np.ndarray:
        """``[...]`` z (mm) in the right camera of left-frame points ``[..., 3]``."""
        R = self.R
        return X_mm[..., 0] * R[2][0] + X_mm[..., 1] * R[2][1] + X_mm[..., 2] * R[2][2] + self.T_mm[2]
