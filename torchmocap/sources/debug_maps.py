"""Saving the image line's maps of a source's frames as PNGs (``--debug-maps``, docs/formats.md §4.6)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from torchmocap.imaging import ImageLine, ImagingConfig
from torchmocap.sources.read_ahead import Delegate

__all__ = ["DebugMaps", "save_maps"]


def save_maps(maps, index: int, folder) -> list[Path]:
    """Write one frame's image-line maps as PNGs (left | right side by side, 0..255 grey).

    Args:
        maps: :class:`torchmocap.imaging.ImageMaps` (``[2, 1, H, W]`` each).
        index: frame number (file names ``NNNNNN_gradient.png``, ``_shirt.png``, ``_skin.png``).
        folder: output folder (created).
    Returns:
        the written paths.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in ("gradient", "shirt", "skin"):
        m = getattr(maps, name).detach().cpu().numpy()[:, 0]  # [2, H, W] in [0, 1]
        img = np.concatenate([m[0], np.ones((m.shape[1], 2)), m[1]], axis=1)
        path = folder / f"{index:06d}_{name}.png"
        if not cv2.imwrite(str(path), np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)):
            raise OSError(f"{path}: cannot write the map image")
        out.append(path)
    return out


class DebugMaps(Delegate):
    """Passes frames through and saves the image line's maps of every ``every``-th frame.

    On its own, the maps (spread gradient of the shirt silhouette, shirt mask, skin mask;
    left | right) are computed with the OpenCV backend of :class:`torchmocap.imaging.ImageLine`
    and the given imaging settings, and written by :func:`save_maps` into ``folder``. Under a
    tracker (``track_sequence`` calls :meth:`follow_tracker`) it computes nothing: the tracker
    hands it the maps it computed itself (:meth:`tracked`), with the colours it learned from the
    images rather than the configured ones.

    Args:
        source: any Sequence-like source.
        folder: output folder, e.g. ``OUT/maps``.
        every: save frames 0, every, 2 * every, ...
        imaging: :class:`torchmocap.imaging.ImagingConfig` (the tracker's colour intervals).
    """

    def __init__(self, source, folder, every: int = 10, imaging=None):
        super().__init__(source)
        if int(every) < 1:
            raise ValueError(f"--debug-maps: every must be >= 1, got {every!r}")
        self.folder = Path(folder)
        self.every = int(every)
        self.line = ImageLine(imaging or ImagingConfig(), backend="opencv")
        self.saved: list[Path] = []
        self.following = False

    def follow_tracker(self) -> None:
        """From now on the maps come from :meth:`tracked`, not from this source's own line."""
        self.following = True

    def tracked(self, index: int, maps) -> None:
        """Save ``maps`` (:class:`ImageMaps` the tracker computed for frame ``index``; None when it
        computed none) if ``index`` is one to save."""
        if maps is not None and index % self.every == 0:
            self.saved += save_maps(maps, index, self.folder)

    def _iter_frames(self, start, stop, step):
        for frame in self.source.frames(start, stop, step):
            if not self.following and not frame.missing and frame.index % self.every == 0:
                self.saved += save_maps(self.line([frame.left, frame.right]), frame.index, self.folder)
            yield frame
