"""Pictures: overlays of the model on the images, plots of trajectories and errors."""

from .overlay import OverlayWriter, draw_overlay

__all__ = ["OverlayWriter", "draw_overlay"]
