"""Differentiable refinement of the tracker's estimates (docs/refinement.md).

- ``cost``: ``FrameCost``, the negative log-likelihood of poses on their frames (the tracker's
  reference likelihood path: edge cue by bilinear ``grid_sample``, distance cue, region cue when
  configured) + a prior towards the filter's estimate + soft joint limits; ``FrameEvidence``,
  the frames' maps and blobs; ``RefineSettings``.
- ``frame``: ``refine_poses``, a few Adam steps per frame from the estimate (and the filter's
  best particles), batched, no host synchronisation in the loop; by default on the geometry
  linearised once a frame (``linear``: ``LinearisedCost``, ``refine.linearise``).
- ``adam``: ``AdamSteps``, Adam written out on tensors.
- ``trajectory``: ``refine_trajectory`` (all frames jointly, with a smoothness term on the
  acceleration) and ``smooth_trajectory`` (the pure smoother, no images).
- ``online``: ``FrameRefiner``, per-frame refinement inside ``track`` (``--refine frame``).
- ``offline``: ``refine_run``, a run folder refined into another (``python -m torchmocap.refine``).
"""

from torchmocap.refine.cost import FrameCost, FrameEvidence, RefineSettings
from torchmocap.refine.frame import candidate_poses, refine_poses
from torchmocap.refine.trajectory import refine_trajectory, smooth_trajectory, smoothness_cost

__all__ = ["FrameCost", "FrameEvidence", "RefineSettings", "candidate_poses", "refine_poses",
           "refine_trajectory", "smooth_trajectory", "smoothness_cost"]
