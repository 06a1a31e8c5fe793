"""The facing cue's evidence of one frame: does the head's skin blob have a face above its centre
(a front view) or hair (a back view)?

The face blob (the blob search's head row) is skin seen at the head: the face from the front,
the nape and the neck below the hair from the back. What lies above the blob's centroid tells
the two apart: in the upper half of a disc of the head's radius (at the blob's depth) about the
centroid, in each image, a face is skin (the forehead, the eyes: 83-92 % on a clean front view
of the tuning split, 56-83 % on a dark one, 85 % on ``synth``'s heads) and a nape is mostly hair
(20-48 % on a back view of the tuning split, 60 % on ``synth``'s heads, whose hair reaches only
to about the head's centre; a view from the side and behind, 15-46 %). ``facing_evidence`` turns
the mean share into the cue's evidence in [-1, 1] (``cues.facing.log_p_facing``): +1 at
``face_fraction`` or more, -1 at ``back_fraction`` or less, linear between, and 0 (no evidence)
without a face blob or when a disc is not wholly inside its image (a head partly out of frame).

The blob's own centroid is used, not the estimate's head: an estimate half a head off reads the
nape as a face or the background as hair.
"""

from __future__ import annotations

import torch

__all__ = ["blob_skin_above", "facing_evidence", "frame_facing_evidence"]


def blob_skin_above(skin: torch.Tensor, centroids_px: torch.Tensor,
                    radius_px: torch.Tensor) -> tuple[torch.Tensor, bool]:
    """The skin share of the upper half of a disc about a blob's centroid, in each image.

    Args:
        skin: ``[C, 1, H, W]`` the skin masks (values > 0.5 are skin).
        centroids_px: ``[C, 2]`` the blob's centroid (u, v) in each image.
        radius_px: ``[C]`` the disc's radius in each image (px).
    Returns:
        (``[C]`` float64 shares of skin pixels among the disc's pixels above the centroid's row
        (nan for an empty half disc), whether every disc lies wholly inside its image).
    """
    C, _, H, W = skin.shape
    uv = centroids_px.detach().cpu().to(torch.float64)
    r = torch.as_tensor(radius_px, dtype=torch.float64).cpu()
    inside = bool(((uv[:, 0] - r >= 0) & (uv[:, 0] + r <= W - 1) & (uv[:, 1] - r >= 0) & (uv[:, 1] + r <= H - 1)).all())
    u = torch.arange(W, dtype=torch.float64)
    v = torch.arange(H, dtype=torch.float64)
    half = (((u[None, None, :] - uv[:, 0, None, None]) ** 2 + (v[None, :, None] - uv[:, 1, None, None]) ** 2
             < (r * r)[:, None, None]) & (v[None, :, None] < uv[:, 1, None, None]))  # [C, H, W]
    hit = skin[:, 0].detach().cpu() > 0.5
    return (half & hit).sum((-1, -2)).to(torch.float64) / half.sum((-1, -2)).to(torch.float64), inside


def facing_evidence(share: torch.Tensor, inside: bool, face_fraction: float, back_fraction: float) -> float:
    """The frame's facing evidence in [-1, 1] from the shares ``[C]`` (module docstring); 0 when
    not ``inside`` or a share is nan."""
    mean = float(share.mean())
    if not inside or mean != mean:
        return 0.0
    t = (mean - back_fraction) / (face_fraction - back_fraction)
    return float(min(1.0, max(-1.0, 2.0 * t - 1.0)))


def frame_facing_evidence(skin: torch.Tensor, blobs, focal_px: float, head_radius_mm: float, config) -> float:
    """The facing evidence of a frame from its skin masks ``[C, 1, H, W]`` and its blobs
    (``BlobObservation``; row 0 the face): 0 without a face blob; else ``facing_evidence`` of
    the skin above the face blob's centroid in a disc of the head's radius at the blob's depth
    (``config``: ``TrackConfig.tracker``'s ``facing_*`` fields); 0 when the head's radius is
    under ``facing_min_radius_px``."""
    if not bool(blobs.present[0]):
        return 0.0
    depth_mm = float(blobs.positions_mm[0, 2])
    if not depth_mm > 0 or head_radius_mm * focal_px / depth_mm < config.facing_min_radius_px:
        return 0.0  # behind the cameras, or a head too small to tell the hairline
    radius_px = torch.full((skin.shape[0],), head_radius_mm * focal_px / depth_mm, dtype=torch.float64)
    share, inside = blob_skin_above(skin, blobs.centroids_px[0], radius_px)
    return facing_evidence(share, inside, config.facing_face_fraction, config.facing_back_fraction)
