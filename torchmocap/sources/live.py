"""Two live cameras as one stereo source (docs/formats.md §2), with frame-drop accounting and a
clean end on Ctrl-C. See :mod:`torchmocap.sources.base` for the interface every source offers."""

from __future__ import annotations

import signal
import sys
import threading
import time
import warnings
from typing import Callable

import cv2
import numpy as np

from torchmocap.sources.base import Frame, FrameSource, SequenceError, calibration_of

__all__ = ["LIVE_MAX_FRAMES", "LiveStereoSource"]

LIVE_MAX_FRAMES = 36000
"""Frames a live source delivers when no limit is given (20 min at 30 Hz; Ctrl-C ends sooner)."""


def _check_size(img: np.ndarray, rig, where: str, calib_name: str) -> None:
    if img.shape[1] != rig.width or img.shape[0] != rig.height:
        raise SequenceError(f"{where}: image is {img.shape[1]}x{img.shape[0]}, but {calib_name} says "
                            f"{rig.width}x{rig.height}")


class LiveStereoSource(FrameSource):
    """Two live cameras (OpenCV device indices, or anything ``capture_factory`` opens).

    Each frame grabs both cameras first and then decodes both (``grab()``/``retrieve()``), so
    the two exposures are as close in time as the drivers allow. ``Frame.time_s`` is the wall
    time since the first frame; ``Frame.index`` counts delivered frames.

    Frame drops are counted (:attr:`dropped`): a failed grab or decode of either camera (the
    frame is skipped), and gaps between consecutive frames longer than 1.5 camera periods
    (``round(gap * camera_fps) - 1`` frames the camera delivered while we were busy, less the
    failed reads in the gap), plus any reported through :meth:`count_dropped` (e.g. by a
    :class:`ReadAhead` that discards old frames). Drivers that buffer frames hand out stale ones
    instead of leaving gaps, so these counts are a lower bound. At the end of the stream a line
    with the achieved rate and the drops is printed.

    Args:
        left_index, right_index: device indices (or file names / URLs) of the two cameras.
        calib: ``calib.yaml`` path or a StereoRig; the cameras are asked for its image size.
        capture_factory: ``factory(index) -> capture`` with OpenCV's ``VideoCapture`` methods
            (isOpened, set, get, grab, retrieve, release; read suffices without grab).
        fps: the cameras' nominal rate (requested from them); None asks the cameras (30 if
            they do not say).
        max_frames: stop after this many frames (None: :data:`LIVE_MAX_FRAMES`, or Ctrl-C).
        max_failures: consecutive failed reads after which the cameras count as gone: the
            stream ends with a warning (SequenceError when no frame came at all).
        clock: time source in seconds (tests pass a fake).
        log: where the end-of-stream line goes (None: silent).
    """

    def __init__(self, left_index, right_index, calib, capture_factory: Callable | None = None,
                 fps: float | None = None, max_frames: int | None = None, subject=None,
                 max_failures: int = 30, clock: Callable[[], float] = time.perf_counter,
                 log: Callable[[str], None] | None = print):
        factory = cv2.VideoCapture if capture_factory is None else capture_factory
        self.calib_name, self.rig, sub = calibration_of(calib)
        self.subject = subject if subject is not None else sub
        self.indices = (left_index, right_index)
        self.name = f"live-{left_index}-{right_index}"
        self.max_failures = int(max_failures)
        self._max_frames = LIVE_MAX_FRAMES if max_frames is None else int(max_frames)
        self._clock, self._log = clock, log
        self._caps = []
        try:
            for side, idx in zip(("left", "right"), self.indices):
                cap = factory(idx)
                if cap is None or not cap.isOpened():
                    raise SequenceError(f"camera {idx!r} ({side}): cannot open it (is it connected and free?)")
                self._caps.append(cap)
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.rig.width)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.rig.height)
                if fps:
                    cap.set(cv2.CAP_PROP_FPS, float(fps))
        except Exception:
            self.close()
            raise
        cam_fps = float(fps) if fps else float(self._caps[0].get(cv2.CAP_PROP_FPS) or 0.0)
        self.camera_fps = cam_fps if cam_fps > 0 else 30.0
        self.fps = self.camera_fps
        self.delivered = 0
        self._dropped = 0
        self._t_first: float | None = None
        self._t_last: float | None = None
        self._stop = threading.Event()

    @property
    def num_frames(self) -> int:
        return self._max_frames

    @property
    def dropped(self) -> int:
        """Frames lost so far (failed reads, timing gaps, and reported discards)."""
        return self._dropped

    def count_dropped(self, n: int = 1) -> None:
        """Add ``n`` frames discarded downstream (e.g. by a read-ahead queue) to :attr:`dropped`."""
        self._dropped += int(n)

    @property
    def achieved_fps(self) -> float:
        """Delivered frames per second of wall time between the first and the last frame."""
        if self._t_first is None or self.delivered < 2 or self._t_last <= self._t_first:
            return float("nan")
        return (self.delivered - 1) / (self._t_last - self._t_first)

    def report(self) -> str:
        """The end-of-stream line: frames, achieved rate, drops."""
        span = 0.0 if self._t_first is None else self._t_last - self._t_first
        return (f"live cameras {self.indices[0]}, {self.indices[1]}: {self.delivered} frames in {span:.1f} s, "
                f"{self.achieved_fps:.1f} Hz achieved (camera {self.camera_fps:g} Hz), "
                f"{self.dropped} frames dropped")

    def stop(self) -> None:
        """Ask the stream to end after the current frame (thread-safe; used by Ctrl-C)."""
        self._stop.set()

    def install_interrupt_handler(self):
        """In the main thread: the first Ctrl-C ends the stream cleanly (outputs are written),
        a second one interrupts as usual. Returns a function that restores the old handler."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        old = signal.getsignal(signal.SIGINT)

        def handler(signum, frame):
            if self._stop.is_set():
                raise KeyboardInterrupt
            print("\nCtrl-C: finishing after this frame (press again to abort)", file=sys.stderr, flush=True)
            self.stop()

        signal.signal(signal.SIGINT, handler)
        return lambda: signal.signal(signal.SIGINT, old)

    def _read_pair(self):
        """(left, right) uint8 RGB, or None when either camera failed this time."""
        images = []
        grabs = [cap.grab() if hasattr(cap, "grab") else None for cap in self._caps]
        for cap, grabbed in zip(self._caps, grabs):
            if grabbed is None:
                ok, img = cap.read()
            elif grabbed:
                ok, img = cap.retrieve()
            else:
                ok, img = False, None
            if not ok or img is None:
                return None
            images.append(img)
        out = []
        for idx, img in zip(self.indices, images):
            if img.ndim == 2:
                img = np.repeat(img[..., None], 3, axis=2)
            _check_size(img, self.rig, f"camera {idx!r}", self.calib_name)
            out.append(np.ascontiguousarray(img[..., ::-1]))
        return out[0], out[1]

    def _iter_frames(self, start, stop, step):
        failures = 0
        produced = 0
        try:
            while produced < stop and not self._stop.is_set():
                pair = self._read_pair()
                now = self._clock()
                if pair is None:
                    failures += 1
                    self._dropped += 1
                    if failures >= self.max_failures:
                        if not self.delivered:
                            raise SequenceError(f"cameras {self.indices[0]!r}, {self.indices[1]!r}: {failures} "
                                                f"reads in a row failed, no frame delivered")
                        self._dropped -= failures  # the end of the stream, not lost frames
                        warnings.warn(f"cameras {self.indices[0]!r}, {self.indices[1]!r}: stopped delivering frames "
                                      f"after {self.delivered} ({failures} failed reads in a row): ending the stream",
                                      stacklevel=2)
                        return
                    continue
                if self._t_last is not None:  # camera periods since the last frame, minus the failed reads
                    missed = int(round((now - self._t_last) * self.camera_fps)) - 1 - failures
                    if (now - self._t_last) * self.camera_fps > 1.5 and missed > 0:
                        self._dropped += missed
                failures = 0
                if self._t_first is None:
                    self._t_first = now
                self._t_last = now
                i = self.delivered
                self.delivered += 1
                produced += 1
                if i >= start and (i - start) % step == 0:
                    yield Frame(i, now - self._t_first, pair[0], pair[1], False)
        finally:
            if self._log is not None and self.delivered:
                self._log(self.report())

    def close(self) -> None:
        for cap in self._caps:
            cap.release()
        self._caps = []

    def __repr__(self) -> str:
        return f"LiveStereoSource({self.indices[0]!r}, {self.indices[1]!r}, {self.rig.width}x{self.rig.height})"
