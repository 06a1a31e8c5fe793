"""Rendered chessboard image pairs for testing stereo calibration against a known rig.

A planar board (``pattern`` = inner corners (columns, rows), squares of ``square_mm``, a white
margin around the squares) is placed at poses in the world (= left camera) frame. Each image
pixel is inverse-mapped to the board plane: its (distorted) pixel position is undistorted with
the camera's own model, the ray is intersected with the plane, and the board's colour at that
point is looked up. ``supersample`` x ``supersample`` rays per pixel are averaged, so edges are
antialiased like a real sensor's box filter. The rays depend only on the camera, so they are
computed once per camera and reused for every pose.

Board frame: origin at the first inner corner, x along the columns, y along the rows, z the
board's normal (pointing away from the camera when the board faces it); inner corner (i, j) is
at ``(i * square_mm, j * square_mm, 0)``, the same points (and order) as
:func:`torchmocap.geometry.calibration.board_points`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from torchmocap.geometry.calib_io import save_calib
from torchmocap.geometry.rotations import euler_to_matrix

__all__ = ["Board", "BoardRenderer", "random_board_poses", "render_board_pairs", "write_board_pairs"]


@dataclass(frozen=True)
class Board:
    """A printed chessboard.

    Attributes:
        pattern: inner corners (columns, rows), as OpenCV's ``patternSize``.
        square_mm: side of one square (mm).
        margin_squares: width of the white border around the squares, in squares.
    """

    pattern: tuple[int, int] = (9, 6)
    square_mm: float = 30.0
    margin_squares: float = 0.8

    def corners_mm(self) -> np.ndarray:
        """``[P, 3]`` inner corners in the board frame, row by row (OpenCV's order)."""
        c, r = self.pattern
        jj, ii = np.mgrid[0:r, 0:c]
        return np.stack((ii.ravel() * self.square_mm, jj.ravel() * self.square_mm, np.zeros(c * r)), axis=1)

    def outline_mm(self) -> np.ndarray:
        """``[4, 3]`` corners of the whole board (margin included) in the board frame."""
        c, r = self.pattern
        s, m = self.square_mm, (1.0 + self.margin_squares) * self.square_mm
        x0, x1, y0, y1 = -m, (c - 1) * s + m, -m, (r - 1) * s + m
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=np.float64)

    def albedo(self, x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(grey value in [0, 1], on-board mask) at board-plane points ``[...]`` (mm)."""
        c, r = self.pattern
        s = self.square_mm
        ix = np.floor(x_mm / s).astype(np.int64) + 1  # square column: 0 .. c (c + 1 squares)
        iy = np.floor(y_mm / s).astype(np.int64) + 1
        in_squares = (ix >= 0) & (ix <= c) & (iy >= 0) & (iy <= r)
        black = in_squares & (((ix + iy) & 1) == 0)  # the corner squares are black
        m = (1.0 + self.margin_squares) * s
        on_board = (x_mm >= -m) & (x_mm <= (c - 1) * s + m) & (y_mm >= -m) & (y_mm <= (r - 1) * s + m)
        return np.where(black, 0.08, 0.92), on_board


class BoardRenderer:
    """Renders a :class:`Board` in both cameras of a rig (grey, uint8 ``[H, W]``).

    Args:
        rig: :class:`torchmocap.geometry.camera.StereoRig` (distortion included).
        board: the board.
        supersample: rays per pixel along each axis (antialiasing).
        background: grey level (0..255) of the scene behind the board, with a gentle gradient.
    """

    def __init__(self, rig, board: Board | None = None, supersample: int = 3, background: float = 110.0):
        self.rig = rig.to(dtype=torch.float64)
        self.board = board or Board()
        self.ss = int(supersample)
        self.background = float(background)
        self._rays = [self._camera_rays(cam) for cam in self.rig.cameras]

    def _camera_rays(self, cam):
        """(centre [3], unit directions [H*ss, W*ss, 3]) in the world frame (mm), float64."""
        ss = self.ss
        off = (np.arange(ss) + 0.5) / ss - 0.5
        u = (np.arange(cam.width)[:, None] + off).reshape(-1)
        v = (np.arange(cam.height)[:, None] + off).reshape(-1)
        uu, vv = np.meshgrid(u, v)
        K = cam.K.numpy()
        xd = (uu - K[0, 2]) / K[0, 0]
        yd = (vv - K[1, 2]) / K[1, 1]
        x, y = _undistort(xd, yd, cam.dist.numpy())
        d = np.stack((x, y, np.ones_like(x)), axis=-1) @ cam.R_cam_world.numpy()  # R^T d (row vectors)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return cam.center_world_mm.numpy(), d

    def _board_box(self, cam, R, t) -> tuple[int, int, int, int]:
        """Pixel rectangle (x0, y0, x1, y1), end exclusive, holding the board in ``cam``."""
        o = self.board.outline_mm()
        tau = np.linspace(0.0, 1.0, 33)[:, None]
        edge = np.concatenate([o[k] * (1 - tau) + o[(k + 1) % 4] * tau for k in range(4)]) @ R.T + t
        uv, z = cam.project_with_depth(torch.as_tensor(edge))
        uv, z = uv.numpy(), z.numpy()
        if (z <= 0).any():  # the plane passes behind the camera: render everything
            return 0, 0, cam.width, cam.height
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 3
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 4
        return max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)

    def render(self, R_world_board: np.ndarray, t_world_board_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One pose -> (left, right) uint8 grey ``[H, W]`` images."""
        R = np.asarray(R_world_board, dtype=np.float64)
        t = np.asarray(t_world_board_mm, dtype=np.float64).reshape(3)
        n = R[:, 2]
        ss = self.ss
        out = []
        for cam, (centre, rays) in zip(self.rig.cameras, self._rays):
            H, W = cam.height, cam.width
            rows = (np.arange(H) + 0.5) / H
            img = np.repeat(((self.background + 40.0 * rows) / 255.0)[:, None], W, axis=1)
            x0, y0, x1, y1 = self._board_box(cam, R, t)
            if x1 > x0 and y1 > y0:
                d = rays[y0 * ss:y1 * ss, x0 * ss:x1 * ss]
                denom = d @ n
                denom = np.where(np.abs(denom) < 1e-12, 1e-12, denom)
                s = ((t - centre) @ n) / denom
                local = (centre - t + s[..., None] * d) @ R  # R^T (X - t) for row vectors
                grey, on = self.board.albedo(local[..., 0], local[..., 1])
                on &= s > 0
                shade = 0.75 + 0.25 * np.abs(denom)  # a little darker at grazing angles
                bg = np.repeat(np.repeat(img[y0:y1, x0:x1], ss, axis=0), ss, axis=1)
                sub = np.where(on, grey * shade, bg)
                h, w = y1 - y0, x1 - x0
                img[y0:y1, x0:x1] = sub.reshape(h, ss, w, ss).mean(axis=(1, 3))
            out.append(np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8))
        return out[0], out[1]


def _undistort(xd: np.ndarray, yd: np.ndarray, dist8: np.ndarray, iterations: int = 100, tol: float = 1e-12):
    """Invert OpenCV's distortion on normalised coordinates (fixed point, numpy, any shape)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = (float(v) for v in dist8)
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        icdist = (1 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1 + ((k3 * r2 + k2) * r2 + k1) * r2)
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x_new, y_new = (xd - dx) * icdist, (yd - dy) * icdist
        step = max(np.abs(x_new - x).max(), np.abs(y_new - y).max())
        x, y = x_new, y_new
        if step < tol:
            break
    return x, y


def random_board_poses(rig, board: Board, n: int, seed: int = 0, distance_mm=(450.0, 850.0),
                       max_tilt_deg: float = 35.0, max_spin_deg: float = 20.0, margin_px: float = 8.0,
                       max_tries: int = 2000) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses ``(R_world_board [3, 3], t_world_board_mm [3])`` fully inside both views.

    The board faces the cameras, tilted up to ``max_tilt_deg`` about its x and y axes and spun
    up to ``max_spin_deg`` in its plane, its centre ``distance_mm`` away (uniform), aimed at a
    random point of the common field of view; poses whose outline comes closer than
    ``margin_px`` to an image border in either camera are redrawn.
    """
    rng = np.random.default_rng(seed)
    rig64 = rig.to(dtype=torch.float64)
    W, H = rig.width, rig.height
    K = rig64.left.K.numpy()
    centre_board = board.corners_mm().mean(axis=0)
    poses = []
    tries = 0
    while len(poses) < n:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(f"random_board_poses: could not place {n} boards in view in {max_tries} tries "
                               f"(board too large for the rig's view at {distance_mm} mm?)")
        z = rng.uniform(*distance_mm)
        u, v = rng.uniform(0.3 * W, 0.7 * W), rng.uniform(0.3 * H, 0.7 * H)
        target = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        tilt = np.radians(max_tilt_deg)
        rx, ry = rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt)
        rz = np.radians(rng.uniform(-max_spin_deg, max_spin_deg))
        R = euler_to_matrix([rz, ry, rx], "ZYX")  # Rz @ Ry @ Rx
        t = target - R @ centre_board
        outline = board.outline_mm() @ R.T + t
        uv, depth = rig64.project_with_depth(torch.as_tensor(outline))
        uv, depth = uv.numpy(), depth.numpy()
        if (depth <= 0).any():
            continue
        if (uv[..., 0].min() < margin_px or uv[..., 1].min() < margin_px or uv[..., 0].max() > W - 1 - margin_px
                or uv[..., 1].max() > H - 1 - margin_px):
            continue
        poses.append((R, t))
    return poses


def render_board_pairs(rig, n: int = 12, board: Board | None = None, seed: int = 0, supersample: int = 3,
                       noise_sigma: float = 1.0, **pose_kw) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (left, right) uint8 grey image pairs of a board at random poses (see module doc).

    ``noise_sigma``: Gaussian sensor noise (0..255 units, seeded).
    """
    board = board or Board()
    renderer = BoardRenderer(rig, board, supersample)
    rng = np.random.default_rng(seed + 1)
    pairs = []
    for R, t in random_board_poses(rig, board, n, seed=seed, **pose_kw):
        imgs = renderer.render(R, t)
        if noise_sigma > 0:
            imgs = tuple(np.clip(np.rint(im + rng.normal(0.0, noise_sigma, im.shape)), 0, 255).astype(np.uint8)
                         for im in imgs)
        pairs.append(imgs)
    return pairs


def write_board_pairs(out_dir, rig, n: int = 12, board: Board | None = None, seed: int = 0,
                      **kw) -> Path:
    """Render pairs into ``out_dir/left/NNN.png`` and ``out_dir/right/NNN.png``; the true rig goes
    to ``out_dir/true_calib.yaml``. Returns ``out_dir``."""
    out = Path(out_dir)
    for side in ("left", "right"):
        (out / side).mkdir(parents=True, exist_ok=True)
    for i, (left, right) in enumerate(render_board_pairs(rig, n, board, seed, **kw)):
        cv2.imwrite(str(out / "left" / f"{i:03d}.png"), left)
        cv2.imwrite(str(out / "right" / f"{i:03d}.png"), right)
    save_calib(rig, out / "true_calib.yaml")
    return out
