"""Where the tracker looks for each frame's face and hand blobs: ``BlobSearchConfig``, the
``blob_search`` section of ``TrackConfig`` (``tracking.blob_search``)."""

from __future__ import annotations

from dataclasses import dataclass

from torchmocap.schema import boolean, non_negative, positive

__all__ = ["BlobSearchConfig"]


@dataclass(frozen=True)
class BlobSearchConfig:
    """Where the tracker looks for this frame's face and hand blobs (``tracking.blob_search``).

    The paper finds, matches and labels the skin blobs over the whole image every frame
    (``local_search: false``, ``skin_background: false``, ``attached_to_shirt: false``); the
    rest is ours. Distances in mm, in the left camera frame.
    """

    local_search: bool = True
    """Once the cloud has settled, search each blob near the last estimate's face and hand
    (``blobs.local_blobs``), with the global search as a fallback for the rows missed there;
    at (re-)initialisation, the face just above the shirt. False: the paper's global search and
    labelling every frame."""
    settle_frames: int = 5
    """Frames after a (re-)initialisation before the local search starts (the cloud has not yet
    settled on the person before)."""
    area_factor: tuple[float, float, float] = (4.0, 2.5, 2.5)
    """Largest area of a locally found face, left and right hand blob, in areas of its expected
    disc (the face blob includes the neck)."""
    gate_mm: float = 400.0
    """The fallback gives the face row a blob only within this distance of its prediction."""
    fallback_reach_margin_mm: float = 250.0
    """The fallback gives a hand row a blob within arm's reach plus this of the estimate's
    shoulder on its side: a fast swing drags the estimate's torso, and its shoulder, with it."""
    hand_face_gap_mm: float = 200.0
    """... and not within this distance of where the face should be."""
    taken_distance_mm: float = 150.0
    """No fallback row takes a blob within this distance of one the local search found ..."""
    taken_pixels_px: float = 4.0
    """... or within this many pixels of it in either image (the same region, matched to another
    partner in the other image: elsewhere in depth)."""
    init_face_window_factor: float = 3.0
    """At (re-)initialisation the face is searched in a window this many of its projected radii
    around the point just above the shirt's top."""
    init_neck_below_shirt_top: float = 0.1
    """... the neck taken this fraction of the torso length below the shirt region's top."""
    init_hand_reach_margin_mm: float = 150.0
    """At (re-)initialisation, the global search's hands are kept within arm's reach plus this of
    the shoulders implied by the shirt."""
    skin_background: bool = True
    """Learn skin-coloured background (wood, beige, posters) over time and remove it from the
    skin mask before the blob search (``blobs.SkinBackground``); the paper has no such step."""
    keep_out_radii: float = 2.5
    """The background learning leaves out discs of this many projected blob radii around the
    last estimate's face and hands."""
    attached_to_shirt: bool = True
    """Drop a face or hand blob whose centroid is not within ``attached_radii`` of its radii of a
    shirt pixel in both images (``blobs.attached_to_shirt``): hands end sleeves and the face sits
    on the collar, skin-coloured balls and posters away from the person do not; the paper has no
    such step."""
    attached_radii: float = 2.5
    """See ``attached_to_shirt``."""
    body_candidates_first: bool = True
    """With ``attached_to_shirt``: the whole-image search (at a (re-)initialisation, and the
    fallback of the local search) takes the skin regions that touch the body (the shirt, and
    the bare arms cut from the hands, within ``blobs.arm_shirt_gap_px``) before the others for
    its ``blobs.max_candidates``, largest first within each group. Without it the largest
    regions are taken: in clutter, skin-coloured background larger than a hand crowds the hands
    out before ``attached_to_shirt`` would have dropped that background."""

    def __post_init__(self):
        boolean("blob_search.body_candidates_first", self.body_candidates_first)
        for key in ("gate_mm", "fallback_reach_margin_mm", "hand_face_gap_mm", "taken_distance_mm",
                    "taken_pixels_px", "init_face_window_factor", "keep_out_radii", "attached_radii"):
            positive(f"blob_search.{key}", getattr(self, key))
        for key in ("init_neck_below_shirt_top", "init_hand_reach_margin_mm"):
            non_negative(f"blob_search.{key}", getattr(self, key))
        for k, v in enumerate(self.area_factor):
            positive(f"blob_search.area_factor[{k}]", v)
        if isinstance(self.settle_frames, bool) or not isinstance(self.settle_frames, int) or self.settle_frames < 0:
            raise ValueError(f"'blob_search.settle_frames' must be an integer >= 0, got {self.settle_frames!r}")
