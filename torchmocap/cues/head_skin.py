"""The head-skin cue: is the skin where each particle's face would be, and not where its hair would be?

The silhouette of a person is nearly the same from the front and from the back (left and right
exchanged), so the edge cue cannot tell the two facing modes apart; the head can. Each particle
predicts, from its own head pose, which parts of its head the cameras see: points on a sphere
of the head's radius about its centre, in the head's frame (x forward, y left, z up), labelled
*face* (the front below the forehead: ``x > FACE_FORWARD``, ``z < FACE_BELOW``) or *hair* (the
crown, ``z > HAIR_ABOVE``, and the back above the nape, ``x < HAIR_BEHIND`` and ``z >
NAPE_BELOW``); the rest (the sides, the chin, the nape) is not labelled, as hairlines differ. A
point is seen by a camera when its outward normal points towards that camera's centre. The
skin mask, read bilinearly at the seen points' projections (``cues.edge.sample_map``: lens
distortion included), should be 1 at face points and 0 at hair points; the cue is the mean
agreement over the seen labelled points of both cameras, mapped to [-1, 1] (+1 all agree, 0
nothing seen), times a weight in nats. A head imaged smaller than a given radius says nothing.

Unlike a frame-level "is there a face" test, the prediction is the particle's: a bowed head shows
its crown's hair above the face, a head turned sideways shows half a face, and a particle
explains them with its own pitch and yaw. Pure torch, batched over particles and points.
"""

from __future__ import annotations

import math

import torch

from torchmocap.cues.edge import sample_map

__all__ = ["FACE", "HAIR", "head_directions", "head_skin_agreement", "log_p_head_skin"]

FACE, HAIR = 1.0, -1.0
FACE_FORWARD, FACE_BELOW = 0.55, 0.3
HAIR_ABOVE, HAIR_BEHIND, NAPE_BELOW = 0.75, -0.4, -0.15


def head_directions(count: int = 64, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """``(directions [S, 3], labels [S])``: the labelled points of a Fibonacci sphere of
    ``count`` unit directions in the head frame (x forward, y left, z up); labels ``FACE`` or
    ``HAIR`` (unlabelled points are left out)."""
    k = torch.arange(count, dtype=torch.float64) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = torch.sqrt(1.0 - z * z)
    d = torch.stack((r * torch.cos(phi), r * torch.sin(phi), z), -1)
    face = (d[:, 0] > FACE_FORWARD) & (d[:, 2] < FACE_BELOW)
    hair = (d[:, 2] > HAIR_ABOVE) | ((d[:, 0] < HAIR_BEHIND) & (d[:, 2] > NAPE_BELOW))
    keep = face | hair
    labels = torch.where(face, torch.tensor(FACE, dtype=torch.float64), torch.tensor(HAIR, dtype=torch.float64))
    return d[keep].to(dtype), labels[keep].to(dtype)


def head_skin_agreement(skin: torch.Tensor, centre_mm: torch.Tensor, axes: torch.Tensor, radius_mm: float, rig,
                        directions: torch.Tensor, labels: torch.Tensor, min_radius_px: float = 0.0) -> torch.Tensor:
    """Per particle, how well the skin mask agrees with its head's predicted face and hair.

    Args:
        skin: ``[C, 1, H, W]`` skin masks in [0, 1] (or ``[S, C, 1, H, W]``: ``cues.edge.sample_map``).
        centre_mm: ``[N, 3]`` head centres (mm, left camera frame).
        axes: ``[N, 3, 3]`` head frames, columns forward / left / up (left camera frame).
        radius_mm: the head sphere's radius.
        rig: the stereo rig (``project_with_depth``, each camera's ``center_world_mm``).
        directions, labels: ``head_directions()`` (on the particles' device and dtype).
        min_radius_px: a camera whose image of the head is smaller than this radius says nothing
            (an opened skin mask keeps too little of a small face to tell it from hair).
    Returns:
        ``[N]`` in [-1, 1]: 2 * (mean agreement over the seen labelled points) - 1; 0 where no
        labelled point is seen.
    """
    normals = torch.einsum("nij,sj->nsi", axes, directions)  # [N, S, 3]
    points = centre_mm[:, None, :] + radius_mm * normals
    uv, depth = rig.project_with_depth(points)  # [N, S, C, 2], [N, S, C]
    centres = torch.stack([cam.center_world_mm for cam in rig.cameras]).to(points)  # [C, 3]
    towards = ((centres[None, None] - points[:, :, None]) * normals[:, :, None]).sum(-1)  # [N, S, C]
    H, W = skin.shape[-2:]
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= W - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= H - 1)
    focal = torch.stack([cam.K[0, 0] for cam in rig.cameras]).to(points)  # [C]
    head_depth = depth.mean(1, keepdim=True).clamp(min=1.0)  # [N, 1, C]
    large = radius_mm * focal / head_depth >= min_radius_px
    seen = (towards > 0) & (depth > 0) & inside & large
    uv = torch.where(seen[..., None], uv, torch.zeros_like(uv))  # finite points for the read
    s = sample_map(skin, uv.transpose(1, 2).contiguous())  # [N, C, S]
    agree = torch.where(labels > 0, s, 1.0 - s)  # labels [S] broadcast on the last axis
    seen_t = seen.transpose(1, 2).to(s.dtype)
    count = seen_t.sum((-1, -2))
    mean = (agree * seen_t).sum((-1, -2)) / count.clamp(min=1.0)
    return torch.where(count > 0, 2.0 * mean - 1.0, torch.zeros_like(mean))


def log_p_head_skin(agreement: torch.Tensor, weight: float) -> torch.Tensor:
    """The cue in nats: ``weight * agreement`` (``[N]``)."""
    return weight * agreement
