"""The image processing line (paper §4, Fig. 7), for both images of the stereo pair at once.

Per image: 3 x 3 Gaussian smoothing -> HSI -> fixed-interval segmentation of the shirt
(foreground) and of skin (then opened by a 3 x 3 square, ``skin_opening_px``: the anti-aliased
rims of the shirt and of the background pass the skin interval as thin lines) -> 1 x 2 gradient of the binary foreground -> spreading with a 3 x 3 or
5 x 5 Gaussian -> gradient map in [0, 1]. The stereo pair travels as one batch ``[C, 3, H, W]``
(C = 2 cameras, left first), so the kornia backend runs each stage once for both images.

Boundary pixels. The 1 x 2 differences ``|f(x+1) - f(x)|`` and ``|f(y+1) - f(y)|`` of the binary
foreground ``f`` live *between* two pixels. Writing each non-zero difference to only one of its
two pixels would shift the edge map by half a pixel (left/up). We write it to *both* pixels of
the pair: a pixel is an edge pixel iff one of its 4-neighbours has the other foreground value.
The binary edge image is thus a 2-pixel-wide line centred on the true boundary (the last
foreground and the first background pixel), unbiased for the bilinear sampling of the edge cue.

Remapping to [0, 1]. After spreading, the map is divided by the value that the spread binary
edge image takes on a straight horizontal or vertical boundary, ``g(0) + g(1)`` (centre tap plus
its neighbour of the normalised 1D Gaussian ``g``, see :func:`straight_edge_peak`), and clamped
to 1. So a straight silhouette boundary reads 1 (to float32 rounding) on its two boundary pixels
and falls off as a Gaussian profile away from it; corners, diagonal staircases and thin
structures (denser edge pixels) saturate at 1; pixels more than ``spread_kernel // 2`` pixels
(per axis) from every edge pixel read exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import kornia
import numpy as np
import torch
import torch.nn.functional as F

from torchmocap.imaging.config import ImagingConfig
from torchmocap.imaging.hsi import in_interval, rgb_to_hsi, to_float_rgb

__all__ = ["ImageMaps", "ImageLine", "as_image_batch", "boundary_edges", "spread_edges",
           "straight_edge_peak", "image_maps_kornia", "image_maps_opencv", "resolve_backend"]


@dataclass(frozen=True)
class ImageMaps:
    """Output of the image processing line for one stereo frame (C = cameras, left first).

    Attributes:
        gradient: ``[C, 1, H, W]`` float32 spread gradient map of the shirt silhouette, in [0, 1].
        shirt: ``[C, 1, H, W]`` float32 foreground (shirt colour) mask, values {0, 1}.
        skin: ``[C, 1, H, W]`` float32 skin colour mask, values {0, 1}.
    """

    gradient: torch.Tensor
    shirt: torch.Tensor
    skin: torch.Tensor


ImagesLike = torch.Tensor | np.ndarray | Sequence[np.ndarray]


def as_image_batch(images: ImagesLike) -> torch.Tensor:
    """Stack images into one ``[C, 3, H, W]`` tensor (no copy for a tensor input).

    Args:
        images: a tensor ``[C, 3, H, W]`` (uint8 0..255 or float [0, 1]), or an array
            ``[C, H, W, 3]``, or a sequence of C arrays ``[H, W, 3]``; all RGB (convert OpenCV's
            BGR with ``cv2.cvtColor(img, cv2.COLOR_BGR2RGB)`` first).
    Returns:
        ``[C, 3, H, W]`` tensor with the input dtype.
    """
    if isinstance(images, torch.Tensor):
        t = images
    else:
        arr = np.stack([np.asarray(a) for a in images]) if not isinstance(images, np.ndarray) \
            else images
        if arr.ndim != 4 or arr.shape[-1] != 3:
            raise ValueError(f"expected images [C, H, W, 3] (RGB), got {arr.shape}")
        t = torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2)
    if t.dim() != 4 or t.shape[1] != 3:
        raise ValueError(f"expected images [C, 3, H, W] (RGB), got {tuple(t.shape)}")
    return t


def _as_numpy_hwc(images: ImagesLike) -> list[np.ndarray]:
    """C contiguous ``[H, W, 3]`` RGB numpy arrays (uint8 or float32) for the OpenCV backend."""
    if isinstance(images, torch.Tensor):
        t = images.detach().cpu()
        if torch.is_floating_point(t):
            t = t.to(torch.float32)
        arr = t.permute(0, 2, 3, 1).contiguous().numpy()
        return list(arr)
    out = [np.ascontiguousarray(a) for a in images]
    for a in out:
        if a.ndim != 3 or a.shape[-1] != 3:
            raise ValueError(f"expected [H, W, 3] RGB images, got {a.shape}")
    return [a if a.dtype == np.uint8 else a.astype(np.float32, copy=False) for a in out]


def gaussian_kernel_1d(kernel: int, sigma: float) -> np.ndarray:
    """``[kernel]`` float64 normalised sampled Gaussian (the kernel of kornia and of OpenCV)."""
    x = np.arange(kernel, dtype=np.float64) - (kernel - 1) / 2.0
    g = np.exp(-0.5 * (x / sigma) ** 2)
    return g / g.sum()


def straight_edge_peak(kernel: int, sigma: float) -> float:
    """Value of the spread binary edge image on a straight axis-aligned boundary.

    The binary edge line is 2 pixels wide (see module docstring), so a boundary pixel collects
    ``g[c] + g[c + 1]`` of the separable kernel (``c`` the centre tap). For ``kernel = 1`` the
    spreading is the identity and the peak is 1.
    """
    if kernel == 1:
        return 1.0
    g = gaussian_kernel_1d(kernel, sigma)
    c = kernel // 2
    return float(g[c] + g[c + 1])


def boundary_edges(foreground: torch.Tensor) -> torch.Tensor:
    """Binary silhouette boundary from 1 x 2 differences of a binary foreground mask.

    Args:
        foreground: ``[C, 1, H, W]`` float mask with values {0, 1}.
    Returns:
        ``[C, 1, H, W]`` float {0, 1}: 1 where ``|f(x+1) - f(x)|`` or ``|f(y+1) - f(y)|`` is 1
        for a pair the pixel belongs to (both pixels of the pair light up). Pixels outside the
        image count as nothing (no edges along the image border).
    """
    f = foreground
    dx = (f[..., :, 1:] - f[..., :, :-1]).abs()  # [C, 1, H, W-1], between columns x and x+1
    dy = (f[..., 1:, :] - f[..., :-1, :]).abs()  # [C, 1, H-1, W], between rows y and y+1
    ex = torch.maximum(F.pad(dx, (1, 0)), F.pad(dx, (0, 1)))
    ey = torch.maximum(F.pad(dy, (0, 0, 1, 0)), F.pad(dy, (0, 0, 0, 1)))
    return torch.maximum(ex, ey)


def spread_edges(edges: torch.Tensor, kernel: int, sigma: float) -> torch.Tensor:
    """Spread a binary edge image with a Gaussian and remap it to [0, 1].

    Args:
        edges: ``[C, 1, H, W]`` float {0, 1} from :func:`boundary_edges`.
        kernel, sigma: odd kernel side (px) and standard deviation (px) of the Gaussian.
    Returns:
        ``[C, 1, H, W]`` float32 in [0, 1]: blurred / :func:`straight_edge_peak`, clamped to 1.
    """
    peak = straight_edge_peak(kernel, sigma)
    if kernel > 1:
        edges = kornia.filters.gaussian_blur2d(edges, (kernel, kernel), (sigma, sigma),
                                               border_type="reflect")
    return (edges * (1.0 / peak)).clamp_(0.0, 1.0)


def open_mask(mask: torch.Tensor, side: int) -> torch.Tensor:
    """Morphological opening of a binary mask by a ``side x side`` square (1: unchanged).

    Erosion then dilation as max pools of ``-mask`` and ``mask``; the implicit ``-inf`` padding
    of ``max_pool2d`` makes the image border neither erode nor dilate, as OpenCV's default.

    Args:
        mask: ``[C, 1, H, W]`` float {0, 1}.
        side: odd side (px) of the square.
    Returns:
        ``[C, 1, H, W]`` float {0, 1}.
    """
    if side <= 1:
        return mask
    pad = side // 2
    eroded = -F.max_pool2d(-mask, side, stride=1, padding=pad)
    return F.max_pool2d(eroded, side, stride=1, padding=pad)


def image_maps_kornia(images: ImagesLike, config: ImagingConfig) -> ImageMaps:
    """The image processing line with kornia / torch ops, on the images' device.

    Args:
        images: stereo pair ``[C, 3, H, W]`` RGB (uint8 or float in [0, 1]); see
            :func:`as_image_batch` for other accepted forms.
        config: colour intervals and kernel sizes.
    Returns:
        :class:`ImageMaps` with float32 ``[C, 1, H, W]`` maps.
    """
    rgb = to_float_rgb(as_image_batch(images)).to(torch.float32)
    k, s = config.smooth_kernel, config.smooth_sigma
    if k > 1:
        rgb = kornia.filters.gaussian_blur2d(rgb, (k, k), (s, s), border_type="reflect")
    hsi = rgb_to_hsi(rgb)
    shirt = in_interval(hsi, *config.shirt_hsi)
    skin = open_mask(in_interval(hsi, *config.skin_hsi), config.skin_opening_px)
    gradient = spread_edges(boundary_edges(shirt), config.spread_kernel, config.spread_sigma)
    return ImageMaps(gradient=gradient, shirt=shirt, skin=skin)


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _in_range_cv(hsi: np.ndarray, interval) -> np.ndarray:
    """``[H, W]`` uint8 {0, 255} mask of an HSI interval on a float32 ``[H, W, 3]`` HSI image."""
    h_min, h_max, s_min, s_max, i_min, i_max = (float(v) for v in interval)
    if h_min <= h_max:
        return cv2.inRange(hsi, (h_min, s_min, i_min), (h_max, s_max, i_max))
    upper = cv2.inRange(hsi, (h_min, s_min, i_min), (360.0, s_max, i_max))
    lower = cv2.inRange(hsi, (0.0, s_min, i_min), (h_max, s_max, i_max))
    return cv2.bitwise_or(upper, lower)


_THIRDS = np.full((1, 3), 1.0 / 3.0, dtype=np.float32)


def _image_maps_cv_one(rgb: np.ndarray, config: ImagingConfig):
    """One image through the OpenCV line: ``[H, W, 3]`` RGB -> three ``[H, W]`` float32 maps."""
    k, s = config.smooth_kernel, config.smooth_sigma
    if rgb.dtype == np.uint8:
        rgb = rgb.astype(np.float32)
        rgb *= 1.0 / 255.0
    if k > 1:
        rgb = cv2.GaussianBlur(rgb, (k, k), s, sigmaY=s, borderType=cv2.BORDER_REFLECT_101)
    hsi = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)  # float32: H in degrees [0, 360), S, V in [0, 1]
    hue, s_hsv, v = hsi[..., 0], hsi[..., 1], hsi[..., 2]  # views (cv2.split is slower)
    intensity = cv2.transform(rgb, _THIRDS)  # (R + G + B) / 3
    min_rgb = v - s_hsv * v  # S_hsv = (V - min) / V
    sat = 1.0 - min_rgb / np.maximum(intensity, 1e-8)
    sat[intensity <= 1e-8] = 0.0
    np.clip(sat, 0.0, 1.0, out=sat)
    hue[hue >= 360.0] = 0.0
    hsi[..., 1] = sat  # turn HSV into HSI in place: H stays, S and I replace S_hsv and V
    hsi[..., 2] = intensity
    shirt = _in_range_cv(hsi, config.shirt_hsi)
    skin = _in_range_cv(hsi, config.skin_hsi)
    if config.skin_opening_px > 1:
        side = config.skin_opening_px
        skin = cv2.morphologyEx(skin, cv2.MORPH_OPEN, np.ones((side, side), np.uint8))
    edges = cv2.morphologyEx(shirt, cv2.MORPH_GRADIENT, _CROSS)  # 4-neighbour boundary, 0/255
    peak = straight_edge_peak(config.spread_kernel, config.spread_sigma)
    grad = edges.astype(np.float32)
    grad *= 1.0 / (255.0 * peak)
    ks, ss = config.spread_kernel, config.spread_sigma
    if ks > 1:
        grad = cv2.GaussianBlur(grad, (ks, ks), ss, sigmaY=ss, borderType=cv2.BORDER_REFLECT_101)
    np.clip(grad, 0.0, 1.0, out=grad)
    return grad, shirt, skin


def image_maps_opencv(images: ImagesLike, config: ImagingConfig) -> ImageMaps:
    """The image processing line with OpenCV on the CPU (one call chain per camera image).

    Same stages and definitions as :func:`image_maps_kornia`; hue from
    ``cv2.cvtColor(float32, COLOR_RGB2HSV)`` (degrees), thresholds by ``cv2.inRange``, the
    4-neighbour boundary by a morphological gradient with a 3 x 3 cross (identical to
    :func:`boundary_edges`), spreading by ``cv2.GaussianBlur``.

    Args:
        images: stereo pair, any form accepted by :func:`as_image_batch` (uint8 or float RGB).
        config: colour intervals and kernel sizes.
    Returns:
        :class:`ImageMaps` with float32 CPU ``[C, 1, H, W]`` maps.
    """
    outs = [_image_maps_cv_one(img, config) for img in _as_numpy_hwc(images)]
    grad = torch.from_numpy(np.stack([o[0] for o in outs]))[:, None]
    shirt = torch.from_numpy(np.stack([o[1] for o in outs]))[:, None].to(torch.float32) / 255.0
    skin = torch.from_numpy(np.stack([o[2] for o in outs]))[:, None].to(torch.float32) / 255.0
    return ImageMaps(gradient=grad, shirt=shirt, skin=skin)


def resolve_backend(backend: str, device: torch.device | str | None = None) -> str:
    """The image line's implementation for ``backend`` on ``device``: ``"auto"`` is ``"kornia"``
    on a CUDA device and ``"opencv"`` elsewhere (the CPU, or no device given: on the CPU the
    OpenCV line is several times faster; scripts/benchmark.py prints both); ``"kornia"`` and
    ``"opencv"`` stay as they are.

    Raises:
        ValueError: an unknown backend.
    """
    if backend == "auto":
        return "kornia" if device is not None and torch.device(device).type == "cuda" else "opencv"
    if backend not in ("kornia", "opencv"):
        raise ValueError(f"backend: must be 'auto', 'kornia' or 'opencv', got {backend!r}")
    return backend


class ImageLine:
    """The stereo image processing line: ``ImageLine(config)(images) -> ImageMaps``.

    Args:
        config: :class:`ImagingConfig` (colour intervals, kernels, default backend).
        backend: ``"auto"``, ``"kornia"`` or ``"opencv"``; overrides ``config.backend`` when given.
        device: the device the maps are for (the tracker's): it decides ``"auto"``
            (:func:`resolve_backend`; None: the CPU).

    ``backend`` (attribute): the implementation in use, ``"kornia"`` or ``"opencv"``.
    Call with the stereo pair ``[C, 3, H, W]`` RGB (uint8 or float in [0, 1]), or C RGB
    ``[H, W, 3]`` numpy arrays; returns :class:`ImageMaps` (``[C, 1, H, W]`` float32 maps, on
    the input's device for kornia, on the CPU for opencv).
    """

    def __init__(self, config: ImagingConfig | None = None, backend: str | None = None,
                 device: torch.device | str | None = None):
        config = ImagingConfig() if config is None else config
        backend = resolve_backend(config.backend if backend is None else backend, device)
        self.config = config
        self.backend = backend
        self._impl = image_maps_kornia if backend == "kornia" else image_maps_opencv

    def __call__(self, images: ImagesLike) -> ImageMaps:
        return self._impl(images, self.config)

    def __repr__(self) -> str:
        return f"ImageLine(backend={self.backend!r}, config={self.config!r})"
