"""The colour-learning check picture (``python -m torchmocap.colors --masks``): the left image, the
shirt mask and the skin mask side by side, with a caption."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["masks_picture"]


def masks_picture(rgb: np.ndarray, shirt: np.ndarray, skin: np.ndarray, caption: str = "",
                  boxes=(), scale: int | None = None) -> np.ndarray:
    """``[h, 3 w, 3]`` uint8 RGB: the image (with ``boxes`` drawn), the shirt mask in blue and
    the skin mask in orange, side by side, upscaled so that each panel is >= 320 px wide, with a
    caption strip below.

    Args:
        rgb: ``[H, W, 3]`` uint8 RGB image.
        shirt, skin: ``[H, W]`` bool masks.
        caption: text below the panels (``\n`` separates lines).
        boxes: ``((x0, y0, x1, y1), (r, g, b))`` pairs, pixels of ``rgb``, end exclusive.
        scale: integer upscaling (None: the smallest that makes a panel >= 320 px wide).
    """
    H, W = shirt.shape
    scale = scale or max(1, int(np.ceil(320 / W)))
    panels = [rgb.copy(), np.zeros_like(rgb), np.zeros_like(rgb)]
    panels[1][shirt] = (60, 110, 255)
    panels[2][skin] = (255, 170, 90)
    panels = [cv2.resize(p, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST) for p in panels]
    for (x0, y0, x1, y1), colour in boxes:
        cv2.rectangle(panels[0], (x0 * scale, y0 * scale), (x1 * scale - 1, y1 * scale - 1), colour, 1)
    for p, label in zip(panels, ("left image", "shirt mask", "skin mask")):
        cv2.putText(p, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(p, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    sep = np.full((H * scale, 3, 3), 255, np.uint8)
    out = np.concatenate([panels[0], sep, panels[1], sep, panels[2]], axis=1)
    if caption:
        lines = caption.split("\n")
        strip = np.full((18 * len(lines) + 6, out.shape[1], 3), 255, np.uint8)
        for k, line in enumerate(lines):
            cv2.putText(strip, line, (4, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        out = np.concatenate([out, strip], axis=0)
    return out
