"""The shirt-region root proposal: move some particles' root so that their torso lies on the shirt.

Condensation moves the root by Gaussian noise alone (15-20 mm a frame at 30 fps), so a person
who walks 1 m away within 1.5 s leaves the cloud behind, and the edge cue alone can hardly pull
it along in depth (at 3 m one pixel of disparity is ~240 mm). The shirt region says where the
torso went in every frame (``blobs.shirt_depth.measure_shirt_depth``: the centre of the lower
torso band, triangulated row by row). :class:`RootProposal` takes a random fraction of the
particles and translates each (its root's x and z; the pose, the turn and the height stay the
particle's own) so that its model torso point lands on the measured centre, plus Gaussian
noise of the measurement's size. The moved particles are then weighed by the full likelihood
like the others: a misplaced region gains nothing the silhouette and the blobs do not confirm.

The height (y) is left to the cues: the pelvis's height hardly changes when walking, and the
band's bottom row is the hem only while it is in view.
"""

from __future__ import annotations

import torch

from torchmocap.body import BodyModel
from torchmocap.blobs.shirt_depth import ShirtDepth

__all__ = ["RootProposal"]


class RootProposal:
    """``propose(q, centre_mm, sigma_mm, generator)`` for one body model.

    Args:
        model: the body model (its FK gives each particle's pelvis frame).
        fraction: the share of particles moved per frame, in (0, 1].
        torso_height_mm: the model torso point's height along the pelvis axis (the middle of the
            measured band; ``tracking.likelihood.torso_band_height_mm``).
        lateral_sigma_mm: the noise added to the moved particles' x (mm).
    """

    def __init__(self, model: BodyModel, fraction: float, torso_height_mm: float, lateral_sigma_mm: float = 20.0):
        names = model.dof_names
        self.model = model
        self.fraction = float(fraction)
        self.torso_height_mm = float(torso_height_mm)
        self.lateral_sigma_mm = float(lateral_sigma_mm)
        self.cols = torch.tensor([names.index("root_tx"), names.index("root_tz")], device=model.lower.device)
        self.pelvis_link = model.link_names.index("pelvis")

    def torso_points(self, q: torch.Tensor) -> torch.Tensor:
        """``q [..., N, D]`` -> ``[..., N, 3]`` the model torso points (left camera frame, mm)."""
        *lead, N, D = q.shape
        T = self.model.link_poses(q.reshape(-1, D))[:, self.pelvis_link].to(q.dtype)  # [M, 4, 4]
        points = T[:, :3, 2] * self.torso_height_mm + T[:, :3, 3]
        return points.reshape(*lead, N, 3)

    def __call__(self, q: torch.Tensor, centre_mm: torch.Tensor, depth_sigma_mm,
                 generator: torch.Generator) -> torch.Tensor:
        """Particles with some roots moved onto the measured torso centre.

        Args:
            q: ``[..., N, D]`` propagated particles (within the limits).
            centre_mm: ``[..., 3]`` the measured torso centre (left camera frame, mm).
            depth_sigma_mm: the noise of the moved particles' z (mm; float or ``[...]``).
            generator: picks the particles (each with probability ``fraction``) and draws the
                noise; on ``q``'s device.
        Returns:
            ``[..., N, D]``, clamped to the limits.
        """
        delta = centre_mm.to(q)[..., None, :] - self.torso_points(q)  # [..., N, 3]
        shift = delta[..., [0, 2]]  # x and z
        lateral = torch.as_tensor(self.lateral_sigma_mm, dtype=q.dtype, device=q.device)
        depth = torch.as_tensor(depth_sigma_mm, dtype=q.dtype, device=q.device)
        sigma = torch.stack(torch.broadcast_tensors(lateral, depth), -1)  # [..., 2]: x, z
        noise = torch.randn(shift.shape, generator=generator, device=q.device, dtype=q.dtype) * sigma[..., None, :]
        pick = torch.rand(q.shape[:-1], generator=generator, device=q.device) < self.fraction  # [..., N]
        new = q.clone()
        new[..., self.cols] = torch.where(pick[..., None], q[..., self.cols] + shift + noise, q[..., self.cols])
        return self.model.clamp(new)

    def for_shirt(self, torso: ShirtDepth | None, depth_sigma_mm: float, generator: torch.Generator):
        """The filter's ``propose`` callable for one frame's measured band (None: no proposal)."""
        if torso is None:
            return None
        centre = torso.centre_mm.to(self.model.lower.device)
        return lambda q: self(q, centre, depth_sigma_mm, generator)
