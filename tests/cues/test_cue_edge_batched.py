"""Map sampling with one map set per sequence (maps ``[S, C, 1, H, W]``, batched evaluation):
every block of particle rows reads its own sequence's maps, exactly as one call per sequence."""

import pytest
import torch

from cue_refs import single_thread  # noqa: F401 (autouse fixture)
from torchmocap.cues import (CueConfig, CueInputs, evaluate_log_likelihood, log_p_edge_search, log_p_region,
                             parse_likelihood, pixels_to_grid, sample_grid, sample_map)

S, C, H, W = 3, 2, 5, 7


def _maps(s=S, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(s, C, 1, H, W, generator=g, dtype=dtype)


def _uv(rows, p=9, seed=1, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    uv = torch.rand(rows, C, p, 2, generator=g, dtype=dtype) * torch.tensor([W + 4.0, H + 4.0], dtype=dtype) - 2.0
    uv[0, 0, 0] = torch.tensor([W - 0.3, H - 0.6])  # inside the last pixel: reads a fraction
    uv[-1, 1, 0] = torch.tensor([1e6, -1e6])  # far outside: 0, never a neighbour's pixel
    return uv


def _per_sequence(fn, maps, *points):
    """fn called once per sequence on its block of rows, concatenated."""
    n = points[0].shape[0] // maps.shape[0]
    return torch.cat([fn(maps[s], *(x[s * n:(s + 1) * n] for x in points)) for s in range(maps.shape[0])])


@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_grouped_sample_map_equals_one_call_per_sequence(mode):
    maps, uv = _maps(), _uv(S * 4)
    got = sample_map(maps, uv, mode)
    assert got.shape == (S * 4, C, 9)
    torch.testing.assert_close(got, _per_sequence(lambda m, x: sample_map(m, x, mode), maps, uv), rtol=0, atol=0)
    assert got[-1, 1, 0] == 0
    # [S, N, C, P, 2] rows give the same values with the S axis kept
    torch.testing.assert_close(sample_map(maps, uv.reshape(S, 4, C, 9, 2), mode), got.reshape(S, 4, C, 9))


def test_grouped_sample_map_non_contiguous_points_float32():
    """The edge sampler's points are a permuted view of [P, 2, N, C] storage."""
    maps = _maps(dtype=torch.float32)
    uv = _uv(S * 5, dtype=torch.float32)
    strided = uv.permute(2, 3, 0, 1).contiguous().permute(2, 3, 0, 1)
    assert not strided.is_contiguous() and torch.equal(strided, uv)
    torch.testing.assert_close(sample_map(maps, strided), _per_sequence(sample_map, maps, uv), rtol=0, atol=0)


def test_grouped_sample_grid_equals_grouped_sample_map():
    maps, uv = _maps(), _uv(S * 2)
    grid = pixels_to_grid(uv, H, W)
    torch.testing.assert_close(sample_grid(maps, grid), sample_map(maps, uv))
    torch.testing.assert_close(sample_grid(maps, grid), _per_sequence(sample_grid, maps, grid), rtol=0, atol=0)


def test_one_sequence_equals_plain_maps():
    maps, uv = _maps(s=1), _uv(4)
    torch.testing.assert_close(sample_map(maps, uv), sample_map(maps[0], uv), rtol=0, atol=0)


def test_grouped_rejects_bad_shapes():
    with pytest.raises(ValueError, match="multiple of the 3 sequences"):
        sample_map(_maps(), _uv(4))
    with pytest.raises(ValueError, match="cameras"):
        sample_map(_maps()[:, :1], _uv(S))
    with pytest.raises(ValueError, match=r"\[S, C, 1, H, W\]"):
        sample_map(torch.rand(S, C, 2, H, W), _uv(S))


def test_grouped_gradcheck_bilinear():
    maps = _maps(s=2)
    uv = (_uv(4, p=3).clamp(-0.8, 5.8).floor() + 0.37).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: sample_map(maps, x, "bilinear"), (uv,))


def test_grouped_eq1_search_equals_one_call_per_sequence():
    g = torch.Generator().manual_seed(5)
    edge_map = (torch.rand(S, C, 1, H, W, generator=g) > 0.6).double()
    uv = _uv(S * 6)
    normal = torch.nn.functional.normalize(torch.randn(S * 6, C, 9, 2, generator=g, dtype=torch.float64), dim=-1)
    valid = torch.rand(S * 6, C, 9, generator=g) > 0.2

    def one(m, x, n, v):
        return log_p_edge_search(m, x, n, v, search_px=2, mu_px=2.0, sigma=1.0)

    want = _per_sequence(one, edge_map, uv, normal, valid)
    for chunk in (128, 4, 1):  # chunks of the S * N rows, all sequences together
        got = log_p_edge_search(edge_map, uv, normal, valid, search_px=2, mu_px=2.0, sigma=1.0, chunk=chunk)
        torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_grouped_region_cue_equals_one_call_per_sequence():
    shirt = (_maps(seed=7) > 0.5).double()
    ruv = _uv(S * 3, p=6, seed=8)
    want = _per_sequence(lambda m, x: log_p_region(m, x, None, 0.15), shirt, ruv)
    torch.testing.assert_close(log_p_region(shirt, ruv, None, 0.15), want, rtol=0, atol=0)


@pytest.mark.parametrize("likelihood", ["eq6+eq9", "eq2+eq3", "eq1"])
def test_fused_likelihood_with_grouped_maps(likelihood):
    """evaluate_log_likelihood on S sequences at once: maps [S, C, 1, H, W], particle rows
    [S * N, ...], blobs repeated per particle row; equals one evaluation per sequence."""
    n = 4
    g = torch.Generator().manual_seed(11)
    maps, shirt = _maps(seed=2), (_maps(seed=3) > 0.5).double()
    uv, ruv = _uv(S * n, seed=4), _uv(S * n, p=5, seed=6)
    normal = torch.nn.functional.normalize(torch.randn(S * n, C, 9, 2, generator=g, dtype=torch.float64), dim=-1)
    valid = torch.rand(S * n, C, 9, generator=g) > 0.2
    model_pts = torch.randn(S * n, 3, 3, generator=g, dtype=torch.float64) * 100
    blobs = torch.randn(S, 3, 3, generator=g, dtype=torch.float64) * 100
    present = torch.tensor([[True, True, False], [False, False, False], [True, False, True]])
    cfg = CueConfig(likelihood=likelihood)
    terms = parse_likelihood(likelihood)

    def inputs(s):  # the rows of sequence s (None: all, grouped)
        rows = slice(None) if s is None else slice(s * n, (s + 1) * n)
        pos = blobs.repeat_interleave(n, 0) if s is None else blobs[s]
        pres = present.repeat_interleave(n, 0) if s is None else present[s]
        return CueInputs(maps=maps if s is None else maps[s], shirt=shirt if s is None else shirt[s],
                         edge_uv=uv[rows], edge_normal=normal[rows], edge_valid=valid[rows], region_uv=ruv[rows],
                         model_points_mm=model_pts[rows], blob_positions_mm=pos, blob_present=pres)

    got = evaluate_log_likelihood(cfg, terms, inputs(None))
    want = torch.cat([evaluate_log_likelihood(cfg, terms, inputs(s)) for s in range(S)])
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)
