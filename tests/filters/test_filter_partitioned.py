"""Partitioned sampling against plain Condensation and against the factors it multiplies."""

import torch

from torchmocap.filters import partitioned_step, step

import filter_threads  # noqa: F401  (single-threaded tests, as the other filter tests)


def gaussian(centre, dims, sigma=0.1):
    centre = torch.tensor(centre)

    def log_factor(q):
        return -0.5 * (((q[..., dims] - centre) / sigma) ** 2).sum(-1)

    return log_factor


def test_one_partition_with_all_dofs_is_condensation():
    q0 = torch.randn(200, 4, generator=torch.Generator().manual_seed(1))
    log_w = torch.randn(200, generator=torch.Generator().manual_seed(2))
    fn = gaussian([0.5, -0.2, 0.1, 0.3], [0, 1, 2, 3])
    sigma = torch.full((4,), 0.05)
    a = step(q0, log_w, fn, sigma, None, None, torch.Generator().manual_seed(3))
    b = partitioned_step(q0, log_w, [(torch.arange(4), fn)], sigma, None, None, torch.Generator().manual_seed(3))
    assert torch.equal(a.q, b.q) and torch.equal(a.log_w, b.log_w) and torch.equal(a.estimate, b.estimate)


def test_log_likelihood_is_the_sum_of_the_factors_of_the_final_particles():
    f1, f2 = gaussian([1.0, 1.0], [0, 1]), gaussian([-1.0, 0.5], [2, 3])
    parts = [(torch.tensor([0, 1]), f1), (torch.tensor([2, 3]), lambda q: f1(q) * 0 + f2(q))]
    q = torch.zeros(500, 4)
    res = partitioned_step(q, None, parts, torch.full((4,), 0.3), None, None, torch.Generator().manual_seed(0))
    assert torch.allclose(res.log_likelihood, f1(res.q) + f2(res.q), atol=1e-5)


def test_partition_propagates_only_its_dofs():
    q = torch.zeros(100, 4)
    calls = []

    def record(q):
        calls.append(q.clone())
        return torch.zeros(q.shape[:-1])

    partitioned_step(q, None, [(torch.tensor([0]), record), (torch.tensor([3]), record)],
                     torch.ones(4), None, None, torch.Generator().manual_seed(0))
    assert (calls[0][:, 1:] == 0).all() and (calls[0][:, 0] != 0).any()
    assert (calls[1][:, 1:3] == 0).all() and (calls[1][:, 3] != 0).any()


def test_partitioned_beats_condensation_on_a_separable_likelihood():
    """Two independent 3-D blocks; partitioned sampling searches each block on its own.

    Same N and noise, 15 frames from a start 1.0 away in every DOF: the partitioned filter's
    error must be clearly below Condensation's (averaged over 8 seeds).
    """
    target = [0.0] * 6
    f1, f2 = gaussian(target[:3], [0, 1, 2], 0.05), gaussian(target[3:], [3, 4, 5], 0.05)
    sigma = torch.full((6,), 0.15)
    err_cond, err_part = [], []
    for seed in range(8):
        g1, g2 = torch.Generator().manual_seed(seed), torch.Generator().manual_seed(seed)
        qa = qb = torch.ones(100, 6)
        wa = wb = None
        for _ in range(15):
            ra = step(qa, wa, lambda q: f1(q) + f2(q), sigma, None, None, g1)
            qa, wa = ra.q, ra.log_w
            rb = partitioned_step(qb, wb, [(torch.tensor([0, 1, 2]), f1), (torch.tensor([3, 4, 5]), f2)],
                                  sigma, None, None, g2)
            qb, wb = rb.q, rb.log_w
        err_cond.append(float(ra.estimate.norm()))
        err_part.append(float(rb.estimate.norm()))
    assert sum(err_part) / 8 < 0.6 * sum(err_cond) / 8, (err_part, err_cond)
