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
likelihood on ``[F * B, D]`` rows, each row reading its own frame's maps. When the tracker's
likelihood takes its fast path (Eq. 2 / 6 + Eq. 9, fused FK: the default) the log-likelihood is
``GridLogLikelihood``, the fast path's numbers written for autograd (a third fewer operations
than the reference path and none of its thin GEMMs); otherwise the reference path.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchmocap.blobs import BlobObservation
from torchmocap.body import BodyModel
from torchmocap.imaging import ImageMaps
from torchmocap.refine.grid_cost import GridLogLikelihood
from torchmocap.tracking.config import RefineConfig
from torchmocap.tracking.likelihood import LikelihoodFactory

__all__ = ["FrameCost", "FrameEvidence", "RefineSettings"]

RefineSettings = RefineConfig
"""The refinement's settings: the tracker configuration's ``refine`` section
(``tracking.config.RefineConfig``; steps, learning rate, prior, limits, candidates, smoothness)."""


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
        self.grid = GridLogLikelihood(likelihood) if likelihood.use_fast_path else None
        self.cache: dict = {}  # constants of the refinement per (kind, dtype, device): refine.linear

    def log_likelihood(self, q: torch.Tensor, evidence: FrameEvidence) -> torch.Tensor:
        """``q [F, B, D]`` -> ``[F, B]``, the tracker's log p(z | q) of each row on its frame
        (``GridLogLikelihood`` when the tracker's likelihood has its fast path)."""
        if self.grid is None:
            return self.reference_log_likelihood(q, evidence)
        return self.grid(q, evidence.maps.gradient, evidence.positions_mm, evidence.present)

    def reference_log_likelihood(self, q: torch.Tensor, evidence: FrameEvidence) -> torch.Tensor:
        """``log_likelihood`` on the tracker's reference path (``cue_inputs`` + ``cues.Likelihood``)."""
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
