"""Edge cues (Eq. 1, 2, 6) and map sampling against slow float64 references."""

import math

import pytest
import torch

from cue_refs import combine, nearest, read, single_thread  # noqa: F401 (autouse fixture)
from torchmocap.cues import (
    log_p_edge_sad,
    log_p_edge_search,
    log_p_edge_ssd,
    pixels_to_grid,
    sample_grid,
    sample_map,
)

H, W = 5, 7


def _maps(c=2, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(c, 1, H, W, generator=g, dtype=dtype)


def _uv(n=3, c=2, p=9, seed=1, dtype=torch.float64):
    """Points spread over and around the image (about a third outside), plus fixed awkward ones."""
    g = torch.Generator().manual_seed(seed)
    uv = torch.rand(n, c, p, 2, generator=g, dtype=dtype)
    uv = uv * torch.tensor([W + 4.0, H + 4.0], dtype=dtype) - 2.0
    uv[0, 0, 0] = torch.tensor([-0.3, 2.2])  # half a pixel outside, left: partially read
    uv[0, 0, 1] = torch.tensor([W - 0.6, H - 0.7])  # inside the last pixel, near the corner
    uv[0, 1, 0] = torch.tensor([-1.5, 2.0])  # entirely outside: 0
    uv[0, 1, 1] = torch.tensor([1e6, -1e6])  # far outside: 0
    return uv


def _reference_sample(maps, uv, mode):
    n, c, p, _ = uv.shape
    out = torch.zeros(n, c, p, dtype=torch.float64)
    for i in range(n):
        for k in range(c):
            for m in range(p):
                out[i, k, m] = read(maps[k, 0], float(uv[i, k, m, 0]), float(uv[i, k, m, 1]), mode)
    return out


@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_sample_map_matches_reference(mode):
    maps, uv = _maps(), _uv()
    got = sample_map(maps, uv, mode)
    assert got.shape == (3, 2, 9)
    torch.testing.assert_close(got, _reference_sample(maps, uv, mode), rtol=0, atol=1e-12)
    assert got[0, 1, 0] == 0 and got[0, 1, 1] == 0
    assert 0 < got[0, 0, 0] < maps[0, 0, 2:4, 0].max()  # half-outside point reads a fraction


def test_sample_map_float32_and_batch_axes():
    maps, uv = _maps(), _uv(n=4)
    ref = _reference_sample(maps, uv, "bilinear")
    got = sample_map(maps.float(), uv.float().reshape(2, 2, 2, 9, 2), "bilinear")
    assert got.shape == (2, 2, 2, 9) and got.dtype == torch.float32
    torch.testing.assert_close(got.reshape(4, 2, 9).double(), ref, rtol=0, atol=1e-5)


def test_sample_grid_equals_sample_map():
    maps, uv = _maps(), _uv()
    grid = pixels_to_grid(uv, H, W)
    torch.testing.assert_close(grid[..., 0], (2 * uv[..., 0] + 1) / W - 1)
    torch.testing.assert_close(sample_grid(maps, grid), sample_map(maps, uv))


def test_sample_map_rejects_bad_shapes():
    with pytest.raises(ValueError, match="cameras"):
        sample_map(_maps(c=2), _uv(c=3))
    with pytest.raises(ValueError, match=r"\[C, 1, H, W\]"):
        sample_map(torch.rand(2, H, W), _uv())
    with pytest.raises(ValueError, match="mode"):
        sample_map(_maps(), _uv(), "bicubic")


def test_sample_map_gradcheck_bilinear():
    maps = _maps()
    # Points inside and at the border, away from integer coordinates (bilinear has kinks there).
    uv = (_uv(n=2, p=4).clamp(-0.8, 5.8).floor() + 0.37).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: sample_map(maps, x, "bilinear"), (uv,))


def test_gradient_flows_to_uv_through_eq6():
    maps = _maps(dtype=torch.float32)
    uv = (_uv(n=2, p=6, dtype=torch.float32).clamp(0.2, 3.8) + 0.13).requires_grad_(True)
    valid = torch.ones(2, 2, 6, dtype=torch.bool)
    valid[1, 0, :3] = False
    log_p_edge_sad(sample_map(maps, uv), valid, sigma_g=0.15).sum().backward()
    grad = uv.grad
    assert torch.isfinite(grad).all()
    assert (grad[1, 0, :3] == 0).all()  # invalid points get no gradient
    assert (grad[valid].abs().sum(-1) > 0).all()  # every valid point moves the cue


def _random_g_valid(seed=3):
    g = torch.Generator().manual_seed(seed)
    vals = torch.rand(4, 2, 6, generator=g, dtype=torch.float64)
    valid = torch.rand(4, 2, 6, generator=g) > 0.3
    valid[1, 0] = False  # one camera without valid points
    valid[2] = False  # one particle without any valid point
    valid[3] = True
    return vals, valid


def _ref_edge(vals, valid, sigma, per_camera, kind):
    out = []
    for i in range(vals.shape[0]):
        if kind == "ssd":
            terms = [[(1 - float(x)) ** 2 for x in vals[i, c]] for c in range(vals.shape[1])]
            mean = combine(terms, valid[i].tolist(), per_camera, empty=1.0)
        else:  # SAD: 1 - mean g per camera (mean g = 0 without valid points)
            terms = [[float(x) for x in vals[i, c]] for c in range(vals.shape[1])]
            ncam = vals.shape[1] if per_camera else 1
            mean = ncam - combine(terms, valid[i].tolist(), per_camera, empty=0.0)
        out.append(-mean / (2 * sigma**2))
    return torch.tensor(out, dtype=torch.float64)


@pytest.mark.parametrize("per_camera", [True, False])
def test_eq2_ssd_matches_reference(per_camera):
    vals, valid = _random_g_valid()
    got = log_p_edge_ssd(vals, valid, 0.2, per_camera)
    torch.testing.assert_close(got, _ref_edge(vals, valid, 0.2, per_camera, "ssd"))
    # a particle without valid points gets the worst value (g = 0 everywhere)
    ncam = 2 if per_camera else 1
    assert got[2] == pytest.approx(-ncam / (2 * 0.2**2))
    assert (got >= got[2] - 1e-12).all()


@pytest.mark.parametrize("per_camera", [True, False])
def test_eq6_sad_matches_reference(per_camera):
    vals, valid = _random_g_valid()
    got = log_p_edge_sad(vals, valid, 0.2, per_camera)
    torch.testing.assert_close(got, _ref_edge(vals, valid, 0.2, per_camera, "sad"))
    assert (got >= got[2] - 1e-12).all()


def test_eq2_eq6_perfect_match_is_zero():
    g = torch.ones(2, 2, 5)
    assert torch.equal(log_p_edge_ssd(g, None, 0.15), torch.zeros(2))
    assert torch.equal(log_p_edge_sad(g, None, 0.15), torch.zeros(2))


def _ref_search(edge_map, uv, normal, valid, delta, mu, sigma, thr, per_camera):
    n, c, p, _ = uv.shape
    out = []
    for i in range(n):
        terms = []
        for k in range(c):
            row = []
            for m in range(p):
                best = None
                for off in range(-delta, delta + 1):
                    u = float(uv[i, k, m, 0] + off * normal[i, k, m, 0])
                    v = float(uv[i, k, m, 1] + off * normal[i, k, m, 1])
                    if nearest(edge_map[k, 0], u, v) > thr and (best is None or abs(off) < best):
                        best = abs(off)
                row.append(mu**2 if best is None else min(best**2, mu**2))
            terms.append(row)
        out.append(-combine(terms, valid[i].tolist(), per_camera, empty=mu**2) / (2 * sigma**2))
    return torch.tensor(out, dtype=torch.float64)


@pytest.mark.parametrize("per_camera", [True, False])
@pytest.mark.parametrize("mu", [3.0, 1.5])
def test_eq1_search_matches_reference(per_camera, mu):
    g = torch.Generator().manual_seed(5)
    edge_map = (torch.rand(2, 1, H, W, generator=g, dtype=torch.float64) > 0.8).double()
    uv = _uv(n=3, p=8, seed=6)
    ang = torch.rand(3, 2, 8, generator=g, dtype=torch.float64) * 2 * math.pi
    normal = torch.stack((ang.cos(), ang.sin()), -1)
    valid = torch.rand(3, 2, 8, generator=g) > 0.2
    valid[1, 1] = False
    got = log_p_edge_search(edge_map, uv, normal, valid, 3, mu, 1.0, 0.5, per_camera)
    ref = _ref_search(edge_map, uv, normal, valid, 3, mu, 1.0, 0.5, per_camera)
    torch.testing.assert_close(got, ref)
    # particles processed in chunks give the same values
    chunked = log_p_edge_search(edge_map, uv, normal, valid, 3, mu, 1.0, 0.5, per_camera, chunk=2)
    torch.testing.assert_close(chunked, got)


def test_eq1_hand_example():
    edge_map = torch.zeros(1, 1, 20, 20)
    edge_map[0, 0, :, 10] = 1.0  # a vertical edge at column 10
    uv = torch.tensor([[[[7.0, 5.0], [10.0, 5.0], [7.0, 5.0], [30.0, 5.0]]]])
    normal = torch.tensor([[[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]]])
    valid = torch.ones(1, 1, 4, dtype=torch.bool)
    # distances: 3, 0, none (normal parallel to the edge) -> mu, outside the image -> mu
    got = log_p_edge_search(edge_map, uv, normal, valid, search_px=4, mu_px=4.0, sigma=2.0)
    expected = -((9 + 0 + 16 + 16) / 4) / (2 * 4.0)
    assert got.item() == pytest.approx(expected)
    # with delta = 2 the edge at distance 3 is not found either
    got2 = log_p_edge_search(edge_map, uv, normal, valid, search_px=2, mu_px=4.0, sigma=2.0)
    assert got2.item() == pytest.approx(-((16 + 0 + 16 + 16) / 4) / 8.0)
