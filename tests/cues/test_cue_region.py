"""Region cue (Eq. 3) and region samples against slow references."""

import pytest
import torch

from cue_refs import combine, read, single_thread  # noqa: F401 (autouse fixture)
from torchmocap.cues import log_p_region, region_samples


def _ref_region_samples(a, b, hw, n_along, n_across):
    n, c, j, _ = a.shape
    out = torch.zeros(n, c, j * n_along * n_across, 2, dtype=torch.float64)
    for i in range(n):
        for k in range(c):
            m = 0
            for part in range(j):
                ax, ay = float(a[i, k, part, 0]), float(a[i, k, part, 1])
                dx, dy = float(b[i, k, part, 0]) - ax, float(b[i, k, part, 1]) - ay
                length = (dx * dx + dy * dy) ** 0.5
                nx, ny = -dy / length, dx / length
                for s_i in range(n_along):
                    s = (s_i + 0.5) / n_along
                    for t_i in range(n_across):
                        t = -1 + (2 * t_i + 1) / n_across
                        w = t * float(hw[i, k, part])
                        out[i, k, m] = torch.tensor([ax + s * dx + w * nx, ay + s * dy + w * ny])
                        m += 1
    return out


def test_region_samples_matches_reference_and_fills_the_quad():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(2, 2, 3, 2, generator=g, dtype=torch.float64) * 50
    b = a + torch.randn(2, 2, 3, 2, generator=g, dtype=torch.float64) * 20
    hw = torch.rand(2, 2, 3, generator=g, dtype=torch.float64) * 5 + 1
    got = region_samples(a, b, hw, n_along=4, n_across=3)
    assert got.shape == (2, 2, 3 * 4 * 3, 2)
    torch.testing.assert_close(got, _ref_region_samples(a, b, hw, 4, 3))
    # every sample of part j lies strictly inside its quad (axis coordinates s in (0,1), |t| < hw)
    pts = got.reshape(2, 2, 3, 12, 2)
    axis = (b - a).unsqueeze(-2)
    rel = pts - a.unsqueeze(-2)
    s = (rel * axis).sum(-1) / axis.square().sum(-1)
    t = (rel[..., 0] * axis[..., 1] - rel[..., 1] * axis[..., 0]).abs() / axis.norm(dim=-1)
    assert ((s > 0) & (s < 1)).all() and (t < hw.unsqueeze(-1)).all()


def test_region_samples_degenerate_axis_has_no_nan():
    a = torch.ones(1, 1, 1, 2)
    got = region_samples(a, a.clone(), torch.ones(1, 1, 1), 2, 2)
    assert torch.isfinite(got).all() and torch.equal(got, torch.ones(1, 1, 4, 2))


def test_region_samples_rejects_bad_shapes():
    a = torch.zeros(1, 1, 2, 2)
    with pytest.raises(ValueError, match="half_width_px"):
        region_samples(a, a, torch.ones(1, 1, 3), 2, 2)


@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
@pytest.mark.parametrize("per_camera", [True, False])
def test_eq3_region_matches_reference(mode, per_camera):
    g = torch.Generator().manual_seed(1)
    h, w = 6, 8
    shirt = (torch.rand(2, 1, h, w, generator=g, dtype=torch.float64) > 0.4).double()
    uv = torch.rand(3, 2, 10, 2, generator=g, dtype=torch.float64) * torch.tensor([w + 4.0, h + 4.0]) - 2
    valid = torch.rand(3, 2, 10, generator=g) > 0.25
    valid[2, 1] = False  # a camera without valid samples
    got = log_p_region(shirt, uv, valid, 0.3, mode, per_camera)
    ref = []
    for i in range(3):
        terms = [[(1 - read(shirt[c, 0], float(uv[i, c, m, 0]), float(uv[i, c, m, 1]), mode)) ** 2
                  for m in range(10)] for c in range(2)]
        ref.append(-combine(terms, valid[i].tolist(), per_camera, empty=1.0) / (2 * 0.3**2))
    torch.testing.assert_close(got, torch.tensor(ref, dtype=torch.float64))


def test_eq3_prefers_the_particle_inside_the_shirt():
    shirt = torch.zeros(1, 1, 20, 20)
    shirt[0, 0, 5:15, 5:15] = 1.0
    a = torch.tensor([[[[10.0, 6.0]]], [[[3.0, 6.0]]]])  # particle 0 inside, particle 1 shifted left
    b = a + torch.tensor([0.0, 8.0])
    uv = region_samples(a, b, torch.full((2, 1, 1), 3.0), 5, 3)
    lp = log_p_region(shirt, uv, None, 0.15, "nearest")
    assert lp[0] == 0 and lp[1] < -5
