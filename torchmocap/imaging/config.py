"""Configuration of the image processing line and of the skin blobs (paper §4).

Both dataclasses are frozen and hold only plain Python values (floats, ints, strings and tuples
of floats), so that ``torchmocap.config`` can nest them into ``TrackConfig`` and read them from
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

BACKENDS = ("kornia", "opencv")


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
    backend: str = "kornia"
    """Implementation: "kornia" (torch tensors, any device) or "opencv" (CPU, OpenCV on
    uint8/float32 numpy images, fastest on the CPU). Both give the same maps up to rounding.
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


@dataclass(frozen=True)
class BlobConfig:
    """Settings of the skin blob detection, stereo matching and labelling
    (:class:`torchmocap.imaging.BlobDetector`). Defaults fit the paper's rig (320 x 240,
    f ~ 390 px, 110 mm baseline) with the subject 1.5-4 m away; scale the pixel areas with the
    square of the image size for other resolutions."""

    min_area_px: int = 20
    """Smallest connected skin region kept, in pixels (a hand at 4 m covers ~60 px at 320 x 240)."""
    max_area_px: int = 6000
    """Largest connected skin region kept, in pixels (a face at 1 m covers ~3000 px)."""
    max_aspect: float = 3.5
    """Largest bounding-box aspect ratio max(w, h) / min(w, h) of a kept region (rejects long thin
    skin-coloured structures such as door frames and table edges; a forearm-and-hand region seen
    from the side reaches ~2.5).
    """
    connectivity: int = 8
    """Connectivity of the connected components: 4 or 8."""
    max_candidates: int = 6
    """At most this many regions per camera (the largest) enter stereo matching; bounds the
    brute-force matching, which enumerates max_candidates! permutations (1..8).
    """
    max_epipolar_px: float = 4.0
    """Largest symmetric epipolar distance (px) of a matched pair of centroids."""
    max_size_ratio: float = 2.0
    """Largest ratio max(area_l, area_r) / min(area_l, area_r) of a matched pair."""
    max_aspect_ratio_change: float = 2.0
    """Largest ratio of the two bounding-box aspect ratios (h / w) of a matched pair."""
    min_depth_mm: float = 500.0
    """Nearest plausible depth (mm, z in both camera frames) of a triangulated blob; rejects
    matches between unrelated regions that happen to share an epipolar line.
    """
    max_depth_mm: float = 6000.0
    """Farthest plausible depth (mm, z in both camera frames) of a triangulated blob."""
    head_min_area_fraction: float = 0.5
    """Without predictions: the head is the highest matched blob (smallest v) among those whose
    area is at least this fraction of the largest matched blob's area.
    """
    max_hand_head_distance_mm: float = 1200.0
    """Without predictions: a hand must lie within this 3D distance (mm) of the head (arm reach
    plus margin); farther matched blobs are treated as background.
    """
    max_prediction_distance_mm: float = 350.0
    """With predictions (or a previous observation): a blob is given a label only if it lies within
    this 3D distance (mm) of that label's predicted position.
    """
    row_edge_disparity: bool = True
    """Blobs searched near their predictions (``imaging.local_blobs``) are triangulated with the
    disparity of their row ends (``imaging.row_edge_disparity``: robust to a hand or a line that
    touches the blob in one image only) from the centroid of the smaller of the two; False: the
    two centroids, as the paper.
    """
    drop_border_blobs: bool = True
    """A skin region touching the image border is dropped (both the global and the local
    search): the part outside the image moves its centroid and row ends, hence the triangulated
    depth (a hand at the left edge of the left image is partly outside the right one: ~600 mm
    off). The paper has no such step."""

    def __post_init__(self) -> None:
        if not (0 <= self.min_area_px <= self.max_area_px):
            raise ValueError(f"min_area_px/max_area_px: need 0 <= min <= max, got "
                             f"{self.min_area_px!r}, {self.max_area_px!r}")
        if not self.max_aspect >= 1.0:
            raise ValueError(f"max_aspect: must be >= 1, got {self.max_aspect!r}")
        if self.connectivity not in (4, 8):
            raise ValueError(f"connectivity: must be 4 or 8, got {self.connectivity!r}")
        if not (1 <= self.max_candidates <= 8):
            raise ValueError(f"max_candidates: must be in 1..8, got {self.max_candidates!r}")
        if not self.max_epipolar_px > 0:
            raise ValueError(f"max_epipolar_px: must be > 0, got {self.max_epipolar_px!r}")
        if not self.max_size_ratio > 1.0:
            raise ValueError(f"max_size_ratio: must be > 1, got {self.max_size_ratio!r}")
        if not self.max_aspect_ratio_change > 1.0:
            raise ValueError(f"max_aspect_ratio_change: must be > 1, got {self.max_aspect_ratio_change!r}")
        if not (0 < self.min_depth_mm < self.max_depth_mm):
            raise ValueError(f"min_depth_mm/max_depth_mm: need 0 < min < max, got "
                             f"{self.min_depth_mm!r}, {self.max_depth_mm!r}")
        if not (0.0 <= self.head_min_area_fraction <= 1.0):
            raise ValueError(f"head_min_area_fraction: must be in [0, 1], got {self.head_min_area_fraction!r}")
        if not self.max_hand_head_distance_mm > 0:
            raise ValueError(f"max_hand_head_distance_mm: must be > 0, got {self.max_hand_head_distance_mm!r}")
        if not self.max_prediction_distance_mm > 0:
            raise ValueError(f"max_prediction_distance_mm: must be > 0, got {self.max_prediction_distance_mm!r}")
