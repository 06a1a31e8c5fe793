"""The turn proposal: move some particles to the other facing mode (front <-> back).

A person seen from the back casts nearly the silhouette of the same person seen from the front
with left and right exchanged: the image does not say which way the torso faces, and a cloud
drawn around facing the cameras stays there (a back view was tracked as a front view with the
labels swapped, 378 mm against 114 mm with them exchanged). :class:`TurnProposal` takes a random
fraction of the particles and moves each to its *depth mirror*: the pose reflected in the
frontal plane through its pelvis (camera z -> 2 z_pelvis - z) with the left and right limbs
exchanged so that it is a body again. Every key point keeps its image position up to
perspective (the near hand becomes the far hand at the same place in the image), so the moved
particles fit the silhouette as well as before, and the cues that do tell front from back (the
face cue ``cues.facing``, the hand blobs' depths, ``cues.hand_matching: either``) decide.

In DOFs (the body frame x forward, y left, z up; the base rotation ``body.R_CAMERA_BODY`` turns
x into the camera's -z): the root's turn ``yaw -> pi - yaw`` (wrapped to [-pi, pi]), its tilt
``roll -> -roll``, the lean kept; the neck's turn and tilt negated; every ``left_*`` DOF
exchanged with its ``right_*`` one (the skeleton's left and right joint axes are mirror images,
so the values carry over unchanged); the root translation kept.
"""

from __future__ import annotations

import math

import torch

from torchmocap.body import BodyModel

__all__ = ["TurnProposal", "chain", "depth_mirror_columns"]


def depth_mirror_columns(dof_names: list[str]) -> tuple[torch.Tensor, torch.Tensor, int]:
    """The depth mirror as a column map: ``(source [D] long, sign [D], yaw column)``; the
    mirrored ``q'[:, k] = sign[k] * q[:, source[k]]`` for every column but the yaw.

    Raises:
        ValueError: a ``left_*`` DOF without its ``right_*`` counterpart (or the reverse), or
            no ``root_yaw``.
    """
    index = {n: k for k, n in enumerate(dof_names)}
    source = list(range(len(dof_names)))
    for name, k in index.items():
        for a, b in (("left_", "right_"), ("right_", "left_")):
            if name.startswith(a):
                other = b + name[len(a):]
                if other not in index:
                    raise ValueError(f"turn proposal: DOF {name!r} has no mirror {other!r}")
                source[k] = index[other]
    if "root_yaw" not in index:
        raise ValueError("turn proposal: the body has no 'root_yaw' DOF")
    sign = torch.ones(len(dof_names))
    for name in ("root_roll", "neck_yaw", "neck_roll"):
        if name in index:
            sign[index[name]] = -1.0
    return torch.tensor(source), sign, index["root_yaw"]


class TurnProposal:
    """``propose(q, generator)``: a random ``fraction`` of the particles moved to their depth
    mirror (module docstring), clamped to the limits.

    Args:
        model: the body model (its DOF names and limits).
        fraction: the share of particles moved per frame, in (0, 1].
    """

    def __init__(self, model: BodyModel, fraction: float):
        dev = model.lower.device
        source, sign, self.yaw_col = depth_mirror_columns(list(model.dof_names))
        self.source, self.sign = source.to(dev), sign.to(dev)
        self.model = model
        self.fraction = float(fraction)

    def mirror(self, q: torch.Tensor) -> torch.Tensor:
        """``q [..., D]`` -> ``[..., D]`` every particle's depth mirror (not clamped)."""
        new = q[..., self.source] * self.sign.to(q.dtype)
        turn = math.pi - q[..., self.yaw_col]
        new[..., self.yaw_col] = torch.remainder(turn + math.pi, 2 * math.pi) - math.pi
        return new

    def __call__(self, q: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """``q [..., N, D]`` -> ``[..., N, D]``: each particle mirrored with probability
        ``fraction`` (``generator`` on ``q``'s device), then clamped to the limits."""
        pick = torch.rand(q.shape[:-1], generator=generator, device=q.device) < self.fraction
        return self.model.clamp(torch.where(pick[..., None], self.mirror(q), q))

    def for_frame(self, generator: torch.Generator):
        """The filter's ``propose`` callable for one frame."""
        return lambda q: self(q, generator)


def chain(*proposals):
    """The proposals that are not None applied in turn (``q -> q``), or None when none is."""
    steps = [p for p in proposals if p is not None]
    if len(steps) <= 1:
        return steps[0] if steps else None

    def propose(q: torch.Tensor) -> torch.Tensor:
        for p in steps:
            q = p(q)
        return q
    return propose
