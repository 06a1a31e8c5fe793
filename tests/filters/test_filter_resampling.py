"""Resamplers and the effective sample size."""

import math

import pytest
import torch

from filter_threads import single_thread  # noqa: F401 (autouse fixture)

from torchmocap.filters import (
    effective_sample_size,
    gather_particles,
    multinomial_resample,
    normalized_weights,
    systematic_resample,
)

# Upper 0.1 % critical value of the chi-square distribution with 9 degrees of freedom (10 bins):
# 27.877, from the NIST/SEMATECH e-Handbook of Statistical Methods, section 1.3.6.7.4
# ("Critical Values of the Chi-Square Distribution"). Under H0 a correct resampler exceeds it
# with probability 0.001; the seeds are fixed, so the tests are deterministic.
CHI2_CRIT_DOF9_P001 = 27.877

WEIGHTS = torch.tensor([0.02, 0.05, 0.08, 0.10, 0.15, 0.20, 0.12, 0.09, 0.11, 0.08], dtype=torch.float64)


def _chi2(counts, expected):
    return float(((counts - expected) ** 2 / expected).sum())


def test_multinomial_chi_square():
    gen = torch.Generator().manual_seed(0)
    m = 20000
    idx = multinomial_resample(WEIGHTS.log(), gen, num=m)
    counts = torch.bincount(idx, minlength=10).double()
    assert _chi2(counts, m * WEIGHTS) < CHI2_CRIT_DOF9_P001
    # the test can fail: against the wrong weights (reversed) the statistic is huge
    assert _chi2(counts, m * WEIGHTS.flip(0)) > 10 * CHI2_CRIT_DOF9_P001


def test_systematic_chi_square_over_many_rows():
    # R independent rows (one offset each) of M = 100 draws: the pooled counts must match R M w.
    # Systematic resampling has a lower variance than multinomial, so the multinomial critical
    # value is conservative; a bias (e.g. an off-by-one in the search) shows up as a huge value.
    gen = torch.Generator().manual_seed(1)
    r, m = 200, 100
    idx = systematic_resample(WEIGHTS.log().expand(r, 10), gen, num=m)
    assert idx.shape == (r, m)
    counts = torch.bincount(idx.reshape(-1), minlength=10).double()
    assert _chi2(counts, r * m * WEIGHTS) < CHI2_CRIT_DOF9_P001


@pytest.mark.parametrize("seed", range(5))
def test_systematic_counts_are_floor_or_ceil(seed):
    gen = torch.Generator().manual_seed(seed)
    w = torch.rand(3, 50, generator=gen, dtype=torch.float64) ** 3
    num = 37
    idx = systematic_resample(w.log(), gen, num=num)
    for row in range(3):
        counts = torch.bincount(idx[row], minlength=50).double()
        expected = num * w[row] / w[row].sum()
        assert counts.sum() == num
        assert ((counts >= expected.floor() - 1e-9) & (counts <= expected.ceil() + 1e-9)).all()
        assert (idx[row][1:] >= idx[row][:-1]).all()  # sorted: evenly spaced positions


@pytest.mark.parametrize("resampler", [systematic_resample, multinomial_resample])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_never_picks_zero_weight(resampler, dtype):
    gen = torch.Generator().manual_seed(2)
    n = 64
    log_w = torch.randn(20, n, generator=gen, dtype=dtype) * 3
    zero = torch.rand(20, n, generator=gen) < 0.6
    zero[:, 0] = True  # first, last and trailing particles without weight
    zero[:, -5:] = True
    zero[:, 1] = False
    log_w = torch.where(zero, torch.tensor(-math.inf, dtype=dtype), log_w)
    log_w[3, 10] = float("nan")  # NaN counts as zero weight
    zero[3, 10] = True
    for _ in range(10):
        idx = resampler(log_w, gen)
        assert not torch.gather(zero, 1, idx).any()


def test_one_particle_gets_everything():
    gen = torch.Generator().manual_seed(3)
    log_w = torch.full((1, 100), -math.inf)
    log_w[0, 57] = -1e4
    assert (systematic_resample(log_w, gen) == 57).all()
    assert (multinomial_resample(log_w, gen) == 57).all()


def test_all_zero_weights_resample_uniformly():
    gen = torch.Generator().manual_seed(4)
    idx = systematic_resample(torch.full((2, 8), -math.inf), gen)
    assert torch.equal(idx, torch.arange(8).expand(2, 8))
    assert torch.isfinite(normalized_weights(torch.full((8,), -math.inf))).all()


def test_effective_sample_size():
    gen = torch.Generator().manual_seed(5)
    log_w = torch.randn(4, 30, generator=gen, dtype=torch.float64) * 2
    w = log_w.exp()
    torch.testing.assert_close(effective_sample_size(log_w), w.sum(-1) ** 2 / (w**2).sum(-1))
    torch.testing.assert_close(effective_sample_size(log_w + 1000.0), effective_sample_size(log_w))
    assert effective_sample_size(torch.zeros(30)).item() == pytest.approx(30)
    one_hot = torch.full((30,), -math.inf)
    one_hot[4] = 0.0
    assert effective_sample_size(one_hot).item() == pytest.approx(1.0)


def test_gather_particles_batched():
    q = torch.arange(2 * 4 * 3.0).reshape(2, 4, 3)
    idx = torch.tensor([[3, 3, 0], [1, 2, 2]])
    got = gather_particles(q, idx)
    assert got.shape == (2, 3, 3)
    assert torch.equal(got[0, 0], q[0, 3]) and torch.equal(got[1, 2], q[1, 2])
