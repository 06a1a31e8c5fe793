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
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from torchmocap.body import SubjectError, SubjectMeasurements, load_subject
from torchmocap.geometry import CalibrationError, StereoRig, load_calib

__all__ = ["SequenceError", "Frame", "FrameSource", "load_rig_and_subject"]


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
