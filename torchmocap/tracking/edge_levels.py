"""Edge points spaced in the image at the person's distance (``body.adaptive_edge_spacing``).

The sampler (``body.SilhouetteEdges``) puts ``ceil(L f / z_min / Δ) + 1`` points on a line of
L mm, so that they lie Δ = ``body.edge_spacing_px`` apart when the line is at z_min =
``body.min_distance_mm``; at a depth z they lie Δ z_min / z apart: 0.4 px at 4 m for Δ = 1 px
at 1.5 m, where the spread gradient map (a Gaussian of a pixel or two) is read 2.7 times as
often as the paper's Δ asks (it counts M = L / Δ points on the projected edges of the current
image). Eq. 2 and Eq. 6 are means over the points, so fewer points change the likelihood only
by how well the mean samples the edge, while the points are most of the fast path's time.

``EdgeLevels`` keeps the fast path's edge points (``body.EdgeGrid``) for the distances
z_k = z_min r^k, k = 0 .. ``MAX_LEVEL`` (r = ``LEVEL_RATIO``), each built the first time a frame
needs it, and gives a frame the level of the largest z_k not beyond a given depth (the tracker
passes the last estimate's nearest key point: the points lie at most Δ apart there and on
everything behind it; nothing but a part in front of every key point is sampled more
sparsely). Without a depth (start-up search, no estimate yet) a frame gets level 0, the
densest.
"""

from __future__ import annotations

import math

import torch

from torchmocap.body import EdgeGrid
from torchmocap.tracking.compute import compiled_or_eager

__all__ = ["EdgeLevels", "LEVEL_RATIO", "MAX_LEVEL", "edge_level"]

LEVEL_RATIO = 1.25
"""Distance ratio of neighbouring levels: points at most Δ apart at the depth given, at least
Δ / 1.25 beyond the level's own distance."""
MAX_LEVEL = 8
"""The farthest level: z_min 1.25^8 (8.9 m for z_min = 1.5 m); farther, its points lie closer
than Δ."""


def edge_level(depth_mm: float | None, min_distance_mm: float, ratio: float = LEVEL_RATIO,
               max_level: int = MAX_LEVEL) -> int:
    """The level k of the largest ``min_distance_mm * ratio**k <= depth_mm`` (0 for no depth,
    a non-finite one or one nearer than ``min_distance_mm``; at most ``max_level``).

    >>> [edge_level(z, 1500.0) for z in (None, 1000.0, 1874.0, 1875.0, 4000.0, 1e6)]
    [0, 0, 0, 1, 4, 8]
    """
    if depth_mm is None or not math.isfinite(depth_mm) or depth_mm <= min_distance_mm:
        return 0
    # the small tolerance keeps a depth of exactly a level's distance on that level
    k = int(math.floor(math.log(depth_mm / min_distance_mm) / math.log(ratio) + 1e-9))
    return max(0, min(max_level, k))


class EdgeLevels:
    """The fast path's edge points per distance level.

    Args:
        model: the body model (``BodyModel.edge_sampler`` builds each level's sampler).
        rig: the stereo rig.
        spacing_px: Δ, ``body.edge_spacing_px``.
        min_distance_mm: z_min, ``body.min_distance_mm`` (level 0).
        base_sampler: level 0's sampler (the tracker's own, ``Tracker.sampler``).
        device: where the grids' buffers live.
        compile: ``torch.compile`` each level's points (``compute.compile``; one compile a level).
        adaptive: False: every frame gets level 0 (``body.adaptive_edge_spacing`` off).
    """

    def __init__(self, model, rig, spacing_px: float, min_distance_mm: float, base_sampler, device: torch.device,
                 compile: bool = False, adaptive: bool = True):
        self.model, self.rig, self.device = model, rig, device
        self.spacing_px, self.min_distance_mm = float(spacing_px), float(min_distance_mm)
        self.compile, self.adaptive = compile, adaptive
        self.samplers = {0: base_sampler}
        self.grids: dict[int, EdgeGrid] = {}
        self.grid_fns: dict[int, object] = {}

    def level(self, depth_mm: float | None) -> int:
        """The level a frame at ``depth_mm`` (the nearest key point's depth) gets."""
        return edge_level(depth_mm, self.min_distance_mm) if self.adaptive else 0

    def distance_mm(self, level: int) -> float:
        """z_k: the distance at which level ``level``'s points lie Δ apart."""
        return self.min_distance_mm * LEVEL_RATIO ** level

    def sampler(self, level: int):
        """Level ``level``'s ``SilhouetteEdges`` (built on first use)."""
        if level not in self.samplers:
            self.samplers[level] = self.model.edge_sampler(self.rig, self.spacing_px, self.distance_mm(level))
        return self.samplers[level]

    def grid(self, level: int) -> EdgeGrid:
        """Level ``level``'s ``EdgeGrid`` module (built on first use)."""
        if level not in self.grids:
            sampler = self.sampler(level)
            self.grids[level] = EdgeGrid(sampler, self.model.fused_fk.out_index[sampler.link_index]).to(self.device)
        return self.grids[level]

    def grid_fn(self, level: int):
        """``frames [F, 3, 4, N] -> GridPoints`` of level ``level`` (compiled when asked)."""
        if level not in self.grid_fns:
            grid = self.grid(level)
            self.grid_fns[level] = compiled_or_eager(grid) if self.compile else grid
        return self.grid_fns[level]
