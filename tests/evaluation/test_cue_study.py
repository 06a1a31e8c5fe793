"""Tests of the 1-D cue study (paper Section 3.2): likelihoods, their shapes, the filter."""

import dataclasses
import math

import pytest
import torch

from torchmocap.evaluation.cue_study import (
    CueStudyConfig,
    condensation_1d,
    iterations_to_goal,
    log_likelihood_d,
    log_likelihood_g,
    log_likelihood_r,
    make_observation,
    region_prefix_sums,
    sample_row,
)

CFG = CueStudyConfig()  # the paper's values: k = 70, sigma_g = sigma_r = sqrt 5, sigma_d = 0.1
GOAL, K = CFG.goal, CFG.k
# the settings in which p_g's selection is strong enough to show the paper's Fig. 6 behaviour
SHARP = dataclasses.replace(CFG, sigma_g=math.sqrt(0.05), sigma_r=math.sqrt(0.05))


@pytest.fixture(scope="module")
def obs():
    return make_observation(CFG)


def _t(*v):
    return torch.tensor(v, dtype=torch.float64)


def test_observation(obs):
    fg = obs.foreground
    assert fg.sum() == K + 1  # pixels goal - 35 .. goal + 35
    assert fg[int(GOAL - K / 2)] == 1 and fg[int(GOAL - K / 2) - 1] == 0
    assert obs.c == GOAL
    # spread gradient: 1 at the two boundary pixels, exp(-d^2 / 2) at d px from them
    g = obs.gradient
    for e in (GOAL - K / 2, GOAL + K / 2):
        for d in (-3, -2, -1, 0, 1, 2):
            want = math.exp(-0.5 * d * d) if abs(d) <= CFG.spread_radius else 0.0
            assert float(g[int(e) + d]) == pytest.approx(want, abs=1e-12)
    assert float(g[int(GOAL)]) == 0.0


def test_log_likelihood_g_hand_formula(obs):
    # Eq. 2 with M_g = 2: log p_g = -sum_m (1 - g_m)^2 / (2 sigma_g^2 M_g) = -SSD / 20
    g15 = 0.5 * math.exp(-0.5) + 0.5 * math.exp(-2.0)  # edge points 1.5 px off the spikes
    cases = {
        GOAL: 0.0,
        GOAL + 1.5: -2 * (1 - g15) ** 2 / 20,
        GOAL - 1.0: -2 * (1 - math.exp(-0.5)) ** 2 / 20,
        GOAL + 10.0: -2.0 / 20,  # both edge points on zero gradient
        GOAL - K: -1.0 / 20,  # right model edge on the left image edge
        GOAL + K + 0.5: -(1 + (0.5 - 0.5 * math.exp(-0.5)) ** 2) / 20,  # linear interpolation
    }
    got = log_likelihood_g(obs, _t(*cases), CFG)
    torch.testing.assert_close(got, _t(*cases.values()), rtol=0, atol=1e-12)


def test_log_likelihood_r_hand_formula(obs):
    # Eq. 3 with M_r = k + 1 = 71 samples: log p_r = -SSD / (2 * 5 * 71). A model shifted by
    # d = n + f (0 <= f < 1) has n samples on background and one sample at 1 - f: SSD = n + f^2.
    m_r = K + 1
    cases = {GOAL: 0.0, GOAL + 3.25: 3 + 0.25**2, GOAL - 0.5: 0.25, GOAL + 40.7: 40 + 0.7**2,
             GOAL - 80.0: m_r, GOAL - 71.0: m_r, GOAL + 70.0: m_r - 1}
    got = log_likelihood_r(obs, _t(*cases), CFG)
    want = -_t(*cases.values()) / (2 * 5 * m_r)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)


def test_log_likelihood_r_fast_form_equals_direct_sum(obs):
    # the prefix-sum form against the plain sum over the M_r interpolated samples,
    # for the binary row and for a random non-binary row
    gen = torch.Generator().manual_seed(1)
    x = GOAL + 120 * (2 * torch.rand(200, generator=gen, dtype=torch.float64) - 1)
    j = torch.arange(int(K) + 1, dtype=torch.float64)
    rand_row = torch.rand(CFG.width, generator=gen, dtype=torch.float64)
    for row in (obs.foreground, rand_row):
        o = dataclasses.replace(obs, foreground=row, _bg_prefix=region_prefix_sums(row))
        r = sample_row(row, x[:, None] - K / 2 + j)
        want = -((1 - r) ** 2).sum(-1) / (2 * CFG.sigma_r**2 * (K + 1))
        torch.testing.assert_close(log_likelihood_r(o, x, CFG), want, rtol=0, atol=1e-11)


def test_log_likelihood_d_hand_formula(obs):
    # Eq. 5: log p_d = -(x - c)^2 / (2 * 0.1^2)
    x = _t(GOAL, GOAL + 0.3, GOAL - 2.0, GOAL + 80.0)
    want = _t(0.0, -0.09 / 0.02, -4.0 / 0.02, -6400.0 / 0.02)
    torch.testing.assert_close(log_likelihood_d(obs, x, CFG), want, rtol=1e-12, atol=1e-12)


def _local_maxima(x, v):
    v = torch.round(v * 1e9) / 1e9
    m = (v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:])
    return x[1:-1][m] - GOAL


def test_pg_peaks_at_goal_and_aliases_at_plus_minus_k(obs):
    x = GOAL + torch.arange(-10000, 10001, dtype=torch.float64) / 100  # goal ± 100, 0.01 px
    lg = log_likelihood_g(obs, x, CFG)
    i = int(lg.argmax())
    assert float(x[i]) == GOAL and float(lg[i]) == 0.0
    assert (lg[torch.arange(len(x)) != i] < 0).all()  # the peak is unique
    torch.testing.assert_close(_local_maxima(x, lg), _t(-K, 0.0, K), rtol=0, atol=1e-9)
    # the aliases are real local maxima: above their surroundings, below the goal
    for s in (-1, 1):
        alias = log_likelihood_g(obs, _t(GOAL + s * K), CFG)
        near = log_likelihood_g(obs, _t(GOAL + s * K - 3, GOAL + s * K + 3), CFG)
        assert (alias > near).all() and alias < 0
    # p_d has a single maximum and falls monotonically with the distance from the goal
    ld = log_likelihood_d(obs, x, CFG)
    torch.testing.assert_close(_local_maxima(x, ld), _t(0.0), rtol=0, atol=1e-9)
    right = ld[x >= GOAL]
    assert (right[1:] < right[:-1]).all()


def _run(obs, cue, dx0, seeds, n_iter, cfg, seed=0):
    gen = torch.Generator().manual_seed(seed)
    x0 = torch.full((seeds,), GOAL - dx0, dtype=torch.float64)
    return condensation_1d(obs, cue, x0, n_iter, cfg, gen)


def test_from_dx80_pd_converges_and_pg_does_not(obs):
    est_d = _run(obs, "d", 80.0, 16, 42, CFG)
    est_g = _run(obs, "g", 80.0, 16, 42, CFG)
    it_d = iterations_to_goal(est_d, GOAL, cap=40)
    it_g = iterations_to_goal(est_g, GOAL, cap=40)
    assert (it_d < 40).all(), it_d  # p_d has the global view: ~16 iterations from 80 px
    assert (it_g == 40).all(), it_g  # p_g never sees the goal from there
    assert ((est_g[-1] - GOAL).abs() > 20).all()


def test_from_dx80_sharp_pg_converges_to_the_alias():
    # with sigma_g^2 = 0.05 (selection strong enough), p_g locks onto the wrong local maximum
    # x = goal - k, matching the model's right edge with the square's left edge (paper, Fig. 6)
    obs = make_observation(SHARP)
    est = _run(obs, "g", 80.0, 16, 40, SHARP)
    assert ((est[-1] - (GOAL - K)).abs() < 2).all(), est[-1]


def test_iterations_to_goal_definition():
    est = _t(5.0, 0.5, 2.0, 0.5, 0.2, 0.1, 0.0, 0.0)[:, None] + GOAL
    assert int(iterations_to_goal(est, GOAL, tol=1.0, hold=3, cap=5)[0]) == 3
    assert int(iterations_to_goal(est, GOAL, tol=1.0, hold=3, cap=3)[0]) == 3  # not found
    assert int(iterations_to_goal(est, GOAL, tol=0.05, hold=2, cap=6)[0]) == 6


def test_condensation_is_seeded_and_batched(obs):
    a = _run(obs, "r", 15.0, 8, 10, CFG, seed=3)
    b = _run(obs, "r", 15.0, 8, 10, CFG, seed=3)
    c = _run(obs, "r", 15.0, 8, 10, CFG, seed=4)
    assert a.shape == (11, 8)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert (a[0] == GOAL - 15).all()
    assert not torch.equal(a[:, 0], a[:, 1])  # the batch members are independent runs
