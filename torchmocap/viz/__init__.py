"""Pictures: overlays of the model on the images, plots of trajectories and errors."""

from torchmocap.viz.overlay import OverlayWriter, draw_overlay

__all__ = ["OverlayWriter", "draw_overlay"]
