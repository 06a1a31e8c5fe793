"""Distance cues (Eq. 5 and Eq. 9) against loops."""

import itertools

import pytest
import torch

from cue_refs import single_thread  # noqa: F401 (autouse fixture)

from torchmocap.cues import log_p_distance, log_p_distance_missing


def test_eq5_matches_reference():
    g = torch.Generator().manual_seed(0)
    f = torch.randn(4, 3, generator=g, dtype=torch.float64)
    c = torch.randn(3, generator=g, dtype=torch.float64)
    ref = [-sum((float(f[i, k]) - float(c[k])) ** 2 for k in range(3)) / (2 * 0.5**2) for i in range(4)]
    torch.testing.assert_close(log_p_distance(f, c, 0.5), torch.tensor(ref, dtype=torch.float64))
    fk = torch.randn(4, 2, 3, generator=g, dtype=torch.float64)
    ck = torch.randn(2, 3, generator=g, dtype=torch.float64)
    refk = [-sum((float(fk[i, j, k]) - float(ck[j, k])) ** 2 for j in range(2) for k in range(3)) / 2
            for i in range(4)]
    torch.testing.assert_close(log_p_distance(fk, ck, 1.0), torch.tensor(refk, dtype=torch.float64))


def _ref_eq9(f, c, present, sigma, depth_weight=1.0):
    out = []
    w = (1.0, 1.0, depth_weight)
    for i in range(f.shape[0]):
        num = sum(sum(w[k] * (float(f[i, j, k]) - float(c[j, k])) ** 2 for k in range(3))
                  for j in range(3) if present[j])
        den = sum(bool(p) for p in present)
        out.append(0.0 if den == 0 else -num / den / (2 * sigma**2))
    return torch.tensor(out, dtype=torch.float64)


@pytest.mark.parametrize("present", list(itertools.product([False, True], repeat=3)))
def test_eq9_matches_reference_for_every_missing_pattern(present):
    g = torch.Generator().manual_seed(1)
    f = torch.randn(5, 3, 3, generator=g, dtype=torch.float64) * 100
    c = torch.randn(3, 3, generator=g, dtype=torch.float64) * 100
    p = torch.tensor(present)
    got = log_p_distance_missing(f, c, p, 60.0)
    torch.testing.assert_close(got, _ref_eq9(f, c, present, 60.0))
    if not any(present):
        assert torch.equal(got, torch.zeros(5, dtype=torch.float64))
    # positions of missing blobs do not matter
    c2 = torch.where(p.unsqueeze(-1), c, torch.full_like(c, 1e6))
    torch.testing.assert_close(log_p_distance_missing(f, c2, p, 60.0), got)


@pytest.mark.parametrize("depth_weight", [0.1, 0.5])
def test_eq9_depth_weight_scales_only_the_z_term(depth_weight):
    g = torch.Generator().manual_seed(3)
    f = torch.randn(6, 3, 3, generator=g, dtype=torch.float64) * 100
    c = torch.randn(3, 3, generator=g, dtype=torch.float64) * 100
    p = torch.tensor([True, False, True])
    got = log_p_distance_missing(f, c, p, 60.0, depth_weight)
    torch.testing.assert_close(got, _ref_eq9(f, c, [True, False, True], 60.0, depth_weight))
    # a pure depth offset costs depth_weight times what the same lateral offset costs
    f0 = torch.zeros(1, 3, 3, dtype=torch.float64)
    cz = torch.tensor([[0.0, 0, 50], [0, 0, 50], [0, 0, 50]], dtype=torch.float64)
    cx = cz[:, [2, 1, 0]]
    ones = torch.ones(3, dtype=torch.bool)
    ratio = log_p_distance_missing(f0, cz, ones, 60.0, depth_weight) / log_p_distance_missing(f0, cx, ones, 60.0, depth_weight)
    assert ratio.item() == pytest.approx(depth_weight)


def test_eq9_normalises_by_the_number_of_present_blobs():
    f = torch.zeros(1, 3, 3)
    c = torch.tensor([[10.0, 0, 0], [10.0, 0, 0], [10.0, 0, 0]])
    one = log_p_distance_missing(f, c, torch.tensor([True, False, False]), 10.0)
    three = log_p_distance_missing(f, c, torch.tensor([True, True, True]), 10.0)
    assert one.item() == pytest.approx(-0.5) and three.item() == pytest.approx(-0.5)


def test_eq9_batched_sequences():
    g = torch.Generator().manual_seed(2)
    f = torch.randn(2, 4, 3, 3, generator=g, dtype=torch.float64)
    c = torch.randn(2, 1, 3, 3, generator=g, dtype=torch.float64)
    present = torch.tensor([[[True, False, True]], [[False, False, False]]])
    got = log_p_distance_missing(f, c, present, 1.0)
    assert got.shape == (2, 4)
    for s in range(2):
        torch.testing.assert_close(got[s], _ref_eq9(f[s], c[s, 0], present[s, 0].tolist(), 1.0))
