"""EdgeGrid (the fast path's edge points) against SilhouetteEdges, the reference sampler."""

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from torchmocap.body import BodyModel
from torchmocap.body.edge_grid import FAR, EdgeGrid, group_parts
from torchmocap.geometry.camera import StereoRig
from torchmocap.cues.edge import pixels_to_grid


def distorted_rig(width=320, height=240, rational=False):
    K = [[390.0, 0, 160], [0, 390, 120], [0, 0, 1]]
    d_left = [-0.3, 0.1, 0.001, 0.001, 0.01, 0.05, 0.01, 0.002] if rational else [-0.3, 0.1, 0.001, 0.001, 0.0]
    return StereoRig.create(K, d_left, K, [-0.25, 0.05, 0, 0, 0],
                            cv2.Rodrigues(np.array([0.0, 0.02, 0.0]))[0], [-110.0, 0, 0], width, height)


def random_poses(model, n, seed):
    g = torch.Generator().manual_seed(seed)
    q = model.rest_pose + 0.4 * torch.randn(n, model.D, generator=g)
    q[:, :3] = torch.tensor([0.0, 0.0, 2500.0]) + torch.randn(n, 3, generator=g) * torch.tensor([600.0, 300.0, 600.0])
    q[0, :3] = torch.tensor([1400.0, 0.0, 2000.0])  # partly out of the image
    q[1, :3] = torch.tensor([0.0, 0.0, 300.0])  # parts behind the cameras
    return model.clamp(q)


def edge_grid(model, rig, spacing_px=2.0):
    sampler = model.edge_sampler(rig, spacing_px=spacing_px)
    return sampler, EdgeGrid(sampler, model.fused_fk.out_index[sampler.link_index])


def test_group_parts():
    assert group_parts([70, 44, 39, 44, 39]) == [(0, 1), (1, 5)]
    assert group_parts([10, 10, 10]) == [(0, 3)]
    assert group_parts([10, 30, 10]) == [(0, 1), (1, 2), (2, 3)]


@pytest.mark.parametrize("rig", [StereoRig.paper_default(), distorted_rig(), distorted_rig(400, 300, rational=True)],
                         ids=["pinhole", "distorted", "rational-400x300"])
def test_grid_points_equal_the_sampler_points(rig):
    model = BodyModel()
    sampler, grid_edges = edge_grid(model, rig)
    q = random_poses(model, 64, seed=0)
    ref = sampler(model.link_poses(q))
    points = grid_edges(model.fused_fk.frames_particles_last(q))
    assert points.num_points == sampler.num_points and len(points.grids) == len(grid_edges.groups)
    expected = pixels_to_grid(ref.uv, rig.height, rig.width).permute(1, 2, 0, 3)  # [C, P, N, 2]
    valid = ref.valid.permute(1, 2, 0)  # [C, P, N]
    scale = torch.tensor([rig.width / 2.0, rig.height / 2.0])
    ones = torch.ones(2, 1, rig.height, rig.width)
    seen = torch.zeros(sampler.num_points, dtype=torch.bool)
    for grid, index in zip(points.grids, grid_edges.group_point_index):
        assert grid.shape == (2, index.numel(), 64, 2) and grid.is_contiguous()
        real = index >= 0
        seen[index[real]] = True
        # valid points: the same pixels (float32 rounding of ~1e-4 px)
        err_px = ((grid[:, real] - expected[:, index[real]]).abs() * scale).amax(-1)[valid[:, index[real]]]
        assert float(err_px.max()) < 1e-3
        # the nearest read of a ones map (the fast path's validity) is the sampler's mask; padding is out
        inside = F.grid_sample(ones, grid, mode="nearest", padding_mode="zeros", align_corners=False)[:, 0] > 0.5
        assert torch.equal(inside[:, real], valid[:, index[real]])
        assert not inside[:, ~real].any() and bool((grid[:, ~real, :, 0] == FAR).all())
    assert bool(seen.all()) and not valid.all() and valid.sum() > 1000  # every point once


def test_grid_points_refuse_gradients_with_a_clear_error():
    model = BodyModel()
    _, grid_edges = edge_grid(model, distorted_rig())
    q = model.rest_pose[None].repeat(3, 1).requires_grad_(True)
    with pytest.raises(ValueError, match="SilhouetteEdges"):
        grid_edges(model.fused_fk.frames_particles_last(q))


def test_inside_flag_means_every_point_is_in_the_image():
    model = BodyModel()
    sampler, grid_edges = edge_grid(model, distorted_rig())
    q = model.rest_pose[None].repeat(4, 1)
    q[:, 2] = 3000.0  # whole body in view
    assert bool(grid_edges(model.fused_fk.frames_particles_last(q)).inside)
    assert bool(sampler(model.link_poses(q)).valid.all())
    q[2, 0] = 1200.0  # one particle partly out of the image
    assert not bool(grid_edges(model.fused_fk.frames_particles_last(q)).inside)
    assert not bool(sampler(model.link_poses(q)).valid.all())
