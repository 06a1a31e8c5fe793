"""Wrappers of a source: the :class:`Delegate` base that forwards the Sequence-like interface, and
:class:`ReadAhead`, which reads frames on a background thread."""

from __future__ import annotations

import os
import queue
import threading
import warnings

from torchmocap.sources.base import FrameSource, deferred_frame_warnings

__all__ = ["Delegate", "ReadAhead"]


class Delegate(FrameSource):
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
        if isinstance(self.source, os.PathLike):
            return os.fspath(self.source)
        return str(getattr(self.source, "path", self.source))

    def close(self) -> None:
        self.source.close()


_END = object()


class ReadAhead(Delegate):
    """Reads frames on a background thread into a queue of ``depth`` frames, so that reading
    and decoding overlap the tracking of earlier frames.

    Frames come out in the order the wrapped source yields them. An exception raised while
    reading is re-raised in the consumer at the point where the failed frame would have come;
    the warnings of a frame (``sources.base.warn_frame``: an unreadable file, named) are raised
    in the consumer when it takes that frame. Leaving the iteration early (``break``, an
    exception in the consumer, Ctrl-C, ``close()``) stops the thread and waits for it.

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
        if isinstance(depth, bool) or int(depth) != depth or int(depth) < 1:
            raise ValueError(f"ReadAhead: depth must be an integer >= 1, got {depth!r}")
        self.depth = int(depth)
        self.drop_oldest = bool(drop_oldest)
        self.discarded = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._queue: queue.Queue | None = None

    def _producer(self, it, q: queue.Queue, stop: threading.Event) -> None:
        def put(item, messages: list[str]) -> bool:
            entry = (item, tuple(messages))
            messages.clear()
            while not stop.is_set():
                try:
                    q.put(entry, timeout=0.05)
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

        with deferred_frame_warnings() as messages:
            try:
                for frame in it:
                    if not put(frame, messages):
                        break
                else:
                    put(_END, messages)
            except BaseException as exc:  # re-raised in the consumer
                put(_Failure(exc), messages)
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
                item, messages = q.get()
                for message in messages:  # the frame's warnings, at the frame they belong to
                    warnings.warn(message, UserWarning, stacklevel=2)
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
