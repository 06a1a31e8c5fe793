"""RGB -> HSI conversion and fixed-interval colour segmentation (paper §4).

HSI definition used throughout torchmocap (per pixel, R, G, B in [0, 1]):

* intensity ``I = (R + G + B) / 3``;
* saturation ``S = 1 - min(R, G, B) / I`` (``S = 0`` where ``I = 0``), in [0, 1];
* hue ``H`` in degrees ``[0, 360)``: the usual hexcone hue (red 0, yellow 60, green 120,
  cyan 180, blue 240, magenta 300), taken from :func:`kornia.color.rgb_to_hsv` (radians there)
  and converted; achromatic pixels (R = G = B) have hue 0.

The textbook (Gonzalez & Woods) HSI hue uses an arccos formula that differs from the hexcone
hue by a few degrees between the primaries; we use the hexcone hue because kornia and OpenCV
both compute it, so the two backends of :class:`~torchmocap.imaging.ImageLine` agree.
"""

from __future__ import annotations

import math

import kornia
import torch

_RAD_TO_DEG = 180.0 / math.pi


def to_float_rgb(rgb: torch.Tensor) -> torch.Tensor:
    """Return an RGB image as floating point in [0, 1].

    Args:
        rgb: ``[B, 3, H, W]`` (or ``[3, H, W]``) RGB image, uint8 in 0..255 or float in [0, 1].
    Returns:
        The same shape, float (float32 for integer input, the input dtype otherwise).
    """
    if not torch.is_floating_point(rgb):
        if rgb.dtype == torch.bool:
            raise TypeError("to_float_rgb: a bool image is not an RGB image")
        return rgb.to(torch.float32) / 255.0
    return rgb


def rgb_to_hsi(rgb: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Convert RGB to HSI (definition in the module docstring).

    Args:
        rgb: ``[B, 3, H, W]`` RGB image, float in [0, 1] or uint8 (converted by ``/255``;
            kornia would silently treat uint8 as values 0..255).
        eps: guards the division by the intensity of black pixels.
    Returns:
        ``[B, 3, H, W]``: channel 0 hue in degrees ``[0, 360)``, channel 1 saturation in
        [0, 1], channel 2 intensity in [0, 1]; float dtype of the (converted) input.
    """
    rgb = to_float_rgb(rgb)
    if rgb.dim() < 3 or rgb.shape[-3] != 3:
        raise ValueError(f"rgb_to_hsi: expected [..., 3, H, W], got {tuple(rgb.shape)}")
    hue = kornia.color.rgb_to_hsv(rgb)[..., 0:1, :, :] * _RAD_TO_DEG
    # rounding may turn a hue just below 2 pi into exactly 360 degrees: fold it to 0
    hue = hue.masked_fill(hue >= 360.0, 0.0)
    intensity = rgb.mean(dim=-3, keepdim=True)
    min_rgb = rgb.amin(dim=-3, keepdim=True)
    saturation = torch.where(intensity > eps, 1.0 - min_rgb / intensity.clamp(min=eps),
                             torch.zeros_like(intensity)).clamp(0.0, 1.0)
    return torch.cat((hue, saturation, intensity), dim=-3)


def hue_in_interval(hue_deg: torch.Tensor, h_min: float, h_max: float) -> torch.Tensor:
    """Bool mask of hues in the inclusive interval ``[h_min, h_max]`` (degrees).

    ``h_min > h_max`` wraps through 0 degrees: ``hue >= h_min or hue <= h_max``.
    """
    if h_min <= h_max:
        return (hue_deg >= h_min) & (hue_deg <= h_max)
    return (hue_deg >= h_min) | (hue_deg <= h_max)


def in_interval(hsi: torch.Tensor, h_min: float, h_max: float, s_min: float, s_max: float,
                i_min: float, i_max: float) -> torch.Tensor:
    """Fixed-interval colour model: which pixels lie in an HSI box.

    Args:
        hsi: ``[B, 3, H, W]`` from :func:`rgb_to_hsi` (hue degrees, S and I in [0, 1]).
        h_min, h_max: hue bounds in degrees, inclusive; ``h_min > h_max`` wraps through 0.
        s_min, s_max, i_min, i_max: inclusive saturation and intensity bounds in [0, 1].
    Returns:
        ``[B, 1, H, W]`` float mask with values {0, 1} (dtype of ``hsi``).
    """
    h, s, i = hsi[:, 0:1], hsi[:, 1:2], hsi[:, 2:3]
    mask = (hue_in_interval(h, h_min, h_max) & (s >= s_min) & (s <= s_max)
            & (i >= i_min) & (i <= i_max))
    return mask.to(hsi.dtype)
