"""Configuration of the skin blobs: detection, stereo matching, labelling (paper §4).

A frozen dataclass of plain Python values, nested into ``TrackConfig`` as ``blobs``; every
field is documented by the string literal below it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BlobConfig:
    """Settings of the skin blob detection, stereo matching and labelling
    (:class:`torchmocap.blobs.BlobDetector`). Defaults fit the paper's rig (320 x 240,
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
    """Blobs searched near their predictions (``blobs.local_blobs``) are triangulated with the
    disparity of their row ends (``blobs.local_search.row_edge_disparity``: robust to a hand or a line that
    touches the blob in one image only) from the centroid of the smaller of the two; False: the
    two centroids, as the paper.
    """
    hands_at_arm_ends: bool = True
    """A skin region shaped like a bare arm (principal axes' ratio at least ``arm_min_elongation``)
    that touches the shirt is cut down to its end away from the shirt, its last
    ``hand_length_widths`` strip widths: the hand (``blobs.arm_ends``); the cut part counts as body
    when a blob's attachment to the shirt is checked. A short-sleeved shirt leaves the forearm
    bare: without the cut the arm's region is dropped as too elongated, or its centroid (the
    elbow) is taken for the hand. The paper's subjects wear long sleeves: no such step."""
    arm_min_elongation: float = 3.0
    """See ``hands_at_arm_ends`` (a hand alone is about 2:1; forearm and hand 4:1 and more)."""
    hand_length_widths: float = 2.5
    """See ``hands_at_arm_ends``: the hand's length in widths of the arm's strip (a hand is about
    190 mm long, a forearm 60-80 mm wide)."""
    arm_min_torso_lengths: float = 0.3
    """See ``hands_at_arm_ends``: an arm-shaped region is cut only when it is at least this many
    times as long as its image's shirt region is tall (a forearm and hand is about one torso long,
    0.45-0.55 of a loose shirt's region in a frame it leaves at the bottom; a hand out of a long
    sleeve seen edge-on is as elongated, but 0.15-0.25 of the shirt's height)."""
    arm_shirt_gap_px: int = 3
    """See ``hands_at_arm_ends``: a skin region touches the shirt when it comes within this many
    pixels of it (the blended rim between skin and shirt is in neither mask: 2-3 px at 320 x 240;
    scale with the image size)."""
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
        if not self.arm_min_elongation > 1.0:
            raise ValueError(f"arm_min_elongation: must be > 1, got {self.arm_min_elongation!r}")
        if not self.hand_length_widths > 0:
            raise ValueError(f"hand_length_widths: must be > 0, got {self.hand_length_widths!r}")
        if not self.arm_min_torso_lengths >= 0:
            raise ValueError(f"arm_min_torso_lengths: must be >= 0, got {self.arm_min_torso_lengths!r}")
        if not (isinstance(self.arm_shirt_gap_px, int) and self.arm_shirt_gap_px >= 0):
            raise ValueError(f"arm_shirt_gap_px: must be a whole number >= 0, got {self.arm_shirt_gap_px!r}")
        if not self.max_prediction_distance_mm > 0:
            raise ValueError(f"max_prediction_distance_mm: must be > 0, got {self.max_prediction_distance_mm!r}")
