"""The refinement cost of poses on frames: the tracker's likelihood, a prior towards the
filter's estimate and soft joint limits, differentiable in q.

``FrameCost(likelihood, model, settings)(q [F, B, D], evidence, q_prior [F, D]) -> [F, B]``:
for B poses on each of F frames (the frames' maps and blobs in one ``FrameEvidence``)

    cost = -log p(z | q)                       (the tracker's reference likelihood path:
                                                edge cue by bilinear grid_sample on the spread
                                                gradient map, distance cue, region cue when
                                                configured, the tracker's own priors)
         + 1/2 |(q - q_prior) / (prior_scale * noise_sigma)|^2
         + 1/2 |relu(lower - q, q - upper) / limit_sigma|^2   (per DOF: rad or mm)

through FK, projection and lens distortion. No host synchronisation: one batched call of the
likelihood on ``[F * B, D]`` rows, each row reading its own frame's maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchmocap.blobs import BlobObservation
from torchmocap.body import BodyModel
from torchmocap.imaging import ImageMaps
from torchmocap.tracking.likelihood import LikelihoodFactory

__all__ = ["FrameCost", "FrameEvidence", "RefineSettings"]


@dataclass(frozen=True)
class RefineSettings:
    """The refinement's settings (rad for angles, mm for the root translation)."""

    steps: int = 6
    """Optimiser steps of the per-frame refinement."""
    step_sigmas: float = 0.3
    """Adam's learning rate in units of each DOF's motion noise sigma (``BodyModel.noise_sigma``)."""
    prior_scale: float = 3.0
    """The prior towards the filter's estimate: a Gaussian of ``prior_scale * noise_sigma`` per DOF."""
    limit_sigma_rad: float = 0.02
    """Soft joint limits: a quadratic penalty beyond ``model.lower/upper`` of this sigma (angles)."""
    limit_sigma_mm: float = 10.0
    """... and of this sigma for the root translation."""
    candidates: int = 1
    """Poses refined per frame: the estimate, plus the filter's best ``candidates - 1`` particles."""
    trajectory_steps: int = 150
    """Adam steps of the trajectory refinement."""
    accel_sigma_rad: float = 0.02
    """Smoothness: a Gaussian on each angle's second difference (rad / frame^2) at 30 fps."""
    accel_sigma_mm: float = 6.0
    """... and on the root translation's second difference (mm / frame^2) at 30 fps."""
    smooth_closeness: float = 1.0
    """Smoother: the closeness to the estimates, a Gaussian of ``smooth_closeness * noise_sigma``."""


@dataclass
class FrameEvidence:
    """The image evidence of F frames, as the likelihood reads it.

    Attributes:
        maps: ``ImageMaps`` with ``[F, C, 1, H, W]`` maps (``[C, 1, H, W]`` for one frame).
        positions_mm: ``[F, 3, 3]`` the face and hand blobs (left camera frame, mm).
        present: ``[F, 3]`` bool, which blobs were found.
    """

    maps: ImageMaps
    positions_mm: torch.Tensor
    present: torch.Tensor

    @staticmethod
    def single(maps: ImageMaps, blobs: BlobObservation, device=None) -> "FrameEvidence":
        """The evidence of one frame (maps ``[C, 1, H, W]``)."""
        m = ImageMaps(*(x[None].to(device) for x in (maps.gradient, maps.shirt, maps.skin)))
        return FrameEvidence(m, blobs.positions_mm[None].to(device), blobs.present[None].to(device))

    @staticmethod
    def stack(frames: list[tuple[ImageMaps, BlobObservation]], device=None) -> "FrameEvidence":
        """The evidence of several frames, ``[(maps [C, 1, H, W], blobs), ...]`` -> ``[F, ...]``."""
        maps = ImageMaps(*(torch.stack([getattr(m, k) for m, _ in frames]).to(device)
                           for k in ("gradient", "shirt", "skin")))
        return FrameEvidence(maps, torch.stack([b.positions_mm for _, b in frames]).to(device),
                             torch.stack([b.present for _, b in frames]).to(device))

    def to(self, dtype: torch.dtype) -> "FrameEvidence":
        """The maps and blob positions in ``dtype`` (the float64 test path)."""
        maps = ImageMaps(*(x.to(dtype) for x in (self.maps.gradient, self.maps.shirt, self.maps.skin)))
        return FrameEvidence(maps, self.positions_mm.to(dtype), self.present)

    def select(self, index: torch.Tensor) -> "FrameEvidence":
        """The frames ``index [F']`` (long)."""
        maps = ImageMaps(*(x[index] for x in (self.maps.gradient, self.maps.shirt, self.maps.skin)))
        return FrameEvidence(maps, self.positions_mm[index], self.present[index])


class FrameCost:
    """The refinement cost (module docstring), for poses ``q [F, B, D]`` on F frames.

    Args:
        likelihood: the tracker's ``LikelihoodFactory`` (its configured cues and priors).
        model: the body model (limits, motion noise).
        settings: ``RefineSettings``.
    """

    def __init__(self, likelihood: LikelihoodFactory, model: BodyModel, settings: RefineSettings = RefineSettings()):
        self.likelihood, self.model, self.settings = likelihood, model, settings
        s = settings
        self.limit_sigma = torch.where(model.is_angle, s.limit_sigma_rad, s.limit_sigma_mm)  # [D]

    def log_likelihood(self, q: torch.Tensor, evidence: FrameEvidence) -> torch.Tensor:
        """``q [F, B, D]`` -> ``[F, B]``, the tracker's log p(z | q) of each row on its frame."""
        F, B, D = q.shape
        positions = evidence.positions_mm[:, None].expand(F, B, 3, 3).reshape(F * B, 3, 3)
        present = evidence.present[:, None].expand(F, B, 3).reshape(F * B, 3)
        blobs = BlobObservation(positions, present, torch.zeros(0), torch.zeros(0))
        fn = self.likelihood.make(evidence.maps, blobs, chunked=False)
        return fn(q.reshape(F * B, D)).reshape(F, B)

    def penalties(self, q: torch.Tensor, q_prior: torch.Tensor | None) -> torch.Tensor:
        """``q [..., D]`` -> ``[...]``: the soft joint limits plus, with ``q_prior [..., D]``
        (broadcast), the Gaussian prior towards it."""
        m = self.model
        over = (m.lower.to(q) - q).clamp(min=0) + (q - m.upper.to(q)).clamp(min=0)
        cost = 0.5 * (over / self.limit_sigma.to(q)).square().sum(-1)
        if q_prior is not None:
            z = (q - q_prior) / (self.settings.prior_scale * m.noise_sigma.to(q))
            cost = cost + 0.5 * z.square().sum(-1)
        return cost

    def __call__(self, q: torch.Tensor, evidence: FrameEvidence, q_prior: torch.Tensor | None) -> torch.Tensor:
        """``q [F, B, D]``, ``q_prior [F, D]`` (or None) -> the cost ``[F, B]``."""
        prior = None if q_prior is None else q_prior[:, None]
        return self.penalties(q, prior) - self.log_likelihood(q, evidence)
