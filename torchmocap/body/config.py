"""Configuration of the body model and of how its silhouette edges are sampled."""

from __future__ import annotations

from dataclasses import dataclass

from torchmocap.schema import boolean, choice, positive

__all__ = ["BodyConfig"]


@dataclass(frozen=True)
class BodyConfig:
    """The body model and how its silhouette edges are sampled."""

    kind: str = "upper17"
    """``upper17`` (the paper's 17-DOF upper body) or ``full25``."""
    edge_spacing_px: float = 1.0
    """Spacing of edge points along projected contour lines at ``min_distance_mm`` (paper: Δ = 1 px)."""
    min_distance_mm: float = 1500.0
    """Closest expected subject distance; fixes the number of edge points per part."""
    adaptive_edge_spacing: bool = True
    """The fast path's edge points ``edge_spacing_px`` apart at the last estimate's nearest key
    point (levels at ``min_distance_mm`` x 1.25^k, the nearest not beyond it) rather than at
    ``min_distance_mm``: the paper's M = L / Δ on the current projected edges, fewer points for
    a person farther away (``tracking.edge_levels``)."""
    fk: str = "fused"
    """``fused`` (fast FK built from the pytorch-kinematics chain) or ``pk`` (its own FK)."""

    def __post_init__(self):
        choice("body.kind", self.kind, ("upper17", "full25"))
        choice("body.fk", self.fk, ("fused", "pk"))
        positive("body.edge_spacing_px", self.edge_spacing_px)
        positive("body.min_distance_mm", self.min_distance_mm)
        boolean("body.adaptive_edge_spacing", self.adaptive_edge_spacing)
