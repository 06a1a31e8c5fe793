"""Cues that tell a front view from a back view.

The silhouette of a person is nearly the same from the front and from the back with left and
right exchanged (``tracking.turn_proposal``), so the edge cue cannot tell the two facing modes
apart; two things can:

- the face: a front view shows skin over most of the head's disc, a back view hair with at
  most the neck below it. ``log_p_facing`` weighs each particle by how far its face points
  towards the cameras (``facing_towards_camera``: the cosine between the head's forward axis
  and the direction from the head to the camera) times the frame's evidence in [-1, 1] (+1: the
  head's disc is skin, -1: it is seen without skin; the tracker measures it);
- the hands, matched per particle: Eq. 9 with the hand blobs' left / right labels taken as they
  fit the particle best (``log_p_distance_either_hands``), so that labels given by the image
  side or by the last estimate's facing do not veto the other mode.

Pure torch.
"""

from __future__ import annotations

import torch

from torchmocap.cues.distance import log_p_distance_missing

__all__ = ["HANDS_EXCHANGED", "facing_towards_camera", "log_p_facing", "log_p_distance_both_ways",
           "log_p_distance_either_hands"]

HANDS_EXCHANGED = [0, 2, 1]
"""The blob rows (face, left hand, right hand) with the two hands exchanged."""


def facing_towards_camera(forward: torch.Tensor, head_mm: torch.Tensor) -> torch.Tensor:
    """Cosine between the head's forward axis and the direction from the head to the camera
    centre (the origin of the left camera frame): +1 the face points at the camera, -1 away.

    Args:
        forward: ``[..., 3]`` the head's forward axis (unit, left camera frame).
        head_mm: ``[..., 3]`` the head's centre (mm, left camera frame).
    Returns:
        ``[...]``.
    """
    return -(forward * head_mm).sum(-1) / torch.linalg.norm(head_mm, dim=-1).clamp(min=1e-6)


def log_p_facing(facing: torch.Tensor, evidence, weight: float) -> torch.Tensor:
    """The facing cue: ``weight * evidence * facing`` (nats).

    Args:
        facing: ``[N]`` per particle, in [-1, 1] (``facing_towards_camera``).
        evidence: the frame's evidence in [-1, 1] (float, or a tensor broadcastable to ``[N]``):
            +1 a face is seen at the head, -1 the head is seen without skin, 0 no evidence.
        weight: nats between a particle facing the cameras and one facing sideways at
            evidence 1 (twice that to one facing away).
    Returns:
        ``[N]``.
    """
    return facing * (evidence * weight)


def log_p_distance_both_ways(model_points_mm: torch.Tensor, blob_positions_mm: torch.Tensor, present: torch.Tensor,
                             sigma_d_mm: float, depth_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 9 (``log_p_distance_missing``) with the blob rows as given and with the two hand rows
    exchanged (positions and presence): ``(given, exchanged)``, each ``[..., N]``; shapes as
    :func:`log_p_distance_either_hands`."""
    swap = HANDS_EXCHANGED
    given = log_p_distance_missing(model_points_mm, blob_positions_mm, present, sigma_d_mm, depth_weight)
    exchanged = log_p_distance_missing(model_points_mm, blob_positions_mm[..., swap, :], present[..., swap],
                                       sigma_d_mm, depth_weight)
    return given, exchanged


def log_p_distance_either_hands(model_points_mm: torch.Tensor, blob_positions_mm: torch.Tensor,
                                present: torch.Tensor, sigma_d_mm: float, depth_weight: float = 1.0) -> torch.Tensor:
    """Eq. 9 (``log_p_distance_missing``) with the two hand blobs' labels taken per particle as
    they fit it best: the larger of the cue with the rows (face, left, right) as given and with
    the two hand rows exchanged (positions and presence).

    Args:
        model_points_mm: ``[..., N, 3, 3]`` model face, left hand, right hand.
        blob_positions_mm: ``[3, 3]`` (or ``[..., 1, 3, 3]``) the blobs in that order.
        present: ``[3]`` (or ``[..., 1, 3]``) bool.
        sigma_d_mm, depth_weight: as ``log_p_distance_missing``.
    Returns:
        ``[..., N]``.
    """
    return torch.maximum(*log_p_distance_both_ways(model_points_mm, blob_positions_mm, present, sigma_d_mm,
                                                   depth_weight))
