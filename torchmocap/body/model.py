"""The articulated body model: DOF names, limits, rest pose, batched FK, key points, edges."""

from __future__ import annotations

from dataclasses import dataclass

import pytorch_kinematics as pk
import torch

from torchmocap.geometry.camera import StereoRig
from torchmocap.body.edges import EdgeSamples, SilhouetteEdges
from torchmocap.body.kinematics import FusedFK, reference_fk, rotate_particles_last
from torchmocap.body.skeleton import SKELETONS, SkeletonSpec
from torchmocap.body.subject import SubjectMeasurements
from torchmocap.body.urdf import build_urdf

__all__ = ["BodyPose", "BodyModel", "JOINT_NAMES"]

JOINT_NAMES = ("pelvis", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
               "right_shoulder", "right_elbow", "right_wrist", "right_hand")
"""The 11 key points of every output and of the ground truth (docs/formats.md)."""

BLOB_JOINTS = ("head", "left_hand", "right_hand")
"""Key points observed as skin-colour blobs (the distance cue's f_i(s))."""


@dataclass(frozen=True)
class BodyPose:
    """Kinematics of N configurations.

    Attributes:
        link_poses: ``[N, L, 4, 4]`` T_world_link for ``BodyModel.link_names`` (mm).
        keypoints_mm: ``[N, K, 3]`` key points in the world (left camera) frame.
    """

    link_poses: torch.Tensor
    keypoints_mm: torch.Tensor


class BodyModel(torch.nn.Module):
    """A subject's articulated body: ``q [N, D] -> BodyPose`` and silhouette edges.

    Args:
        subject: body measurements (mm).
        kind: ``"upper17"`` (the paper's model) or ``"full25"``.
        fk: ``"fused"`` (default, fast) or ``"pk"`` (pytorch-kinematics' own FK).

    >>> model = BodyModel(SubjectMeasurements())
    >>> model.D, model.K
    (17, 11)
    >>> model.forward(model.rest_pose[None]).keypoints_mm.shape
    torch.Size([1, 11, 3])
    """

    def __init__(self, subject: SubjectMeasurements | None = None, kind: str = "upper17", fk: str = "fused"):
        super().__init__()
        if kind not in SKELETONS:
            raise ValueError(f"unknown body model '{kind}' (known: {', '.join(SKELETONS)})")
        if fk not in ("fused", "pk"):
            raise ValueError(f"unknown FK '{fk}' (use 'fused' or 'pk')")
        self.subject = subject or SubjectMeasurements()
        self.spec: SkeletonSpec = SKELETONS[kind]
        self.kind = kind
        self.fk_kind = fk
        dofs = self.spec.dofs
        self.dof_names = [d.name for d in dofs]
        self.link_names = [s.link for s in self.spec.segments]
        self.keypoint_names = [k.name for k in self.spec.keypoints]
        self.urdf = build_urdf(self.spec, self.subject)
        self.chain = pk.build_chain_from_urdf(self.urdf)
        self.fused_fk = FusedFK(self.chain, self.dof_names, self.link_names)
        self.register_buffer("lower", torch.tensor([d.lower for d in dofs]))
        self.register_buffer("upper", torch.tensor([d.upper for d in dofs]))
        self.register_buffer("rest_pose", torch.tensor([d.rest for d in dofs]))
        self.register_buffer("noise_sigma", torch.tensor([d.noise for d in dofs]))
        self.register_buffer("is_angle", torch.tensor([d.kind == "revolute" for d in dofs]))
        self.register_buffer("kp_link", torch.tensor([self.link_names.index(k.link) for k in self.spec.keypoints]))
        self.register_buffer("kp_offset", torch.tensor([k.offset(self.subject) for k in self.spec.keypoints]))
        self.register_buffer("blob_index", torch.tensor([self.keypoint_names.index(n) for n in BLOB_JOINTS]))
        blobs = self.spec.blob_points
        self.register_buffer("blob_link", torch.tensor([self.link_names.index(k.link) for k in blobs]))
        self.register_buffer("blob_offset", torch.tensor([k.offset(self.subject) for k in blobs]))

    @property
    def D(self) -> int:
        return len(self.dof_names)

    @property
    def K(self) -> int:
        return len(self.keypoint_names)

    def clamp(self, q: torch.Tensor) -> torch.Tensor:
        """``q [..., D]`` clamped to the joint limits."""
        return torch.maximum(torch.minimum(q, self.upper), self.lower)

    def link_poses(self, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D]`` -> ``[N, L, 4, 4]`` T_world_link (float32)."""
        if self.fk_kind == "pk":
            return reference_fk(self.chain, q, self.dof_names, self.link_names)
        return self.fused_fk(q)

    def keypoints_from_links(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``[N, L, 4, 4]`` -> key points ``[N, K, 3]`` (mm, world frame)."""
        R = link_poses[:, self.kp_link, :3, :3]
        t = link_poses[:, self.kp_link, :3, 3]
        return (R @ self.kp_offset[:, :, None])[..., 0] + t

    def blob_points_from_links(self, link_poses: torch.Tensor) -> torch.Tensor:
        """``[N, L, 4, 4]`` -> ``[N, 3, 3]`` where the face and hand blobs' centroids sit (mm)."""
        R = link_poses[:, self.blob_link, :3, :3]
        t = link_poses[:, self.blob_link, :3, 3]
        return (R * self.blob_offset[None, :, None, :]).sum(-1) + t

    def blob_points_from_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """FK frames particle last ``[F, 3, 4, N]`` (``FusedFK.frames_particles_last``) ->
        ``[N, 3, 3]``, as ``blob_points_from_links``."""
        T = frames[self.fused_fk.out_index[self.blob_link]]  # [3, 3, 4, N]
        points = rotate_particles_last(T[:, :, :3], self.blob_offset[:, None])[:, 0] + T[:, :, 3]  # [3, 3, N]
        return points.permute(2, 0, 1)

    def forward(self, q: torch.Tensor) -> BodyPose:
        """``q [N, D]`` (rad, root translation mm) -> ``BodyPose``. Does not clamp."""
        poses = self.link_poses(q)
        return BodyPose(poses, self.keypoints_from_links(poses))

    def keypoints(self, q: torch.Tensor) -> torch.Tensor:
        """``q [N, D]`` -> ``[N, K, 3]`` key points (mm)."""
        return self.forward(q).keypoints_mm

    def edge_sampler(self, rig: StereoRig, spacing_px: float = 1.0, min_distance_mm: float = 1500.0,
                     garments: tuple[str, ...] = ("shirt",), parts: tuple[str, ...] | None = None) -> SilhouetteEdges:
        """A ``SilhouetteEdges`` for the cone parts covered by ``garments`` (optionally only the
        named ``parts``), on ``rig``'s cameras."""
        prims = [p for p in self.spec.primitives if p.kind == "cone" and p.garment in garments
                 and (parts is None or p.name in parts)]
        sampler = SilhouetteEdges(prims, [self.link_names.index(p.link) for p in prims], self.subject,
                                  rig.to(dtype=torch.float64), spacing_px, min_distance_mm)
        return sampler.to(self.lower.device)

    def edges(self, q_or_pose, rig: StereoRig, spacing_px: float = 1.0, with_normals: bool = True) -> EdgeSamples:
        """Silhouette edges of the shirt parts, ``[N, C, P, 2]`` (convenience; build a sampler once
        with ``edge_sampler`` on the hot path)."""
        pose = q_or_pose if isinstance(q_or_pose, BodyPose) else self.forward(q_or_pose)
        return self.edge_sampler(rig, spacing_px)(pose.link_poses, with_normals)
