"""One left image of a recording: a frame of a sequence folder or a video (the left half of a
side-by-side video), or an image file; what ``python -m torchmocap.colors`` learns from."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from torchmocap.imaging.colors import ColorError
from torchmocap.sources.sequence import open_sequence

__all__ = ["read_left_image"]


def read_left_image(path, frame: int, side_by_side: bool = False) -> np.ndarray:
    """The left image ``[H, W, 3]`` uint8 RGB of frame ``frame`` of a sequence folder, a video
    (its left half with ``side_by_side``), or an image file (``frame`` ignored).

    Raises:
        ColorError: no such file, an unreadable image or frame, ``frame`` out of range (the
            colour learning's error, so that its CLI reports all of them alike).
        SequenceError: a sequence folder that cannot be opened.
    """
    path = Path(path)
    if path.is_dir():
        with open_sequence(path) as seq:
            if not 0 <= frame < seq.num_frames:
                raise ColorError(f"{path}: --frame {frame} is out of range (the sequence has {seq.num_frames} frames)")
            f = seq[frame]
            if f.missing:
                raise ColorError(f"{path}: frame {frame} could not be read")
            return f.left
    if not path.is_file():
        raise ColorError(f"{path}: no such sequence folder, image or video")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp",
                                                                              ".tif", ".tiff") else None
    if img is None:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise ColorError(f"{path}: neither an image nor a video OpenCV can read")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if count > 0 and not 0 <= frame < count:
            cap.release()
            raise ColorError(f"{path}: --frame {frame} is out of range (the video has {count} frames)")
        cap.set(cv2.CAP_PROP_POS_FRAMES, frame)
        ok, img = cap.read()
        cap.release()
        if not ok or img is None:
            raise ColorError(f"{path}: frame {frame} could not be read")
    if side_by_side:
        img = img[:, : img.shape[1] // 2]
    return np.ascontiguousarray(img[..., ::-1])
