"""The start-up: a first particle cloud for a (re-)initialisation, with no pose given.

Particles are drawn around the root implied by the shirt region or the face blob (or, without
either, over the whole field of view), the arms anywhere in their limits; the distance cue then
drags the cloud onto the person within a few frames (the paper's Fig. 8), helped by the wider,
annealed search of the first ``tracker.init_frames`` frames.
"""

from __future__ import annotations

import torch

from torchmocap.blobs import BlobObservation, ShirtAnchor
from torchmocap.body import BodyModel
from torchmocap.tracking.config import TrackerConfig

__all__ = ["Initialiser"]


class Initialiser:
    """``initialiser(blobs, shirt, generator) -> q [N, D]``.

    Args:
        config: ``TrackConfig.tracker`` (the ``init_*`` fields).
        model: the body model, on the particles' device.
        rig: the stereo rig (the field of view of the ``view`` start).
        particles: N.
    """

    def __init__(self, config: TrackerConfig, model: BodyModel, rig, particles: int):
        self.config, self.model, self.rig, self.N = config, model, rig, int(particles)

    def __call__(self, blobs: BlobObservation, shirt: ShirtAnchor | None, generator: torch.Generator) -> torch.Tensor:
        """``[N, D]`` particles around a first guess of the root (``tracker.init_anchor``), arms
        anywhere in their limits, within the model's limits."""
        m, t, g = self.model, self.config, generator
        N, D = self.N, m.D
        dev = m.lower.device
        u = torch.rand(N, D, generator=g, device=dev)
        q = m.lower + u * (m.upper - m.lower)
        i = m.dof_names.index
        q[:, i("neck_yaw"):i("neck_roll") + 1] *= t.init_neck_fraction
        s = m.subject
        noise = t.init_position_sigma_mm * torch.randn(N, 3, generator=g, device=dev)
        if shirt is not None and t.init_anchor == "shirt":
            # the shirt's bottom is a little below the pelvis, its visible front ahead of it
            pelvis = shirt.bottom_mm.to(dev) + torch.tensor(
                [0.0, -t.init_pelvis_below_shirt * s.torso_length, t.init_pelvis_behind_shirt * s.torso_depth_radius],
                device=dev)
            q[:, 0:3] = pelvis + noise
        elif bool(blobs.present[0]) and t.init_anchor in ("shirt", "face"):
            head = blobs.positions_mm[0].to(dev)
            # the blob is the face, a little in front of and below the head centre (body table)
            face = m.spec.blob_points[0].offset(s)  # in the head frame: x forward, z up
            pelvis = head + torch.tensor([0.0, s.torso_length + face[2], face[0]], device=dev)
            q[:, 0:3] = pelvis + noise
        else:
            near, far = t.init_depth_range_mm
            z = near + (far - near) * torch.rand(N, generator=g, device=dev)
            half_w = z * self.rig.width / 2 / float(self.rig.left.K[0, 0])
            half_h = z * self.rig.height / 2 / float(self.rig.left.K[1, 1])
            q[:, 0] = (2 * torch.rand(N, generator=g, device=dev) - 1) * half_w * t.init_view_fraction
            q[:, 1] = (2 * torch.rand(N, generator=g, device=dev) - 1) * half_h * t.init_view_fraction \
                + t.init_view_height_mm
            q[:, 2] = z
        q[:, i("root_yaw")] = t.init_yaw_sigma_rad * torch.randn(N, generator=g, device=dev)
        q[:, i("root_pitch")] = t.init_lean_sigma_rad * torch.randn(N, generator=g, device=dev)
        q[:, i("root_roll")] = t.init_lean_sigma_rad * torch.randn(N, generator=g, device=dev)
        return m.clamp(q)
