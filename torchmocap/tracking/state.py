"""One sequence's track: its particles and the bookkeeping around them (start-up, loss, history).

``TrackState`` is what the single and the batched tracker keep per sequence; its methods are
the loss monitor (``conclude``) and the phase rules (``searching``, ``settled``), so that both
trackers follow one set of rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchmocap.blobs import BlobObservation
from torchmocap.tracking.config import TrackConfig

__all__ = ["STATES", "TrackState"]

STATES = ("searching", "tracking", "lost", "missing")
"""A frame's state: ``searching`` (no person found yet, no estimate; or the start-up search
after a (re-)initialisation, its estimate not yet confident), ``tracking`` (confidence at least
``tracker.tracking_confidence``), ``lost`` (after the start-up, below it; ``tracker.lost_frames``
such frames below ``tracker.lost_confidence`` in a row restart the search), ``missing`` (the
frame's images could not be read; no estimate)."""


@dataclass
class TrackState:
    """The state of one sequence's track between frames.

    Attributes:
        q: ``[N, D]`` the particles (None: (re-)initialise on the next frame).
        log_w: ``[N]`` their log-weights (None: uniform, just (re-)initialised).
        frames_since_init: frames stepped since the last (re-)initialisation.
        low_confidence_run: consecutive frames whose confidence was below ``tracker.lost_confidence``.
        reinitialisations: how often the track was lost and started again.
        last_estimate: ``[D]`` the last frame's estimate (CPU), None before the first.
        last_blobs: the last frame's blobs.
        last_nearest_mm: the depth (mm, left camera) of the last estimate's nearest key point, None
            before the first and after a (re-)start (the likelihood's edge level, ``tracking.edge_levels``).
    """

    q: torch.Tensor | None = None
    log_w: torch.Tensor | None = None
    frames_since_init: int = 0
    low_confidence_run: int = 0
    reinitialisations: int = 0
    last_estimate: torch.Tensor | None = None
    last_blobs: BlobObservation | None = None
    last_nearest_mm: float | None = None

    @property
    def starting(self) -> bool:
        """Whether this frame (re-)initialises the track."""
        return self.q is None

    def settled(self, config: TrackConfig) -> bool:
        """Whether the cloud has had ``blob_search.settle_frames`` frames to settle."""
        return self.q is not None and self.frames_since_init >= config.blob_search.settle_frames

    def start(self, q: torch.Tensor) -> None:
        """A fresh cloud ``q [N, D]`` with uniform weights."""
        self.q, self.log_w = q, None
        self.frames_since_init = 0
        self.last_nearest_mm = None  # a lost track's depth says nothing about the new start

    def searching(self, config: TrackConfig) -> bool:
        """Whether this frame belongs to the start-up search (``tracker.init_frames``)."""
        return self.frames_since_init < config.tracker.init_frames

    def edge_depth_mm(self, searching: bool) -> float | None:
        """The depth that picks this frame's edge level: the last estimate's nearest key point
        since the last (re-)start; None (the densest level) in the start-up search."""
        return None if searching else self.last_nearest_mm

    def conclude(self, config: TrackConfig, searching: bool, confidence: float, estimate: torch.Tensor,
                 blobs: BlobObservation, keypoints_mm: torch.Tensor | None = None) -> str:
        """The loss monitor, after a frame's filter step: counts the frame, re-initialises on the
        next frame after ``tracker.lost_frames`` frames in a row below ``tracker.lost_confidence``,
        and keeps the estimate, blobs and the nearest depth of ``keypoints_mm [K, 3]``. Returns
        the frame's state (``STATES``): ``tracking``
        when the confidence reaches ``tracker.tracking_confidence``, else ``searching`` in the
        start-up phase and ``lost`` after it."""
        t = config.tracker
        self.frames_since_init += 1
        if not searching and confidence < t.lost_confidence:
            self.low_confidence_run += 1
            if self.low_confidence_run >= t.lost_frames:
                self.q, self.log_w = None, None  # re-initialise on the next frame
                self.low_confidence_run = 0
                self.reinitialisations += 1
        else:
            self.low_confidence_run = 0
        self.last_estimate = estimate
        self.last_blobs = blobs
        nearest = None if keypoints_mm is None else float(keypoints_mm[:, 2].min())
        self.last_nearest_mm = nearest if nearest is not None and math.isfinite(nearest) and nearest > 0 else None
        if confidence >= t.tracking_confidence:
            return "tracking"
        return "searching" if searching else "lost"
