"""HSI conversion and fixed colour intervals (torchmocap.imaging.hsi)."""

import colorsys

import pytest
import torch

from torchmocap.imaging.hsi import in_interval, rgb_to_hsi


def _reference_hsi(r: float, g: float, b: float) -> tuple[float, float, float]:
    """float64 per-pixel HSI: hexcone hue in degrees, S = 1 - min / I, I = mean."""
    h, _, _ = colorsys.rgb_to_hsv(r, g, b)  # hue in [0, 1), 0 for grey
    i = (r + g + b) / 3.0
    s = 0.0 if i == 0.0 else 1.0 - min(r, g, b) / i
    return 360.0 * h, s, i


def _hue_diff(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = (a - b).abs()
    return torch.minimum(d, 360.0 - d)


def test_rgb_to_hsi_matches_float64_reference():
    gen = torch.Generator().manual_seed(0)
    rgb = torch.rand(2, 3, 4, 5, generator=gen)
    rgb[0, :, 0, 0] = torch.tensor([0.5, 0.5, 0.5])  # grey: hue 0, S 0
    rgb[0, :, 0, 1] = 0.0  # black
    rgb[0, :, 0, 2] = torch.tensor([1.0, 0.0, 0.0])  # pure red: hue 0
    rgb[0, :, 0, 3] = torch.tensor([0.0, 0.0, 1.0])  # pure blue: hue 240, S 1
    rgb[0, :, 0, 4] = torch.tensor([1.0, 0.0, 0.001])  # hue just below 360
    hsi = rgb_to_hsi(rgb)
    assert hsi.shape == (2, 3, 4, 5)
    assert hsi.dtype == torch.float32
    ref = torch.empty(2, 3, 4, 5, dtype=torch.float64)
    for b in range(2):
        for y in range(4):
            for x in range(5):
                ref[b, :, y, x] = torch.tensor(_reference_hsi(*rgb[b, :, y, x].double().tolist()))
    assert torch.all(_hue_diff(hsi[:, 0].double(), ref[:, 0]) < 1e-3)
    torch.testing.assert_close(hsi[:, 1:].double(), ref[:, 1:], atol=1e-5, rtol=0)
    assert float(hsi[:, 0].min()) >= 0.0 and float(hsi[:, 0].max()) < 360.0
    assert abs(float(hsi[0, 0, 0, 3]) - 240.0) < 1e-3 and abs(float(hsi[0, 1, 0, 3]) - 1.0) < 1e-6
    assert float(hsi[0, 1, 0, 1]) == 0.0  # black has S = 0, not NaN


def test_uint8_input_is_scaled_to_unit_range():
    rgb8 = torch.tensor([[[[200]], [[100]], [[50]]]], dtype=torch.uint8)  # [1, 3, 1, 1]
    hsi8 = rgb_to_hsi(rgb8)
    hsif = rgb_to_hsi(rgb8.float() / 255.0)
    torch.testing.assert_close(hsi8, hsif)
    assert float(hsi8[0, 2]) == pytest.approx(350.0 / 3.0 / 255.0, abs=1e-6)


def _hsi_pixels(hues_deg, s=0.5, i=0.5) -> torch.Tensor:
    """[1, 3, 1, n] HSI image with the given hues and constant S, I."""
    h = torch.tensor(hues_deg, dtype=torch.float32)
    return torch.stack((h, torch.full_like(h, s), torch.full_like(h, i)))[None, :, None, :]


def test_in_interval_plain_and_wrapping_hue():
    hsi = _hsi_pixels([0.0, 10.0, 50.0, 51.0, 180.0, 339.0, 340.0, 359.9])
    plain = in_interval(hsi, 10.0, 180.0, 0.0, 1.0, 0.0, 1.0)
    assert plain.shape == (1, 1, 1, 8)
    assert plain[0, 0, 0].tolist() == [0, 1, 1, 1, 1, 0, 0, 0]
    wrap = in_interval(hsi, 340.0, 50.0, 0.0, 1.0, 0.0, 1.0)
    assert wrap[0, 0, 0].tolist() == [1, 1, 1, 0, 0, 0, 1, 1]


def test_in_interval_saturation_and_intensity_bounds():
    hsi = torch.cat([_hsi_pixels([20.0], s=s, i=i) for s, i in
                     [(0.5, 0.5), (0.1, 0.5), (0.7, 0.5), (0.5, 0.1), (0.5, 0.99)]], dim=-1)
    m = in_interval(hsi, 340.0, 50.0, 0.12, 0.65, 0.2, 0.98)
    assert m[0, 0, 0].tolist() == [1, 0, 0, 0, 0]
    assert set(m.unique().tolist()) <= {0.0, 1.0}
