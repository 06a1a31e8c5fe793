"""What every frame source shares: the :class:`Frame`, the :class:`SequenceError`, the
:class:`FrameSource` base of the sources that are not sequence folders, and reading a
calibration with the subject beside it.

Every source yields :class:`Frame` objects (uint8 RGB ``[H, W, 3]`` images, ``missing`` for
frames that could not be read) and offers the part of the
:class:`~torchmocap.sources.sequence.Sequence` interface that the tracker CLI uses: ``rig``,
``subject``, ``fps``, ``num_frames``, ``frames(start, stop, step)``, ``truth_joints_mm`` /
``truth_poses`` (None: no ground truth), ``close()`` and ``with`` blocks. A source is also
path-like (``os.fspath`` gives its name: the video file, ``live-0-1``), so code that names a
sequence by its path can name a source too.

Errors are :class:`SequenceError` (a ``ValueError``) naming the file or camera and what is wrong.
Here too: the checks every source runs when it opens, :func:`require_colour` (the tracker needs
colour images) and :func:`decoded_frame_count` (a video's true length, not its header's).
"""

from __future__ import annotations

import os
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from torchmocap.body import SubjectError, SubjectMeasurements, load_subject
from torchmocap.geometry import CalibrationError, StereoRig, load_calib

__all__ = ["SequenceError", "Frame", "FrameSource", "decoded_frame_count", "deferred_frame_warnings", "has_colour",
           "load_rig_and_subject", "require_colour", "warn_frame"]


class SequenceError(ValueError):
    """A sequence folder cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class Frame:
    """One stereo frame.

    Attributes:
        index: frame number (0-based position in the sequence).
        time_s: ``index / fps``.
        left, right: ``[H, W, 3]`` uint8 RGB images, or None when ``missing``.
        missing: True when the frame could not be read (a warning names the file).
    """

    index: int
    time_s: float
    left: np.ndarray | None
    right: np.ndarray | None
    missing: bool = False


_DEFERRED = threading.local()


def warn_frame(message: str) -> None:
    """The warning of one frame (an unreadable file, a gap): a ``UserWarning`` now, or, on a
    thread inside :func:`deferred_frame_warnings` (the read-ahead thread), kept for the
    consumer, which raises it when it takes that frame (so it comes at the frame it belongs
    to, not frames early)."""
    pending = getattr(_DEFERRED, "messages", None)
    if pending is None:
        warnings.warn(message, UserWarning, stacklevel=3)
    else:
        pending.append(message)


class deferred_frame_warnings:
    """``with deferred_frame_warnings() as messages:``: on this thread, :func:`warn_frame` appends
    to ``messages`` (a list the caller empties as it hands frames on) instead of warning."""

    def __enter__(self) -> list[str]:
        _DEFERRED.messages = []
        return _DEFERRED.messages

    def __exit__(self, *exc) -> None:
        _DEFERRED.messages = None


COLOUR_CHROMA = 16
"""A pixel has colour when max(R, G, B) - min(R, G, B) is at least this (of 255) ..."""
COLOUR_SATURATION = 0.1
"""... and its HSI saturation 1 - min / mean at least this (the default skin interval starts at
0.15, the shirt's at 0.35: pixels below both can be neither)."""
COLOUR_FRACTION = 0.005
"""An image has colour when at least this fraction of its pixels has (grey files, R == G == B,
and desaturated images have none; the development scenes have over 20%)."""


def has_colour(rgb: np.ndarray) -> bool:
    """Whether ``rgb`` (``[H, W, 3]`` uint8) has colour (:data:`COLOUR_FRACTION` of its pixels
    coloured by :data:`COLOUR_CHROMA` and :data:`COLOUR_SATURATION`)."""
    hi = rgb.max(axis=2).astype(np.float32)
    lo = rgb.min(axis=2).astype(np.float32)
    mean = rgb.mean(axis=2, dtype=np.float32)
    coloured = (hi - lo >= COLOUR_CHROMA) & (lo < (1.0 - COLOUR_SATURATION) * mean)
    return bool(coloured.mean() >= COLOUR_FRACTION)


def require_colour(read: Callable[[int], np.ndarray | None], n: int, where: str) -> None:
    """Raise when none of the sampled images of one camera has colour.

    Args:
        read: image ``i`` of the camera (``[H, W, 3]`` uint8 RGB), None when unreadable.
        n: the camera's number of images; the first, middle and last are sampled (one dark or
            grey frame, a lens cap at the start, is no reason to stop).
        where: the folder or video, for the message.

    Raises:
        SequenceError: every readable sample is without colour (none readable: no decision).
    """
    seen = 0
    for i in sorted({0, n // 2, n - 1}):
        img = read(i)
        if img is None:
            continue
        if has_colour(img):
            return
        seen += 1
    if seen:
        raise SequenceError(f"{where}: the images have no colour (grey, or R = G = B; checked the first, middle and "
                            f"last frame): the tracker needs colour images: the shirt and skin are found by colour")


def decoded_frame_count(cap, path: Path) -> int:
    """The number of frames ``cap`` (an opened ``cv2.VideoCapture`` of ``path``) decodes.

    The header's count is trusted when its last frame decodes (one seek); otherwise the frames
    are counted by decoding them all, and a warning names the video and both counts (a
    truncated file, a header that claims frames the stream lacks). Leaves ``cap`` at frame 0.
    """
    claimed = int(round(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
    if claimed > 0:
        cap.set(cv2.CAP_PROP_POS_FRAMES, claimed - 1)
        if cap.grab():
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            return claimed
    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
    decoded = 0
    while cap.grab():
        decoded += 1
    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
    if decoded != claimed:
        warnings.warn(f"{path}: the video's header claims {max(claimed, 0)} frames but {decoded} decode: using "
                      f"the {decoded}", UserWarning, stacklevel=2)
    return decoded


def load_rig(calib_path: Path) -> StereoRig:
    """``calib.yaml`` -> StereoRig (float64); a bad file raises :class:`SequenceError`."""
    try:
        return load_calib(calib_path)
    except CalibrationError as exc:
        raise SequenceError(str(exc)) from None


def load_subject_or_default(subject_path: Path) -> SubjectMeasurements:
    """``subject.yaml`` when the file exists, else the default measurements; a bad file raises
    :class:`SequenceError`."""
    if subject_path.is_file():
        try:
            return load_subject(subject_path)
        except SubjectError as exc:
            raise SequenceError(str(exc)) from None
    return SubjectMeasurements()


def load_rig_and_subject(calib_path) -> tuple[StereoRig, SubjectMeasurements]:
    """``calib.yaml`` -> (StereoRig, SubjectMeasurements).

    The subject comes from ``subject.yaml`` beside the calibration file when there is one, else
    the defaults. Raises :class:`SequenceError` naming the file that is wrong.
    """
    calib_path = Path(calib_path)
    rig = load_rig(calib_path)
    return rig, load_subject_or_default(calib_path.parent / "subject.yaml")


def calibration_of(calib) -> tuple[str, StereoRig, SubjectMeasurements]:
    """``(name for messages, rig, subject)`` of a ``calib.yaml`` path (the subject beside it, see
    :func:`load_rig_and_subject`) or of a :class:`StereoRig` ("the calibration", default subject)."""
    if isinstance(calib, (str, os.PathLike)):
        return (str(calib), *load_rig_and_subject(calib))
    return "the calibration", calib, SubjectMeasurements()


class FrameSource:
    """Base of the sources beyond sequence folders: the Sequence-like interface (see the module
    docstring).

    Subclasses set ``rig``, ``subject``, ``fps``, ``name`` and implement :meth:`_iter_frames`.
    """

    rig = None
    subject = None
    fps: float = 30.0
    name: str = "source"
    truth_joints_mm = None
    truth_poses = None
    truth_rig_poses = None
    meta: dict = {}

    @property
    def num_frames(self) -> int:
        raise NotImplementedError

    def __len__(self) -> int:
        return self.num_frames

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.rig.width, self.rig.height

    def _iter_frames(self, start: int, stop: int, step: int) -> Iterator[Frame]:
        raise NotImplementedError

    def frames(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[Frame]:
        """Yield :class:`Frame` objects in order (``start``, ``stop``, ``step`` as in ``range``)."""
        stop = self.num_frames if stop is None else min(stop, self.num_frames)
        return self._iter_frames(start, stop, step)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __fspath__(self) -> str:
        return self.name

    def __str__(self) -> str:
        return self.name
