"""Where the depth jumps: a stereo disparity map of each camera, and the depth edges that cut a
colour mask into pieces at different depths.

In clutter of the shirt's colour the shirt region and a poster, rectangle or line beside it are
one connected region of the colour mask, and everything that takes "the largest region" as the
shirt (the start-up's person test, ``blobs.shirt.measure_shirt``) measures the union: its top is
the clutter's, its depth a mix. The person stands in front of the wall: at 2.5 m on the paper's
rig (110 mm baseline, f = 390 px) a wall 1 m behind lies ~8 px of disparity away, and the two
are told apart by their disparity even where their colours agree. ``DepthEdges`` rectifies the
pair (``cv2.stereoRectify``), runs OpenCV's semi-global matcher (``cv2.StereoSGBM``) with each
camera as the reference (the right one by mirroring both images), brings each map back onto its
camera's own distorted pixel grid, fills each unknown pixel of a row that has known pixels on
both sides with the farther of the nearest two (an occluded strip beside a foreground object is
background seen by one camera only) and marks the pixels where the disparity changes by more than
``jump_px`` within their 3 x 3 neighbourhood. ``cut_at_depth_edges`` removes those pixels from a
mask, so its connected components stop at depth jumps. Unknown pixels left (the image sides the
matcher cannot reach) mark no edge.

Host-side (NumPy, OpenCV): ~12 ms a camera at 320 x 240. The tracker uses it, when
``tracker.init_depth_jump_px`` > 0, on the frames that look for the person only.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = ["DepthEdges", "cut_at_depth_edges", "fill_from_background"]


def _ceil16(x: float) -> int:
    return int(16 * np.ceil(x / 16.0))


class DepthEdges:
    """``DepthEdges(rig)(left, right) -> [2, H, W]`` bool depth edges of a stereo pair.

    Args:
        rig: :class:`torchmocap.geometry.camera.StereoRig` (``X_right = R X_left + T``).
        nearest_mm: the nearest depth whose disparity the matcher searches (sets its range).
        jump_px: a pixel is a depth edge when the disparities in its 3 x 3 neighbourhood span
            more than this.
        block_size: the matcher's block (odd, px).
    """

    def __init__(self, rig, nearest_mm: float = 800.0, jump_px: float = 2.0, block_size: int = 5):
        rig = rig.to(device="cpu", dtype=torch.float64)
        W, H = rig.width, rig.height
        K1, K2 = rig.left.K.numpy(), rig.right.K.numpy()
        D1, D2 = rig.left.dist.numpy(), rig.right.dist.numpy()
        R, T = rig.R.numpy(), rig.T_mm.numpy().reshape(3, 1)
        R1, R2, P1, P2, *_ = cv2.stereoRectify(K1, D1, K2, D2, (W, H), R, T, alpha=0, flags=cv2.CALIB_ZERO_DISPARITY)
        self.size = (H, W)
        # original image -> rectified image (to match in), and rectified -> original (to read back)
        self.rectify = [cv2.initUndistortRectifyMap(K, D, Rr, P, (W, H), cv2.CV_32FC1)
                        for K, D, Rr, P in ((K1, D1, R1, P1), (K2, D2, R2, P2))]
        grid = np.stack(np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64)), -1)
        self.unrectify = []
        for K, D, Rr, P in ((K1, D1, R1, P1), (K2, D2, R2, P2)):
            xy = cv2.undistortPoints(grid.reshape(-1, 1, 2), K, D, R=Rr, P=P).reshape(H, W, 2).astype(np.float32)
            self.unrectify.append((xy[..., 0].copy(), xy[..., 1].copy()))
        self.focal_baseline = float(P1[0, 0]) * float(np.linalg.norm(T))  # px mm: disparity = fB / z
        nd = int(np.clip(_ceil16(self.focal_baseline / nearest_mm), 16, 256))
        self.jump_px = float(jump_px)
        self.matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=block_size,
                                             P1=8 * block_size ** 2, P2=32 * block_size ** 2, uniquenessRatio=5,
                                             disp12MaxDiff=2, speckleWindowSize=0,
                                             mode=cv2.STEREO_SGBM_MODE_SGBM)

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """``[2, H, W]`` float32 disparity (rectified px; NaN where unknown) of each camera's own
        pixels, from uint8 RGB images ``[H, W, 3]``."""
        grey = [cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY) for im in (left, right)]
        rl, rr = (cv2.remap(g, mx, my, cv2.INTER_LINEAR) for g, (mx, my) in zip(grey, self.rectify))
        d_left = self.matcher.compute(rl, rr)
        d_right = self.matcher.compute(np.ascontiguousarray(rr[:, ::-1]), np.ascontiguousarray(rl[:, ::-1]))[:, ::-1]
        out = []
        for d, (mx, my) in zip((d_left, np.ascontiguousarray(d_right)), self.unrectify):
            d = d.astype(np.float32) / 16.0
            d[d < 0] = np.nan  # the matcher's "unknown" is minDisparity - 1
            out.append(cv2.remap(d, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan))
        return np.stack(out)

    def edges_of(self, disparity: np.ndarray) -> np.ndarray:
        """``[C, H, W]`` disparity (NaN unknown) -> ``[C, H, W]`` bool: the pixels whose 3 x 3
        neighbourhood's disparities (``fill_from_background``) span more than ``jump_px``."""
        kernel = np.ones((3, 3), np.uint8)
        out = []
        for d in fill_from_background(disparity):  # the two cameras
            known = np.isfinite(d)
            hi = cv2.dilate(np.where(known, d, -1e6).astype(np.float32), kernel)
            lo = cv2.erode(np.where(known, d, 1e6).astype(np.float32), kernel)
            out.append(known & (hi - lo > self.jump_px))
        return np.stack(out)

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        return self.edges_of(self.disparity(left, right))


def fill_from_background(disparity: np.ndarray) -> np.ndarray:
    """``[..., H, W]`` disparity with each NaN replaced by the smaller (farther) of the nearest
    known values to its left and right in its row (NaN where either side has none)."""
    W = disparity.shape[-1]
    known = np.isfinite(disparity)
    cols = np.arange(W)
    before = np.maximum.accumulate(np.where(known, cols, -1), axis=-1)  # nearest known column <= c
    after = np.minimum.accumulate(np.where(known, cols, W)[..., ::-1], axis=-1)[..., ::-1]  # >= c
    padded = np.concatenate((disparity, np.full(disparity.shape[:-1] + (1,), np.nan, disparity.dtype)), -1)
    value_before = np.take_along_axis(padded, np.where(before < 0, W, before), -1)
    value_after = np.take_along_axis(padded, np.minimum(after, W), -1)
    return np.where(known, disparity, np.minimum(value_before, value_after))


def cut_at_depth_edges(mask: torch.Tensor, edges: np.ndarray | None) -> torch.Tensor:
    """``mask [C, 1, H, W]`` with the ``edges [C, H, W]`` pixels cleared (None: unchanged)."""
    if edges is None:
        return mask
    keep = torch.from_numpy(~edges).to(device=mask.device)[:, None]
    return mask * keep.to(mask.dtype) if mask.dtype != torch.bool else mask & keep
