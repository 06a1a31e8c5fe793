"""Eq. 2 and Eq. 6 on grid points (the fast path) against the reference cues on pixel points."""

import pytest
import torch

from torchmocap.cues.edge import log_p_edge_sad, log_p_edge_ssd, pixels_to_grid, sample_map
from torchmocap.cues.edge_grid import log_p_edge_sad_grid, log_p_edge_ssd_grid, read_edge_sums


def points_and_maps(seed, N=40, C=2, P=30, H=12, W=16):
    g = torch.Generator().manual_seed(seed)
    maps = torch.rand(C, 1, H, W, generator=g)
    # pixels over and beyond the image (about a quarter outside); camera 1 of particle 0 all outside
    uv = torch.rand(N, C, P, 2, generator=g) * torch.tensor([W * 1.4, H * 1.4]) - torch.tensor([W * 0.2, H * 0.2])
    uv[0, 1] = torch.tensor([-5.0, -5.0])
    # keep points off the border lines, where the two validity tests may round differently
    for size, axis in ((W, 0), (H, 1)):
        near = ((uv[..., axis] + 0.5).abs() < 1e-3) | ((uv[..., axis] - (size - 0.5)).abs() < 1e-3)
        uv[..., axis][near] += 0.01
    valid = (uv[..., 0] >= -0.5) & (uv[..., 0] <= W - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] <= H - 0.5)
    return maps, uv, valid


def as_grids(uv, H, W, split=11):
    """``[N, C, P, 2]`` pixels -> two grids ``[C, P_g, N, 2]`` (the points split in two groups)."""
    grid = pixels_to_grid(uv, H, W).permute(1, 2, 0, 3).contiguous()
    return [grid[:, :split].contiguous(), grid[:, split:].contiguous()]


@pytest.mark.parametrize("per_camera", [True, False])
@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
@pytest.mark.parametrize("seed", [0, 1])
def test_grid_cues_equal_the_reference_cues(per_camera, mode, seed):
    maps, uv, valid = points_and_maps(seed)
    g_ref = sample_map(maps, uv, mode)
    sums = read_edge_sums(maps, as_grids(uv, 12, 16), mode, squares=True)
    torch.testing.assert_close(sums.total, (g_ref * valid).sum(-1).T, rtol=1e-5, atol=1e-5)
    assert torch.equal(sums.count, valid.sum(-1).T.float()) and not valid[0, 1].any()
    torch.testing.assert_close(log_p_edge_sad_grid(sums, 0.2, per_camera), log_p_edge_sad(g_ref, valid, 0.2, per_camera),
                               rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(log_p_edge_ssd_grid(sums, 0.2, per_camera), log_p_edge_ssd(g_ref, valid, 0.2, per_camera),
                               rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("per_camera", [True, False])
def test_grid_cues_with_every_point_inside(per_camera):
    maps, uv, _ = points_and_maps(2)
    uv = uv.clamp(min=0.0) % torch.tensor([15.0, 11.0])  # all inside the 16 x 12 image
    g_ref = sample_map(maps, uv)
    sums = read_edge_sums(maps, as_grids(uv, 12, 16), inside=torch.tensor(True), num_points=30, squares=True)
    assert sums.count == 30
    torch.testing.assert_close(log_p_edge_sad_grid(sums, 0.2, per_camera), log_p_edge_sad(g_ref, None, 0.2, per_camera),
                               rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(log_p_edge_ssd_grid(sums, 0.2, per_camera), log_p_edge_ssd(g_ref, None, 0.2, per_camera),
                               rtol=1e-5, atol=1e-4)


def test_read_edge_sums_checks_its_inputs():
    maps = torch.rand(2, 1, 8, 8)
    with pytest.raises(ValueError, match=r"\[C, P, N, 2\]"):
        read_edge_sums(maps, [torch.zeros(3, 4, 5, 2)])
    with pytest.raises(ValueError, match="mode"):
        read_edge_sums(maps, [torch.zeros(2, 4, 5, 2)], "bicubic")
    with pytest.raises(ValueError, match="num_points"):
        read_edge_sums(maps, [torch.zeros(2, 4, 5, 2)], inside=torch.tensor(True))
    with pytest.raises(ValueError, match="squares"):
        log_p_edge_ssd_grid(read_edge_sums(maps, [torch.zeros(2, 4, 5, 2)]), 0.2)
