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
        warmup_frames: frames before the model starts removing anything.
    """

    def __init__(self, rate: float = 1.0 / 30.0, threshold: float = 0.85, warmup_frames: int = 10):
        self.rate, self.threshold, self.warmup = rate, threshold, warmup_frames
        self.mean: torch.Tensor | None = None
        self.frames = 0

    def reset(self) -> None:
        self.mean, self.frames = None, 0

    def update(self, skin: torch.Tensor, keep_out: torch.Tensor | None = None) -> torch.Tensor:
        """Learn from ``skin [C, 1, H, W]`` and return it with the background removed.

        Args:
            skin: the frame's skin masks, {0, 1}.
            keep_out: ``[C, 1, H, W]`` bool, pixels not to learn from (the predicted face and
                hands), or None.
        Returns:
            ``[C, 1, H, W]`` skin masks without the learned background.
        """
        if self.mean is None or self.mean.shape != skin.shape:
            self.mean = skin.clone()
            self.frames = 1
            return skin
        background = self.mean > self.threshold
        new = torch.lerp(self.mean, skin, self.rate)
        self.mean = new if keep_out is None else torch.where(keep_out, self.mean, new)
        self.frames += 1
        if self.frames <= self.warmup:
            return skin
        return skin * (~background).to(skin.dtype)
