"""Depth edges: the stereo disparity of a textured box in front of a textured wall, the edges
along the box's outline in both cameras, and a mask of one colour over both cut into two regions."""

import cv2
import numpy as np
import torch

from torchmocap.blobs.depth_edges import DepthEdges, cut_at_depth_edges, fill_from_background
from torchmocap.geometry.camera import StereoRig

W, H = 320, 240
BOX = (140, 60, 260, 200)  # x0, y0, x1, y1 in the left image (end-exclusive)
D_BOX, D_WALL = 20, 8  # disparities (px): the box at 44.5 m / 20 ~ 2.1 m, the wall at ~5.4 m


def _texture(rng, h, w):
    noise = rng.integers(0, 256, (h, w)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 1.0) * 1.6 - 76, 0, 255)


def _stereo_pair():
    """An ideal rig and a pair of RGB images: a box of its own texture at disparity D_BOX in front of
    a wall at D_WALL (the right image's pixel u shows the left image's u + d)."""
    rng = np.random.default_rng(3)
    wall, box = _texture(rng, H, W + D_WALL), _texture(rng, H, W + D_BOX)
    x0, y0, x1, y1 = BOX
    u = np.arange(W)[None, :].repeat(H, 0)
    v = np.arange(H)[:, None].repeat(W, 1)
    in_box = lambda x: (x >= x0) & (x < x1) & (v >= y0) & (v < y1)  # noqa: E731
    left = np.where(in_box(u), box[v, u], wall[v, u])
    right = np.where(in_box(u + D_BOX), box[v, u + D_BOX], wall[v, u + D_WALL])
    rgb = lambda g: np.repeat(g.astype(np.uint8)[..., None], 3, -1)  # noqa: E731
    return StereoRig.paper_default(W, H), rgb(left), rgb(right)


def _box_mask(shift):
    m = np.zeros((H, W), bool)
    x0, y0, x1, y1 = BOX
    m[y0:y1, x0 - shift:x1 - shift] = True
    return m


def test_disparity_of_box_and_wall_in_both_cameras():
    rig, left, right = _stereo_pair()
    edges = DepthEdges(rig)
    disparity = edges.disparity(left, right)
    assert abs(edges.focal_baseline - 390.0 * 110.0) < 1.0  # f B of the ideal rig (no rectification change)
    for cam, shift in ((0, 0), (1, D_BOX)):
        box = cv2.erode(_box_mask(shift).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        near_box = cv2.dilate(_box_mask(shift).astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool)
        wall = ~near_box
        wall[:, :edges.matcher.getNumDisparities()] = False  # beyond the search range of either camera
        wall[:, W - edges.matcher.getNumDisparities():] = False
        assert abs(np.nanmedian(disparity[cam][box]) - D_BOX) < 0.5
        assert abs(np.nanmedian(disparity[cam][wall]) - D_WALL) < 0.5
        assert np.isfinite(disparity[cam][box]).mean() > 0.9


def test_one_colour_over_box_and_wall_is_cut_into_two_regions():
    rig, left, right = _stereo_pair()
    edges = DepthEdges(rig)(left, right)
    mask = torch.zeros(2, 1, H, W)
    mask[:, :, 20:230, 70:310] = 1.0  # one colour over the box and the wall around it, in both images
    cut = cut_at_depth_edges(mask, edges)
    for cam, shift in ((0, 0), (1, D_BOX)):
        whole = cv2.connectedComponents(mask[cam, 0].numpy().astype(np.uint8), connectivity=8)[1]
        assert whole[130, 200 - shift] == whole[25, 75]  # uncut: one region
        labels = cv2.connectedComponents(cut[cam, 0].numpy().astype(np.uint8), connectivity=8)[1]
        box_label = labels[130, 200 - shift]
        assert box_label > 0
        region = labels == box_label
        inner = cv2.erode(_box_mask(shift).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        assert region[inner].mean() > 0.95  # the box is not broken up
        # nothing of the wall is in its region but for bits of the strip beside the box that one
        # camera sees and the other does not (D_BOX - D_WALL wide), where the matcher has no answer
        strip = D_BOX - D_WALL + 3
        near = cv2.dilate(_box_mask(shift).astype(np.uint8), np.ones((2 * strip + 1, 2 * strip + 1), np.uint8))
        assert not region[~near.astype(bool)].any()
        assert region.sum() < 1.05 * _box_mask(shift).sum()


def test_fill_from_background_against_a_loop():
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 30, (5, 12)).astype(np.float32)
    d[rng.uniform(size=d.shape) < 0.4] = np.nan
    d[2] = np.nan  # a row without any value
    filled = fill_from_background(d)
    for r in range(d.shape[0]):
        for c in range(d.shape[1]):
            if np.isfinite(d[r, c]):
                assert filled[r, c] == d[r, c]
                continue
            before = [d[r, k] for k in range(c - 1, -1, -1) if np.isfinite(d[r, k])][:1]
            after = [d[r, k] for k in range(c + 1, d.shape[1]) if np.isfinite(d[r, k])][:1]
            if before and after:
                assert filled[r, c] == min(before[0], after[0])
            else:
                assert np.isnan(filled[r, c])
    assert cut_at_depth_edges(torch.ones(2, 1, 4, 4), None).sum() == 32
