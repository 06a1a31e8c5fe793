"""Condensation and annealed particle filter steps."""

import dataclasses
import math

import pytest
import torch

from filter_threads import single_thread  # noqa: F401 (autouse fixture)

from torchmocap.filters import (
    FilterConfig,
    ParticleFilter,
    anneal_beta,
    annealed_step,
    effective_sample_size,
    estimate_above_mean,
    estimate_weighted_mean,
    propagate,
    step,
)


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def test_propagate_respects_limits():
    q = torch.tensor([[0.9, -0.9, 0.0]]).expand(5000, 3).contiguous()
    lower = torch.tensor([-1.0, -1.0, -math.inf])
    upper = torch.tensor([1.0, 1.0, math.inf])
    out = propagate(q, torch.tensor([0.5, 0.5, 0.5]), 2.0, lower, upper, _gen(0))
    assert (out >= lower).all() and (out <= upper).all()
    assert (out[:, 0] == 1.0).any() and (out[:, 1] == -1.0).any()  # it does hit and clamp
    assert out[:, 2].abs().max() > 2.0  # the unbounded DOF is not clamped


def test_propagate_noise_std_matches_sigma_times_amplification():
    # n = 20000 draws per DOF: the sample std has a standard error of sigma / sqrt(2 n), 0.5 %
    # of sigma; the bound of 3 % is 6 standard errors. The mean's standard error is
    # sigma / sqrt(n) = 0.7 % of sigma; bound 5 %.
    n = 20000
    sigma = torch.tensor([0.01, 1.0, 50.0], dtype=torch.float64)
    amp = 3.0
    q0 = torch.tensor([1.0, -2.0, 100.0], dtype=torch.float64)
    out = propagate(q0.expand(n, 3), sigma, amp, None, None, _gen(1))
    d = out - q0
    torch.testing.assert_close(d.std(0), sigma * amp, rtol=0.03, atol=0)
    assert (d.mean(0).abs() < 0.05 * sigma * amp).all()
    # the same generator seed gives the same noise, another seed other noise
    torch.testing.assert_close(propagate(q0.expand(n, 3), sigma, amp, None, None, _gen(1)), out)
    assert not torch.equal(propagate(q0.expand(n, 3), sigma, amp, None, None, _gen(2)), out)


def test_estimates_by_hand():
    q = torch.tensor([[0.0, 0.0], [2.0, 4.0], [4.0, 8.0], [10.0, -10.0]])
    w = torch.tensor([0.1, 0.2, 0.3, 0.4])
    # weighted mean: 0.1*0 + 0.2*2 + 0.3*4 + 0.4*10 = 5.6 ; 0 + 0.8 + 2.4 - 4 = -0.8
    torch.testing.assert_close(estimate_weighted_mean(q, w.log()), torch.tensor([5.6, -0.8]))
    # above the mean weight 0.25: particles 2 and 3, plain mean (IVT) -> (7, -1)
    torch.testing.assert_close(estimate_above_mean(q, w.log() + 7.0), torch.tensor([7.0, -1.0]))
    # all weights equal: the mean of all
    torch.testing.assert_close(estimate_above_mean(q, torch.zeros(4)), torch.tensor([4.0, 0.5]))
    # batched rows are independent
    qs = torch.stack((q, q.flip(0)))
    ws = torch.stack((w, w)).log()
    torch.testing.assert_close(estimate_above_mean(qs, ws), torch.tensor([[7.0, -1.0], [1.0, 2.0]]))
    torch.testing.assert_close(estimate_weighted_mean(qs, ws)[0], torch.tensor([5.6, -0.8]))


@pytest.mark.parametrize("alpha", [0.2, 0.5, 0.8])
def test_anneal_beta_hits_the_survival_rate(alpha):
    log_l = torch.randn(3, 500, generator=_gen(3)) * torch.tensor([[1.0], [100.0], [0.01]])
    beta = anneal_beta(log_l, alpha)
    assert beta.shape == (3,) and (beta > 0).all()
    ratio = effective_sample_size(beta.unsqueeze(-1) * log_l) / 500
    torch.testing.assert_close(ratio, torch.full((3,), alpha), rtol=0.02, atol=0)


def _two_bump_log_l(q):
    """Narrow global maximum at (1.5, -1), broader local one 3 nats lower at (-2, 2)."""
    main = -((q - torch.tensor([1.5, -1.0])) ** 2).sum(-1) / (2 * 0.15**2)
    side = -3.0 - ((q - torch.tensor([-2.0, 2.0])) ** 2).sum(-1) / (2 * 0.6**2)
    return torch.logaddexp(main, side)


def test_annealed_step_concentrates_on_the_global_maximum():
    gen = _gen(4)
    q = torch.rand(400, 2, generator=gen) * 8 - 4  # uniform over [-4, 4]^2
    lim = torch.tensor([4.0, 4.0])
    res = annealed_step(q, None, _two_bump_log_l, torch.tensor([0.4, 0.4]), -lim, lim, gen, layers=8, alpha=0.5)
    assert res.q.shape == (400, 2) and res.log_w.shape == (400,)
    torch.testing.assert_close(res.estimate, torch.tensor([1.5, -1.0]), atol=0.1, rtol=0)
    near = ((res.q - torch.tensor([1.5, -1.0])).norm(dim=-1) < 0.5).float().mean()
    assert near > 0.8
    torch.testing.assert_close(res.log_likelihood, _two_bump_log_l(res.q))


def test_annealed_one_layer_beta_one_is_plain_step():
    q = torch.randn(50, 3, generator=_gen(5))
    log_w = torch.randn(50, generator=_gen(6))
    fn = lambda x: -(x**2).sum(-1)  # noqa: E731
    sig = torch.full((3,), 0.2)
    a = step(q, log_w, fn, sig, None, None, _gen(7))
    b = annealed_step(q, log_w, fn, sig, None, None, _gen(7), layers=1, betas=[1.0])
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y)
    torch.testing.assert_close(a.log_w, fn(a.q))


def _target_fn(targets):
    """Row s of q[S, N, D] is scored against targets[s]."""
    return lambda q: -((q - targets.unsqueeze(-2)) ** 2).sum(-1) / (2 * 0.3**2)


def test_batched_single_row_equals_unbatched():
    q = torch.randn(64, 2, generator=_gen(8))
    log_w = torch.randn(64, generator=_gen(9))
    sig = torch.tensor([0.1, 0.3])
    tgt = torch.tensor([[0.5, -0.5]])
    for fn in (step, lambda *a, **k: annealed_step(*a, layers=3, **k)):
        one = fn(q, log_w, _target_fn(tgt[0]), sig, None, None, _gen(10))
        bat = fn(q[None], log_w[None], _target_fn(tgt), sig, None, None, _gen(10))
        for x, y in zip(one, bat):
            torch.testing.assert_close(y[0], x)


def test_batched_rows_do_not_mix():
    q = torch.randn(2, 64, 2, generator=_gen(11))
    log_w = torch.randn(2, 64, generator=_gen(12))
    sig = torch.tensor([0.1, 0.3])
    a = step(q, log_w, _target_fn(torch.tensor([[0.0, 0.0], [1.0, 1.0]])), sig, None, None, _gen(13))
    # change row 1's weights and likelihood: row 0 must not change (same random numbers)
    log_w2 = log_w.clone()
    log_w2[1] = torch.randn(64, generator=_gen(14)) * 10
    b = step(q, log_w2, _target_fn(torch.tensor([[0.0, 0.0], [-3.0, 2.0]])), sig, None, None, _gen(13))
    for x, y in zip(a, b):
        torch.testing.assert_close(x[0], y[0])
    assert not torch.allclose(a.estimate[1], b.estimate[1])


def test_batched_filters_track_their_own_targets():
    targets = torch.tensor([[1.0, -1.0], [-2.0, 0.5], [0.0, 3.0]])
    gen = _gen(15)
    q = torch.randn(3, 300, 2, generator=gen) * 0.5  # all start around the origin
    log_w = None
    sig = torch.tensor([0.3, 0.3])
    for _ in range(15):
        q, log_w, est, _ = step(q, log_w, _target_fn(targets), sig, None, None, gen)
    torch.testing.assert_close(est, targets, atol=0.15, rtol=0)


def test_particle_filter_dispatches_on_the_config():
    q = torch.randn(40, 2, generator=_gen(16))
    sig = torch.tensor([0.2, 0.2])
    fn = _target_fn(torch.tensor([0.3, 0.1]))
    pf = ParticleFilter(FilterConfig(particles=40, estimate="weighted_mean"), sig)
    a = pf.step(q, None, fn, _gen(17))
    b = step(q, None, fn, sig, None, None, _gen(17), estimate="weighted_mean")
    torch.testing.assert_close(a.estimate, b.estimate)
    cfg = FilterConfig(annealing_layers=3, resampling="multinomial", amplification=2.0)
    c = ParticleFilter(cfg, sig).step(q, None, fn, _gen(18))
    d = annealed_step(q, None, fn, sig, None, None, _gen(18), layers=3, alpha=0.5, amplification=2.0,
                      noise_decay=cfg.noise_decay, resampling="multinomial")
    for x, y in zip(c, d):
        torch.testing.assert_close(x, y)


def test_filter_config_defaults_and_validation():
    cfg = FilterConfig()
    assert (cfg.particles, cfg.amplification, cfg.annealing_layers) == (1000, 1.0, 1)
    assert (cfg.estimate, cfg.resampling) == ("above_mean", "systematic")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.particles = 5
    for bad in ({"particles": 0}, {"annealing_layers": 0}, {"estimate": "mode"},
                {"resampling": "residual"}, {"survival_rate": 0.0}, {"amplification": -1.0}):
        with pytest.raises(ValueError):
            FilterConfig(**bad)
    with pytest.raises(ValueError, match="estimate"):
        step(torch.zeros(3, 1), None, lambda x: x[..., 0], torch.ones(1), None, None, _gen(0), estimate="best")


def test_proposal_moves_particles_before_they_are_weighed():
    """``propose`` acts on the propagated particles, and the weights are those of its output;
    the annealed filter applies it in its first layer only."""
    q = torch.randn(40, 2, generator=_gen(8))
    sig = torch.full((2,), 0.1)
    seen = []

    def fn(x):
        seen.append(x.clone())
        return -(x**2).sum(-1)

    def to_origin(x):  # moves the first half of the particles to the origin
        calls.append(x.clone())
        out = x.clone()
        out[:20] = 0.0
        return out

    calls: list = []
    plain = step(q, None, fn, sig, None, None, _gen(9), propose=to_origin)
    reference = step(q, None, lambda x: x.sum(-1), sig, None, None, _gen(9))  # same noise draws
    torch.testing.assert_close(calls[0], reference.q)  # the propagated particles
    assert (plain.q[:20] == 0).all() and torch.equal(plain.q[20:], reference.q[20:])
    torch.testing.assert_close(seen[0], plain.q)
    torch.testing.assert_close(plain.log_w, -(plain.q**2).sum(-1))
    calls.clear()
    annealed = annealed_step(q, None, fn, sig, None, None, _gen(9), layers=3, propose=to_origin)
    assert len(calls) == 1 and annealed.q.shape == q.shape
    torch.testing.assert_close(calls[0], reference.q)  # the first layer's propagated particles
