"""The pure smoother: constant velocity unchanged, noise's acceleration reduced, against a dense
least-squares solution of the same problem."""

import numpy as np
import torch

from torchmocap.body import BodyModel
from torchmocap.refine import RefineSettings, smooth_trajectory, smoothness_cost
from torchmocap.refine.trajectory import accel_sigma


def _sigmas(fps=30.0):
    model = BodyModel()
    return model.noise_sigma.double().numpy(), accel_sigma(model.is_angle, RefineSettings(), fps).numpy()


def test_constant_velocity_is_unchanged_and_gaps_are_filled_on_the_line():
    noise, accel = _sigmas()
    rng = np.random.default_rng(0)
    F = 90
    t = np.arange(F)[:, None]
    q = rng.normal(size=(1, 17)) + rng.normal(size=(1, 17)) * 0.01 * t
    q[:, :3] = [0.0, 250.0, 2500.0] + t * [3.0, -1.0, 5.0]
    gappy = q.copy()
    gappy[[0, 1, 40, 41, 42, 89]] = np.nan  # searching at the start, a gap, missing at the end
    out = smooth_trajectory(gappy, noise, accel)
    np.testing.assert_allclose(out, q, rtol=0, atol=1e-7)


def test_noise_acceleration_reduced_and_solution_matches_dense_least_squares():
    noise, accel = _sigmas()
    rng = np.random.default_rng(1)
    F = 120
    t = np.arange(F)[:, None] / 30.0
    clean = np.concatenate((np.array([0.0, 250.0, 2500.0]) + 80 * np.sin(2 * t), 0.4 * np.sin(3 * t + np.arange(14))), 1)
    noisy = clean + rng.normal(size=clean.shape) * noise
    noisy[50:53] = np.nan
    out = smooth_trajectory(noisy, noise, accel)
    acc = lambda x: np.abs(np.diff(x, 2, axis=0)).mean(0)  # noqa: E731
    valid = np.isfinite(noisy).all(1)
    assert np.all(acc(out) < 0.25 * acc(np.where(valid[:, None], noisy, clean)))
    assert np.all(np.sqrt(((out - clean) ** 2).mean(0)) < 0.6 * noise)  # closer to the clean than the noise is
    # the same quadratic as stacked least squares, dense (np.linalg.lstsq), per DOF
    d2 = np.diff(np.eye(F), 2, axis=0)
    for d in (0, 2, 9):
        rows = np.eye(F)[valid] / noise[d]
        a = np.concatenate((rows, d2 / accel[d]))
        b = np.concatenate((noisy[valid, d] / noise[d], np.zeros(F - 2)))
        np.testing.assert_allclose(out[:, d], np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-8, atol=1e-6)


def test_smoothness_cost_is_the_second_difference_energy():
    q = torch.tensor([[0.0, 0.0], [1.0, 2.0], [4.0, 4.0], [9.0, 6.0]], dtype=torch.float64)
    # second differences: (2, 0), (2, 0); sigmas (2, 1): 0.5 * ((1 + 1) + 0)
    assert float(smoothness_cost(q, torch.tensor([2.0, 1.0]))) == 1.0
