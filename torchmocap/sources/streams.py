"""Frame sources beyond sequence folders: a side-by-side stereo video, two live cameras, a
read-ahead thread, and a wrapper that saves the image line's maps.

Every source yields the same :class:`torchmocap.sources.sequence.Frame` objects as
:func:`torchmocap.sources.open_sequence` (uint8 RGB ``[H, W, 3]`` images, ``missing`` for frames that
could not be read) and offers the part of the :class:`~torchmocap.sources.sequence.Sequence`
interface that the tracker CLI uses: ``rig``, ``subject``, ``fps``, ``num_frames``,
``frames(start, stop, step)``, ``truth_joints_mm`` / ``truth_poses`` (None: no ground truth),
``close()`` and ``with`` blocks. A source is also path-like (``os.fspath`` gives its name: the
video file, ``live-0-1``), so code that names a sequence by its path can name a source too.

Errors are :class:`~torchmocap.sources.sequence.SequenceError` (a ``ValueError``) naming the file or
camera and what is wrong.
"""

from __future__ import annotations

import os
import queue
import signal
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from torchmocap.sources.sequence import Frame, SequenceError

__all__ = ["FrameSource", "SideBySideSource", "LiveStereoSource", "ReadAhead", "DebugMaps",
           "load_rig_and_subject", "save_maps"]

LIVE_MAX_FRAMES = 36000
"""Frames a live source delivers when no limit is given (20 min at 30 Hz; Ctrl-C ends sooner)."""


def load_rig_and_subject(calib_path):
    """``calib.yaml`` -> (StereoRig, SubjectMeasurements).

    The subject comes from ``subject.yaml`` beside the calibration file when there is one, else
    the defaults. Raises :class:`SequenceError` naming the file that is wrong.
    """
    from torchmocap.body import SubjectError, SubjectMeasurements, load_subject
    from torchmocap.geometry.camera import CalibrationError, load_calib

    calib_path = Path(calib_path)
    try:
        rig = load_calib(calib_path)
    except CalibrationError as exc:
        raise SequenceError(str(exc)) from None
    subject_path = calib_path.parent / "subject.yaml"
    if subject_path.is_file():
        try:
            return rig, load_subject(subject_path)
        except SubjectError as exc:
            raise SequenceError(str(exc)) from None
    return rig, SubjectMeasurements()


class FrameSource:
    """Base of the sources here: the Sequence-like interface (see the module docstring).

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


def _check_size(img: np.ndarray, rig, where: str, calib_name: str) -> None:
    if img.shape[1] != rig.width or img.shape[0] != rig.height:
        raise SequenceError(f"{where}: image is {img.shape[1]}x{img.shape[0]}, but {calib_name} says "
                            f"{rig.width}x{rig.height}")


class SideBySideSource(FrameSource):
    """One video whose frames hold both views: left image in the left half, right in the right.

    Args:
        video: path of the video file (any format OpenCV reads), ``2W x H`` pixels.
        calib: ``calib.yaml`` path or a :class:`~torchmocap.geometry.camera.StereoRig` (``W x H`` per view).
        fps: frame rate; None takes the video's (30 when it declares none).
        subject: body measurements; None reads ``subject.yaml`` beside ``calib`` (or defaults).

    Raises:
        SequenceError: the video cannot be opened, its width is not twice the calibrated width,
            or its height is not the calibrated height.
    """

    def __init__(self, video, calib, fps: float | None = None, subject=None):
        import cv2

        from torchmocap.body import SubjectMeasurements

        self.path = Path(video)
        self.name = str(self.path)
        if isinstance(calib, (str, os.PathLike)):
            self.calib_name = str(calib)
            self.rig, sub = load_rig_and_subject(calib)
        else:
            self.calib_name, self.rig, sub = "the calibration", calib, SubjectMeasurements()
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
        self._count = int(round(self._cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        if self._count <= 0:
            self._cap.release()
            raise SequenceError(f"{self.path}: the video declares no frames")
        video_fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps else (float(video_fps) if video_fps and video_fps > 0 else 30.0)
        self._next = 0

    @property
    def num_frames(self) -> int:
        return self._count

    def read(self, i: int) -> Frame:
        """Frame ``i`` (seeks when not the next one); a failed read gives a missing frame."""
        import cv2

        if i != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, img = self._cap.read()
        self._next = i + 1
        if not ok or img is None:
            warnings.warn(f"{self.path}: frame {i} unreadable: frame {i} is marked missing", stacklevel=2)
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
        import cv2

        from torchmocap.body import SubjectMeasurements

        factory = cv2.VideoCapture if capture_factory is None else capture_factory
        if isinstance(calib, (str, os.PathLike)):
            self.calib_name = str(calib)
            self.rig, sub = load_rig_and_subject(calib)
        else:
            self.calib_name, self.rig, sub = "the calibration", calib, SubjectMeasurements()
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


class _Delegate(FrameSource):
    """A wrapper that forwards the Sequence-like interface to ``self.source``."""

    def __init__(self, source):
        self.source = source

    def __getattr__(self, name):  # rig, subject, fps, meta, truth_*, path, dropped, ...
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    rig = property(lambda self: self.source.rig)
    subject = property(lambda self: self.source.subject)
    fps = property(lambda self: self.source.fps)
    truth_joints_mm = property(lambda self: self.source.truth_joints_mm)
    truth_poses = property(lambda self: self.source.truth_poses)
    truth_rig_poses = property(lambda self: getattr(self.source, "truth_rig_poses", None))
    meta = property(lambda self: getattr(self.source, "meta", {}))

    @property
    def num_frames(self) -> int:
        return self.source.num_frames

    @property
    def name(self) -> str:
        return os.fspath(self.source) if isinstance(self.source, os.PathLike) else str(getattr(self.source, "path", self.source))

    def close(self) -> None:
        self.source.close()


_END = object()


class ReadAhead(_Delegate):
    """Reads frames on a background thread into a queue of ``depth`` frames, so that reading
    and decoding overlap the tracking of earlier frames.

    Frames come out in the order the wrapped source yields them. An exception raised while
    reading is re-raised in the consumer at the point where the failed frame would have come.
    Leaving the iteration early (``break``, an exception in the consumer, ``close()``) stops the
    thread and waits for it.

    Args:
        source: any Sequence-like source (an opened sequence folder or a source here).
        depth: queue length in frames (>= 1).
        drop_oldest: when the queue is full, discard its oldest frame instead of waiting
            (lowest latency for live cameras, but the consumer then sees gaps in the frame
            numbers and fewer frames than the source's ``num_frames``); discards are counted in
            :attr:`discarded` and reported to ``source.count_dropped`` when the source has it.
    """

    def __init__(self, source, depth: int = 8, drop_oldest: bool = False):
        super().__init__(source)
        if int(depth) < 1:
            raise ValueError(f"ReadAhead: depth must be >= 1, got {depth!r}")
        self.depth = int(depth)
        self.drop_oldest = bool(drop_oldest)
        self.discarded = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._queue: queue.Queue | None = None

    def _producer(self, it, q: queue.Queue, stop: threading.Event) -> None:
        def put(item) -> bool:
            while not stop.is_set():
                try:
                    q.put(item, timeout=0.05)
                    return True
                except queue.Full:
                    if self.drop_oldest and item is not _END and not isinstance(item, _Failure):
                        try:
                            q.get_nowait()
                            self.discarded += 1
                            if hasattr(self.source, "count_dropped"):
                                self.source.count_dropped(1)
                        except queue.Empty:
                            pass
            return False

        try:
            for frame in it:
                if not put(frame):
                    break
            else:
                put(_END)
        except BaseException as exc:  # re-raised in the consumer
            put(_Failure(exc))
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def _iter_frames(self, start, stop, step):
        self._shutdown()
        q: queue.Queue = queue.Queue(maxsize=self.depth)
        stop_event = threading.Event()
        it = self.source.frames(start, stop, step)
        thread = threading.Thread(target=self._producer, args=(it, q, stop_event), name="torchmocap-readahead",
                                  daemon=True)
        self._queue, self._stop, self._thread = q, stop_event, thread
        thread.start()
        try:
            while True:
                item = q.get()
                if item is _END:
                    return
                if isinstance(item, _Failure):
                    raise item.exc
                yield item
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        """Stop the reader thread (if any) and wait for it."""
        if self._thread is None:
            return
        self._stop.set()
        while self._thread.is_alive():
            try:  # unblock a producer waiting on a full queue
                while True:
                    self._queue.get_nowait()
            except queue.Empty:
                pass
            self._thread.join(timeout=0.05)
        self._thread = None

    @property
    def running(self) -> bool:
        """True while the reader thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        self._shutdown()
        self.source.close()


class _Failure:
    def __init__(self, exc: BaseException):
        self.exc = exc


def save_maps(maps, index: int, folder) -> list[Path]:
    """Write one frame's image-line maps as PNGs (left | right side by side, 0..255 grey).

    Args:
        maps: :class:`torchmocap.imaging.ImageMaps` (``[2, 1, H, W]`` each).
        index: frame number (file names ``NNNNNN_gradient.png``, ``_shirt.png``, ``_skin.png``).
        folder: output folder (created).
    Returns:
        the written paths.
    """
    import cv2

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


class DebugMaps(_Delegate):
    """Passes frames through and saves the image line's maps of every ``every``-th frame.

    The maps (spread gradient of the shirt silhouette, shirt mask, skin mask; left | right)
    are computed with the OpenCV backend of :class:`torchmocap.imaging.ImageLine` and the given
    imaging settings (the tracker's), and written by :func:`save_maps` into ``folder``.

    Args:
        source: any Sequence-like source.
        folder: output folder, e.g. ``OUT/maps``.
        every: save frames 0, every, 2 * every, ...
        imaging: :class:`torchmocap.imaging.ImagingConfig` (the tracker's colour intervals).
    """

    def __init__(self, source, folder, every: int = 10, imaging=None):
        from torchmocap.imaging import ImageLine, ImagingConfig

        super().__init__(source)
        if int(every) < 1:
            raise ValueError(f"--debug-maps: every must be >= 1, got {every!r}")
        self.folder = Path(folder)
        self.every = int(every)
        self.line = ImageLine(imaging or ImagingConfig(), backend="opencv")
        self.saved: list[Path] = []

    def _iter_frames(self, start, stop, step):
        for frame in self.source.frames(start, stop, step):
            if not frame.missing and frame.index % self.every == 0:
                self.saved += save_maps(self.line([frame.left, frame.right]), frame.index, self.folder)
            yield frame


# ---------------------------------------------------------------------------------------------
# The tracker CLI's source options (torchmocap.track calls these two functions)

def add_source_options(parser) -> None:
    """Add ``--side-by-side``, ``--live``, ``--calib``, ``--debug-maps``."""
    g = parser.add_argument_group("other inputs (instead of SEQ)")
    g.add_argument("--side-by-side", metavar="VIDEO", default=None,
                   help="one stereo video, left view in the left half (needs --calib)")
    g.add_argument("--live", nargs=2, metavar=("L", "R"), default=None,
                   help="two live cameras by OpenCV device index (needs --calib; Ctrl-C stops)")
    g.add_argument("--calib", metavar="CALIB.yaml", default=None,
                   help="calibration for --side-by-side / --live (subject.yaml beside it is used)")
    g.add_argument("--debug-maps", nargs="?", type=int, const=10, default=None, metavar="N",
                   help="save the gradient, shirt and skin maps of every Nth frame (default 10) to OUT/maps/")


def open_cli_source(args, cfg, out_dir):
    """The frame source the CLI options ask for, or None for a plain SEQ folder (or the demo).

    Raises:
        SequenceError: conflicting options, a missing --calib, or a source that cannot be opened.
    """
    from torchmocap.sources.sequence import open_sequence

    sbs, live = getattr(args, "side_by_side", None), getattr(args, "live", None)
    debug = getattr(args, "debug_maps", None)
    if sum(x is not None for x in (args.seq, sbs, live)) > 1:
        raise SequenceError("give one input: SEQ, --side-by-side VIDEO or --live L R")
    if (sbs is not None or live is not None) and not args.calib:
        raise SequenceError(f"{'--side-by-side' if sbs is not None else '--live'} needs --calib CALIB.yaml")
    if args.calib and sbs is None and live is None:
        raise SequenceError("--calib is for --side-by-side or --live (a SEQ folder has its own calib.yaml)")
    if sbs is None and live is None and debug is None:
        return None
    if sbs is not None:
        source = ReadAhead(SideBySideSource(sbs, args.calib))
    elif live is not None:
        indices = [int(x) if str(x).isdigit() else x for x in live]
        cam = LiveStereoSource(indices[0], indices[1], args.calib, max_frames=args.max_frames)
        cam.install_interrupt_handler()
        # a short queue that blocks: every grabbed frame is tracked (contiguous frame numbers);
        # frames the cameras deliver meanwhile are lost at the driver and counted as drops
        source = ReadAhead(cam, depth=2)
    elif args.seq is not None:
        source = ReadAhead(open_sequence(args.seq))
    else:
        raise SequenceError("--debug-maps needs an input: SEQ, --side-by-side VIDEO or --live L R")
    if debug is not None:  # inside the read-ahead: maps are computed on the reader thread
        source.source = DebugMaps(source.source, Path(out_dir) / "maps", debug, cfg.imaging)
    return source
