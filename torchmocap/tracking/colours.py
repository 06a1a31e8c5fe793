"""The shirt and skin colours of a sequence, learned from its first frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from torchmocap.imaging import ImageLine, ImagingConfig
from torchmocap.imaging.colors import ColorError, learn_colors, learn_skin_for_shirt
from torchmocap.imaging.hsi import hue_in_interval

__all__ = ["learn_image_line"]


def learn_image_line(left: np.ndarray, imaging: ImagingConfig) -> tuple[ImageLine | None, str]:
    """An image line with colour intervals learned from ``left [H, W, 3]`` (uint8 RGB;
    ``imaging.colors.learn_colors``, automatic mode), and a note saying what was learned.

    A learned shirt hue range that misses the configured one (a large wood panel taken for the
    shirt) is not trusted: then only the skin is learned, with the shirt found by its configured
    colour. Returns ``(None, note)`` when nothing could be learned (the configured intervals
    stay).
    """
    try:
        learned = learn_colors(left, imaging=imaging)
        h_lo, h_hi = learned.shirt_hsi[:2]
        mid = torch.tensor([h_lo, h_hi, 0.5 * (h_lo + h_hi) if h_lo <= h_hi else (0.5 * (h_lo + h_hi + 360)) % 360])
        if bool(hue_in_interval(mid, *imaging.shirt_hsi[:2]).any()):
            shirt, skin = tuple(learned.shirt_hsi), tuple(learned.skin_hsi)
        else:
            shirt, skin = imaging.shirt_hsi, tuple(learn_skin_for_shirt(left, imaging.shirt_hsi, imaging))
    except ColorError as exc:
        return None, f"kept the configured colour intervals: {exc}"
    line = ImageLine(dataclasses.replace(imaging, shirt_hsi=shirt, skin_hsi=skin))
    r = lambda iv: tuple(round(float(v), 3) for v in iv)  # noqa: E731
    return line, f"learned from the first frame: shirt_hsi {r(shirt)}, skin_hsi {r(skin)}"
