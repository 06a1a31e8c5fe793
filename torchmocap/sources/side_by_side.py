"""A side-by-side stereo video: one video whose frames hold the left view in the left half and the
right view in the right half (docs/formats.md §2). See :mod:`torchmocap.sources.base` for the
interface every source offers."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from torchmocap.sources.base import (Frame, FrameSource, SequenceError, calibration_of, decoded_frame_count,
                                     require_colour, warn_frame)

__all__ = ["SideBySideSource"]


class SideBySideSource(FrameSource):
    """One video whose frames hold both views: left image in the left half, right in the right.

    Args:
        video: path of the video file (any format OpenCV reads), ``2W x H`` pixels.
        calib: ``calib.yaml`` path or a :class:`~torchmocap.geometry.camera.StereoRig` (``W x H`` per view).
        fps: frame rate; None takes the video's (30 when it declares none).
        subject: body measurements; None reads ``subject.yaml`` beside ``calib`` (or defaults).

    Raises:
        SequenceError: the video cannot be opened, its width is not twice the calibrated width,
            its height is not the calibrated height, no frame decodes, or a view has no colour.

    ``num_frames`` is the number of frames that decode (a warning names the video when its
    header claims more).
    """

    def __init__(self, video, calib, fps: float | None = None, subject=None):
        self.path = Path(video)
        self.name = str(self.path)
        self.calib_name, self.rig, sub = calibration_of(calib)
        self.subject = subject if subject is not None else sub
        if not self.path.is_file():
            raise SequenceError(f"{self.path}: no such video file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise SequenceError(f"{self.path}: cannot open the video (not a video OpenCV can read)")
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        W, H = self.rig.width, self.rig.height
        if (w, h) != (2 * W, H):
            self._cap.release()
            raise SequenceError(f"{self.path}: video is {w}x{h}, but a side-by-side video for {self.calib_name} "
                                f"({W}x{H} per camera) must be {2 * W}x{H}")
        self._count = decoded_frame_count(self._cap, self.path)
        if self._count <= 0:
            self._cap.release()
            raise SequenceError(f"{self.path}: no frame of the video decodes")
        video_fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps else (float(video_fps) if video_fps and video_fps > 0 else 30.0)
        self._next = -1
        try:
            for half, side in ((0, "left"), (1, "right")):
                require_colour(lambda i: self._view(i, half), self._count, f"{self.path} ({side} half)")
        except SequenceError:
            self._cap.release()
            raise

    def _view(self, i: int, half: int):
        """One half of frame ``i`` (RGB), None when unreadable."""
        frame = self.read(i, warn=False)
        return None if frame.missing else (frame.left, frame.right)[half]

    @property
    def num_frames(self) -> int:
        return self._count

    def read(self, i: int, warn: bool = True) -> Frame:
        """Frame ``i`` (seeks when not the next one); a failed read gives a missing frame (and,
        with ``warn``, a warning naming the video and the frame)."""
        if i != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, img = self._cap.read()
        self._next = i + 1
        if not ok or img is None:
            if warn:
                warn_frame(f"{self.path}: frame {i} unreadable: frame {i} is marked missing")
            return Frame(i, i / self.fps, None, None, True)
        rgb = img[..., ::-1]
        W = self.rig.width
        return Frame(i, i / self.fps, np.ascontiguousarray(rgb[:, :W]), np.ascontiguousarray(rgb[:, W:]), False)

    def __getitem__(self, i: int) -> Frame:
        if i < 0:
            i += self._count
        if not 0 <= i < self._count:
            raise IndexError(f"frame {i} out of range (video has {self._count} frames)")
        return self.read(i)

    def _iter_frames(self, start, stop, step):
        for i in range(start, stop, step):
            yield self.read(i)

    def close(self) -> None:
        self._cap.release()

    def __repr__(self) -> str:
        return f"SideBySideSource({self.name!r}, frames={self._count}, fps={self.fps:g})"
