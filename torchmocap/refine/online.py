"""Per-frame refinement inside tracking: ``track_sequence(..., refiner=FrameRefiner(settings))``.

After each ``Tracker.step`` with an estimate, ``FrameRefiner`` refines it on the frame
(``refine_poses``: the estimate and the filter's best ``candidates - 1`` particles as the batch)
and returns the frame's result with the refined ``q`` and key points. The filter does not see
the refined pose (its particles are unchanged: the refinement is an output stage), and the
frame keeps the filter's confidence, scores and state. The tracker does not hand out its maps,
so the refiner runs the tracker's image line on the pair again (deterministic: the same maps);
``timings_ms`` gains ``refine`` (the optimisation) and ``refine_imaging`` (that second image line).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from torchmocap.refine.cost import FrameCost, FrameEvidence, RefineSettings
from torchmocap.refine.frame import candidate_poses, refine_poses
from torchmocap.tracking import FrameResult, Tracker

__all__ = ["FrameRefiner"]


class FrameRefiner:
    """Refines each frame's estimate of a ``Tracker`` (module docstring).

    Args:
        settings: ``RefineSettings`` (``steps``, ``candidates``, the prior and limits); None: the
            tracker's configuration's ``refine`` section (``track --refine frame --config``).
    """

    def __init__(self, settings: RefineSettings | None = None):
        self.settings = settings
        self._cost: FrameCost | None = None
        self._tracker: Tracker | None = None

    def cost_for(self, tracker: Tracker) -> FrameCost:
        """The refinement cost on ``tracker``'s likelihood and model (built once per tracker)."""
        if self._tracker is not tracker:
            settings = tracker.config.refine if self.settings is None else self.settings
            self._cost, self._tracker = FrameCost(tracker.likelihood, tracker.model, settings), tracker
        return self._cost

    def __call__(self, tracker: Tracker, left: np.ndarray | None, right: np.ndarray | None,
                 result: FrameResult) -> FrameResult:
        """``result`` of ``tracker.step(left, right)`` with its estimate refined (unchanged when
        it has none)."""
        if left is None or right is None or not result.has_estimate:
            return result
        t0 = time.perf_counter()
        maps = tracker.image_maps(np.stack((left, right)))
        t1 = time.perf_counter()
        device = tracker.device
        evidence = FrameEvidence.single(maps, result.blobs, device)
        estimate = result.q.to(device)
        st, cost = tracker.state, self.cost_for(tracker)
        q0 = candidate_poses(estimate, st.q, st.log_w, cost.settings.candidates)[None]  # [1, B, D]
        q, _ = refine_poses(cost, q0, evidence, estimate[None])
        with torch.no_grad():
            keypoints = tracker.model.keypoints(q)[0].cpu()
        q = q[0].detach().cpu()  # the one host read, after the loop
        t2 = time.perf_counter()
        timings = {**result.timings_ms, "refine": (t2 - t1) * 1e3, "refine_imaging": (t1 - t0) * 1e3}
        return dataclasses.replace(result, q=q, keypoints_mm=keypoints, timings_ms=timings)
