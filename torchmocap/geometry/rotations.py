"""Rotations: the one home of the project's rotation helpers (torch and float64 numpy).

Conventions, once for the whole package: column vectors (``x' = R @ x``); right-handed
rotations (positive angle: counter-clockwise seen from the axis' tip); axes are 0, 1, 2 or
``"X"``, ``"Y"``, ``"Z"``; an Euler order ``"ZXY"`` means ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``
(the product order of BVH channels), angles in radians.

torch (differentiable, any leading batch dimensions): :func:`axis_rotation`, :func:`skew`.
numpy (float64; synthetic scenes, export): :func:`euler_to_matrix`, :func:`euler_from_matrix`,
:func:`continuous_euler`, :func:`axis_angle_to_matrix`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["axis_rotation", "skew", "euler_to_matrix", "euler_from_matrix", "continuous_euler",
           "axis_angle_to_matrix"]


def axis_rotation(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` rotation by ``angle [...]`` (rad) about coordinate axis 0, 1 or 2."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    rows = {
        0: ((o, z, z), (z, c, -s), (z, s, c)),
        1: ((c, z, s), (z, o, z), (-s, z, c)),
        2: ((c, -s, z), (s, c, z), (z, z, o)),
    }[axis]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def skew(v: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` the cross-product matrix of ``v [..., 3]``: ``skew(v) @ x == v x x``."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack((torch.stack((z, -w, y), -1), torch.stack((w, z, -x), -1), torch.stack((-y, x, z), -1)), -2)


def euler_to_matrix(angles_rad: np.ndarray, axes: str) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3] = R_axes[0](a0) @ R_axes[1](a1) @ ...`` for angles ``[..., n]``
    (``n = len(axes)``, 1 to 3 axes)."""
    angles_rad = np.asarray(angles_rad, dtype=np.float64)
    out = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3)).copy()
    for i, a in enumerate(axes.upper()):
        c, s = np.cos(angles_rad[..., i]), np.sin(angles_rad[..., i])
        M = np.zeros(angles_rad.shape[:-1] + (3, 3))
        k = "XYZ".index(a)
        i1, i2 = [(1, 2), (2, 0), (0, 1)][k]
        M[..., k, k] = 1.0
        M[..., i1, i1] = c
        M[..., i2, i2] = c
        M[..., i1, i2] = -s
        M[..., i2, i1] = s
        out = out @ M
    return out


def euler_from_matrix(R: np.ndarray, axes: str) -> np.ndarray:
    """Angles ``[..., 3]`` (rad) with ``R = R_a0(x0) @ R_a1(x1) @ R_a2(x2)`` for a Tait-Bryan
    order ``axes`` such as ``"ZXY"``; the middle angle in [-pi/2, pi/2].

    At gimbal lock (middle angle +-90 degrees) the last angle is set to 0.
    """
    i, j, k = ("XYZ".index(a) for a in axes.upper())
    if len({i, j, k}) != 3:
        raise ValueError(f"euler_from_matrix: {axes!r} is not a Tait-Bryan order")
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    R = np.asarray(R, dtype=np.float64)
    sb = np.clip(sign * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    lock = np.abs(sb) > 1.0 - 1e-12
    if np.any(lock):  # x0 and x2 rotate about the same axis: put it all into x0
        a_lock = np.arctan2(sign * R[..., k, j], R[..., j, j])
        a = np.where(lock, a_lock, a)
        c = np.where(lock, 0.0, c)
    return np.stack((a, b, c), axis=-1)


def continuous_euler(R: np.ndarray, axes: str) -> np.ndarray:
    """Euler angles ``[T, 3]`` (rad) of rotations ``R [T, 3, 3]`` that change continuously over
    time: every rotation has two Tait-Bryan solutions, ``(a, b, c)`` and
    ``(a + pi, pi - b, c + pi)``; each frame takes the one nearest to the previous frame (angles
    free to leave [-pi, pi]), the first frame the one with the middle angle in [-pi/2, pi/2]."""
    first = euler_from_matrix(R, axes)
    second = first + np.array([np.pi, 0.0, np.pi])
    second[:, 1] = np.pi - first[:, 1]
    out = np.empty_like(first)
    prev = first[0]
    for t in range(len(first)):  # a loop over frames
        best, best_d = None, np.inf
        for cand in (first[t], second[t]):
            cand = prev + (cand - prev + np.pi) % (2 * np.pi) - np.pi  # nearest 2 pi copy
            d = float(np.abs(cand - prev).sum())
            if d < best_d:
                best, best_d = cand, d
        out[t] = prev = best
    return out


def axis_angle_to_matrix(rvec) -> np.ndarray:
    """``[3, 3]`` rotation of the axis-angle vector ``rvec [3]`` (rad; Rodrigues' formula, as
    ``cv2.Rodrigues``)."""
    r = np.asarray(rvec, dtype=np.float64)
    th = np.linalg.norm(r)
    if th < 1e-15:
        return np.eye(3)
    k = r / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * Kx @ Kx
