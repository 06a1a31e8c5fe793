"""Configuration of the image processing line (paper §4).

The dataclass is frozen and hold only plain Python values (floats, ints, strings and tuples
of floats), so that ``torchmocap.tracking.config`` can nest it into ``TrackConfig`` and read them from
YAML. Every field is documented by the string literal below it.

Colour intervals are 6-tuples ``(h_min, h_max, s_min, s_max, i_min, i_max)`` in HSI space
(see :mod:`torchmocap.imaging.hsi`): hue in degrees ``[0, 360)``, saturation and intensity in
``[0, 1]``; all bounds are inclusive, and ``h_min > h_max`` means the hue interval wraps through
0 degrees (e.g. ``(340, 50, ...)`` accepts 340..360 and 0..50 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

HSIInterval = tuple[float, float, float, float, float, float]
"""``(h_min, h_max, s_min, s_max, i_min, i_max)``: hue in degrees, S and I in [0, 1]."""

BACKENDS = ("auto", "kornia", "opencv")


def _check_interval(name: str, iv) -> None:
    if len(iv) != 6:
        raise ValueError(f"{name}: expected 6 values (h_min, h_max, s_min, s_max, i_min, i_max), got {iv!r}")
    h_min, h_max, s_min, s_max, i_min, i_max = (float(x) for x in iv)
    if not (0.0 <= h_min <= 360.0 and 0.0 <= h_max <= 360.0):
        raise ValueError(f"{name}: hue bounds must lie in [0, 360] degrees, got {iv!r}")
    if not (0.0 <= s_min <= s_max <= 1.0):
        raise ValueError(f"{name}: need 0 <= s_min <= s_max <= 1, got {iv!r}")
    if not (0.0 <= i_min <= i_max <= 1.0):
        raise ValueError(f"{name}: need 0 <= i_min <= i_max <= 1, got {iv!r}")


def _check_odd_kernel(name: str, k: int) -> None:
    if int(k) != k or k < 1 or k % 2 == 0:
        raise ValueError(f"{name}: kernel size must be a positive odd integer, got {k!r}")


@dataclass(frozen=True)
class ImagingConfig:
    """Settings of the image processing line (:class:`torchmocap.imaging.ImageLine`)."""

    shirt_hsi: HSIInterval = (200.0, 250.0, 0.35, 1.0, 0.08, 0.95)
    """Shirt (foreground) colour interval in HSI, (h_min, h_max, s_min, s_max, i_min, i_max).
    Default: a saturated blue shirt, hue 200-250 deg, S >= 0.35, I in 0.08-0.95 (wide in I so
    that shaded folds and the dark side of the torso stay foreground).
    """
    skin_hsi: HSIInterval = (345.0, 34.0, 0.15, 0.42, 0.2, 0.98)
    """Skin colour interval in HSI (head and hands). Default: hue 345 -> 34 deg (wraps through
    red), S 0.15-0.42 (skin is moderately saturated: this excludes grey walls and floors below
    and wood, orange and saturated reds above), I 0.2-0.98 (excludes dark shadows). Learn the
    interval of a real person and camera with ``python -m torchmocap.colors``.
    """
    smooth_kernel: int = 3
    """Side of the square Gaussian kernel that smooths the input images (paper: 3 x 3). Odd."""
    smooth_sigma: float = 0.8
    """Standard deviation (px) of the smoothing Gaussian. 0.8 is OpenCV's automatic sigma for a
    3 x 3 kernel, close to the binomial [1 2 1] / 4 kernel.
    """
    spread_kernel: int = 5
    """Side of the square Gaussian kernel that spreads the binary edge map (paper: 3 x 3 or 5 x 5)."""
    spread_sigma: float = 1.0
    """Standard deviation (px) of the spreading Gaussian."""
    skin_opening_px: int = 3
    """Side of the square structuring element of a morphological opening of the skin mask (1:
    none). The anti-aliased rims of the shirt and of background edges pass the skin interval as
    1-2 px wide lines; a line that touches the face in one image of the pair and not in the
    other shifts that image's centroid by pixels, i.e. the triangulated depth by hundreds of mm.
    The opening removes anything narrower than its side. Odd.
    """
    backend: str = "auto"
    """Implementation: "auto" (OpenCV on the CPU, kornia on CUDA), "kornia" (torch tensors, any
    device; the reference) or "opencv" (CPU, OpenCV on uint8/float32 numpy images, several times
    faster on the CPU). Both give the same maps up to rounding.
    """

    def __post_init__(self) -> None:
        _check_interval("shirt_hsi", self.shirt_hsi)
        _check_interval("skin_hsi", self.skin_hsi)
        _check_odd_kernel("smooth_kernel", self.smooth_kernel)
        _check_odd_kernel("spread_kernel", self.spread_kernel)
        _check_odd_kernel("skin_opening_px", self.skin_opening_px)
        if not self.smooth_sigma > 0:
            raise ValueError(f"smooth_sigma: must be > 0, got {self.smooth_sigma!r}")
        if not self.spread_sigma > 0:
            raise ValueError(f"spread_sigma: must be > 0, got {self.spread_sigma!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: must be one of {BACKENDS}, got {self.backend!r}")
