"""The hand-blob proposal: move some particles' arms so that their hands lie on the hand blobs.

Condensation moves each particle by Gaussian noise alone (the paper: sigma per DOF times the
amplification); an arm that swings ~0.2 rad a frame in two joints at once (an overhead swing,
a punch) leaves the whole cloud behind, and the distance cue can only weigh what the noise
happened to reach. The hand blobs say where the hands went: :class:`HandProposal` takes a
random fraction of the particles per arm and solves that arm's IK onto its blob
(``body.arm_ik.arm_to_point``: the elbow from the shoulder-to-blob distance of the particle's own
torso, the shoulder rotated least from the particle's own rotation). The moved particles are
then weighed by the full likelihood like the others, so a mislabelled or misplaced blob gains
nothing the silhouette does not confirm.
"""

from __future__ import annotations

import torch

from torchmocap.blobs import BlobObservation
from torchmocap.body import BodyModel
from torchmocap.body.arm_ik import arm_to_point

__all__ = ["ARM_DOFS", "SIDES", "HandProposal"]

ARM_DOFS = ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow")
"""The arm DOFs of ``body.skeleton``, shoulder to elbow (``{side}_{joint}``)."""
SIDES = ("left", "right")


class HandProposal:
    """``propose(q, hands_mm, present, generator)`` for one body model.

    Args:
        model: the body model (its FK gives each particle's torso and shoulders).
        fraction: the share of particles moved per arm and frame, in (0, 1].
        reach_margin_mm: a blob up to this far beyond a particle's arm length still moves it
            (the straight arm points at the blob): when a fast swing has dragged the torso
            off, few particles' shoulders are within an arm's length of the hand.
    """

    def __init__(self, model: BodyModel, fraction: float, reach_margin_mm: float = 150.0):
        names, links = model.dof_names, model.link_names
        dev = model.lower.device
        self.model = model
        self.fraction = float(fraction)
        self.arm_cols = torch.tensor([[names.index(f"{side}_{j}") for j in ARM_DOFS] for side in SIDES], device=dev)
        self.pelvis_link = links.index("pelvis")
        self.upper_arm_links = torch.tensor([links.index(f"{side}_upper_arm") for side in SIDES], device=dev)
        self.sign = torch.tensor([1.0, -1.0], device=dev)  # the skeleton's left / right axis sign
        s = model.subject
        self.upper_mm = float(s.upper_arm_length)
        self.lower_mm = float(s.forearm_length + s.hand_length)
        self.elbow_max = float(model.upper[self.arm_cols[0, 3]])
        self.reach_margin_mm = float(reach_margin_mm)

    def torso_and_shoulders(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``q [M, D]`` -> the pelvis rotations ``[M, 3, 3]`` and the shoulders (the upper arms'
        origins) ``[M, 2, 3]`` (mm). With the fused FK, read from its particle-last frames: the
        same values as ``link_poses`` without gathering, transposing and padding all L links to
        ``[M, L, 4, 4]``."""
        return self._arm_frames(q, hands=False)[:2]

    def _arm_frames(self, q: torch.Tensor, hands: bool):
        """``torso_and_shoulders`` of ``q [M, D]`` and, with ``hands``, the model's hand points
        ``[M, 2, 3]`` (the blob points, ``BodyModel.blob_points``) from the same FK (else None)."""
        if self.model.fk_kind != "fused":
            poses = self.model.link_poses(q)
            points = self.model.blob_points_from_links(poses)[:, 1:] if hands else None
            return poses[:, self.pelvis_link, :3, :3], poses[:, self.upper_arm_links, :3, 3], points
        fk = self.model.fused_fk
        T = fk.frames_particles_last(q)  # [F, 3, 4, M]
        R_torso = T[fk.out_index[self.pelvis_link], :, :3].permute(2, 0, 1)  # [M, 3, 3]
        shoulders = T[fk.out_index[self.upper_arm_links], :, 3].permute(2, 0, 1)  # [M, 2, 3]
        return R_torso, shoulders, (self.model.blob_points_from_frames(T)[:, 1:] if hands else None)

    def __call__(self, q: torch.Tensor, hands_mm: torch.Tensor, present: torch.Tensor,
                 generator: torch.Generator, either=False) -> torch.Tensor:
        """Particles with some arms moved onto the hand blobs.

        Args:
            q: ``[..., N, D]`` propagated particles (within the limits).
            hands_mm: ``[..., 2, 3]`` left and right hand blob positions (left camera frame).
            present: ``[..., 2]`` bool, which blobs were seen (the others move no arm).
            generator: picks the particles (``fraction`` of each arm, independently); on
                ``q``'s device, as the model (its index tensors are fixed at construction).
            either: the hands either way (``cues.hand_matching: either``; bool, or ``[...]`` per
                row of particles): a particle whose hands lie nearer the blobs exchanged (summed
                distance over the blobs seen) has its left arm moved onto the right-labelled
                blob and the reverse, so that the proposal does not undo a turn or hold crossed
                arms the wrong way round; its hands come from the same FK as its torso.
        Returns:
            ``[..., N, D]``, clamped to the limits.
        """
        *lead, N, D = q.shape
        use_either = torch.is_tensor(either) or bool(either)
        R_torso, shoulders, model_hands = self._arm_frames(q.reshape(-1, D), hands=use_either)
        R_torso = R_torso.reshape(*lead, N, 1, 3, 3).expand(*lead, N, 2, 3, 3).to(q.dtype)  # [..., N, 2, 3, 3]
        shoulders = shoulders.reshape(*lead, N, 2, 3).to(q.dtype)  # [..., N, 2, 3]
        arm_q = q[..., self.arm_cols]  # [..., N, 2, 4]
        target = hands_mm.to(q)[..., None, :, :].expand_as(shoulders)
        seen = present.to(q.device)[..., None, :].expand(*lead, N, 2)  # [..., N, 2]
        if use_either:
            model_hands = model_hands.reshape(*lead, N, 2, 3).to(q.dtype)
            given = torch.where(seen, torch.linalg.norm(model_hands - target, dim=-1), 0.0).sum(-1)
            swapped = torch.where(seen.flip(-1), torch.linalg.norm(model_hands - target.flip(-2), dim=-1), 0.0).sum(-1)
            exchange = (swapped < given) & torch.as_tensor(either, device=q.device)[..., None]  # [..., N]
            target = torch.where(exchange[..., None, None], target.flip(-2), target)
            seen = torch.where(exchange[..., None], seen.flip(-1), seen)
        solved, reachable = arm_to_point(R_torso, shoulders, target, arm_q, self.sign, self.upper_mm,
                                         self.lower_mm, self.elbow_max, self.reach_margin_mm)
        pick = torch.rand(q.shape[:-1] + (2,), generator=generator, device=q.device) < self.fraction
        move = pick & reachable & seen
        new = q.clone()
        new[..., self.arm_cols] = torch.where(move[..., None], solved, arm_q)
        return self.model.clamp(new)

    def for_blobs(self, blobs: BlobObservation, generator: torch.Generator, either=False):
        """The filter's ``propose`` callable for one frame's blobs (rows 1, 2: the hands), the
        hands either way where ``either`` says (see ``__call__``)."""
        hands = blobs.positions_mm[..., 1:, :].to(self.model.lower.device)
        present = blobs.present[..., 1:].to(self.model.lower.device)
        return lambda q: self(q, hands, present, generator, either)
