"""A slowly learned map of skin-coloured *background* (wood, beige walls, posters).

The face and hands move; skin-coloured clutter does not (or only slowly, with a slowly moving
rig). A per-pixel running mean of the skin mask, not updated where the model says the face and
hands are, marks pixels that have been skin most of the time as background; removing them
from the skin mask separates the face and hands from clutter they touch. A hand held in front
of such clutter loses the pixels it shares with it (its blob shrinks or goes missing), which is
the paper's c = 0 case rather than a mislabelled blob.
"""

from __future__ import annotations

import torch

__all__ = ["SkinBackground"]


class SkinBackground:
    """Running skin-background model for C cameras.

    Args:
        rate: weight of a new frame in the running mean (1 / frames of memory).
        threshold: mean skin frequency above which a pixel is background.
    """

    def __init__(self, rate: float = 1.0 / 30.0, threshold: float = 0.85):
        self.rate, self.threshold = rate, threshold
        self.mean: torch.Tensor | None = None

    def reset(self) -> None:
        self.mean = None

    def update(self, skin: torch.Tensor, keep_out: torch.Tensor | None = None) -> torch.Tensor:
        """Learn from ``skin [C, 1, H, W]`` and return it with the background removed.

        The running mean starts at zero, so a pixel must be skin for about
        ``log(1 - threshold) / log(1 - rate)`` frames (57 with the defaults) before it counts as
        background. Nothing is learned from a frame without ``keep_out``: before the first
        prediction the face and hands could be anywhere, and a face that keeps still (as it
        does at start-up) must not become background.

        Args:
            skin: the frame's skin masks, {0, 1}.
            keep_out: ``[C, 1, H, W]`` bool, pixels not to learn from (the predicted face and
                hands), or None (learn nothing).
        Returns:
            ``[C, 1, H, W]`` skin masks without the learned background.
        """
        if self.mean is None or self.mean.shape != skin.shape:
            self.mean = torch.zeros_like(skin)
        background = self.mean > self.threshold
        if keep_out is not None:
            self.mean = torch.where(keep_out, self.mean, torch.lerp(self.mean, skin, self.rate))
        return skin * (~background).to(skin.dtype)
