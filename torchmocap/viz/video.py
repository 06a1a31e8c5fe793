"""MP4 video that browsers play: H.264 through the ffmpeg binary of ``imageio-ffmpeg``, else
OpenCV's MPEG-4 Part 2 (``mp4v``) with a one-line note.

:class:`VideoWriter` takes RGB frames (``[H, W, 3]`` uint8, all of one size) and encodes them
in a background thread, so the caller (the tracking loop) only hands a frame over (or, with
:meth:`VideoWriter.write_later`, what to draw it from: the drawing runs there too): H.264
(``libx264``, ``yuv420p``, ``+faststart``: the index first, so a browser starts playing before
the download ends), width and height padded to even numbers (``yuv420p`` needs them) by
repeating the last column / row. :func:`h264_available` says which codec a writer will use.
"""
from __future__ import annotations

import functools
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

__all__ = ["VideoWriter", "h264_available", "ffmpeg_exe"]


@functools.lru_cache(maxsize=1)
def ffmpeg_exe() -> str | None:
    """The ffmpeg binary shipped by ``imageio-ffmpeg`` (or the one it finds), None without one."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError, OSError):
        return None


@functools.lru_cache(maxsize=1)
def h264_available() -> bool:
    """True when :func:`ffmpeg_exe` exists and has the ``libx264`` encoder."""
    exe = ffmpeg_exe()
    if exe is None:
        return False
    try:
        proc = subprocess.run([exe, "-hide_banner", "-encoders"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0 and "libx264" in proc.stdout


_END = object()


class VideoWriter:
    """RGB frames -> ``path`` (MP4), encoded off the caller's thread.

    Args:
        path: the ``.mp4`` file.
        fps: frames per second of the video.
        codec: ``"auto"`` (H.264 where :func:`h264_available`, else ``mp4v`` with a note),
            ``"h264"`` (an error without it) or ``"mp4v"``.
        crf: H.264 quality (0 lossless .. 51; 18 looks like the input).
        preset: x264's speed preset; ``ultrafast`` costs about 11 ms of CPU per 1280 x 480 frame
            (``veryfast`` 24 ms, for files a third of the size).
        queue_frames: frames waiting for the encoder at most; :meth:`write` waits when full.
        note: where the one-line note about the fallback goes (default: stderr).

    ``codec`` (after the first frame): the codec in use, ``"h264"`` or ``"mp4v"``.
    Errors of the encoder (a full disk, a dead ffmpeg) are raised by the next :meth:`write`
    or by :meth:`close` as ``RuntimeError`` naming the file.
    """

    def __init__(self, path, fps: float, codec: str = "auto", crf: int = 18, preset: str = "ultrafast",
                 queue_frames: int = 32, note=None):
        if codec not in ("auto", "h264", "mp4v"):
            raise ValueError(f"codec must be auto, h264 or mp4v, got {codec!r}")
        self.path = Path(path)
        self.fps = float(fps)
        self.crf = int(crf)
        self.preset = preset
        self.codec = "h264" if codec == "auto" and h264_available() else ("mp4v" if codec == "auto" else codec)
        if codec == "auto" and self.codec == "mp4v":
            (note or (lambda s: print(s, file=sys.stderr)))(
                f"note: {self.path.name}: no H.264 encoder here (imageio-ffmpeg missing?); writing MPEG-4 Part 2 "
                "(mp4v), which browsers do not play")
        if self.codec == "h264" and not h264_available():
            raise RuntimeError(f"{self.path}: no H.264 encoder here (imageio-ffmpeg's ffmpeg with libx264)")
        self.size: tuple[int, int] | None = None  # (width, height) as encoded (even for H.264)
        self.frames_queued = 0  # handed over by write()
        self.frames_written = 0  # passed to the encoder
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, int(queue_frames)))
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._proc = None
        self._cv = None

    # ---------------------------------------------------------------- caller side
    def write(self, rgb: np.ndarray) -> None:
        """Queue one frame (``[H, W, 3]`` uint8 RGB; the first frame fixes the size)."""
        self._raise_error()
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"{self.path}: frames must be [H, W, 3] uint8 RGB, got {rgb.shape} {rgb.dtype}")
        self._put(rgb.copy(), rgb.shape[0], rgb.shape[1])

    def write_later(self, make: Callable[[], np.ndarray], height: int, width: int) -> None:
        """Queue a frame that the encoder thread makes: ``make()`` returns it (``[height, width,
        3]`` uint8 RGB), e.g. by drawing an overlay, so that the drawing too stays off the
        caller's thread. ``make`` must use only what the caller no longer changes. A frame of
        another size, or an exception in ``make``, is raised by the next :meth:`write` or by
        :meth:`close` as ``RuntimeError`` naming the file, as the encoder's errors."""
        self._raise_error()
        self._put(make, int(height), int(width))

    def _put(self, item, h: int, w: int) -> None:
        """Queue a frame or a frame maker of ``h x w`` pixels (the first starts the encoder)."""
        if self._thread is None:
            self.size = (w + w % 2, h + h % 2) if self.codec == "h264" else (w, h)
            self._start(w, h)
        elif (h, w) != self._in_shape:
            raise ValueError(f"{self.path}: frame of {w}x{h} after frames of {self._in_shape[1]}x{self._in_shape[0]}")
        while True:  # wait for room, but notice a dead encoder
            try:
                self._queue.put(item, timeout=0.5)
                self.frames_queued += 1
                break
            except queue.Full:
                self._raise_error()

    def pending(self) -> int:
        """Frames handed over but not yet passed to the encoder."""
        return self.frames_queued - self.frames_written

    def close(self, progress=None) -> None:
        """Encode what is queued, finish the file and wait for it. ``progress``: optional callable
        ``(frames_done, frames_total)`` called as the queue drains."""
        if self._thread is None:
            return
        self._queue.put(_END)
        while self._thread.is_alive():
            self._thread.join(timeout=0.2)
            if progress is not None:
                progress(self.frames_written, self.frames_queued)
        self._thread = None
        self._raise_error()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _raise_error(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"{self.path}: video encoding failed: {err}") from err

    # ---------------------------------------------------------------- encoder side
    def _start(self, w: int, h: int) -> None:
        self._in_shape = (h, w)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.codec == "h264":
            W, H = self.size
            cmd = [ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                   "-s", f"{W}x{H}", "-r", f"{self.fps:g}", "-i", "-", "-an", "-c:v", "libx264", "-preset", self.preset,
                   "-crf", str(self.crf), "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(self.path)]
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        else:
            self._cv = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._cv.isOpened():
                raise RuntimeError(f"{self.path}: OpenCV cannot write MP4 video here")
        self._thread = threading.Thread(target=self._run, name=f"video:{self.path.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while True:
                rgb = self._queue.get()
                if rgb is _END:
                    break
                if self._error is None:
                    self._encode(self._made(rgb) if callable(rgb) else rgb)
                    self.frames_written += 1
        except BaseException as exc:  # handed to the caller's thread
            self._error = exc
            self._drain()
        finally:
            self._finish()

    def _made(self, make: Callable[[], np.ndarray]) -> np.ndarray:
        """The frame of a :meth:`write_later` maker, checked against the video's size."""
        rgb = np.asarray(make())
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.shape[:2] != self._in_shape:
            raise ValueError(f"a frame maker returned {rgb.shape} {rgb.dtype}, expected {self._in_shape[0]}x"
                             f"{self._in_shape[1]}x3 uint8 RGB")
        return rgb

    def _drain(self) -> None:
        while self._queue.get() is not _END:
            pass

    def _encode(self, rgb: np.ndarray) -> None:
        if self._proc is not None:
            h, w = rgb.shape[:2]
            W, H = self.size
            if (W, H) != (w, h):
                rgb = np.pad(rgb, ((0, H - h), (0, W - w), (0, 0)), mode="edge")
            try:
                self._proc.stdin.write(np.ascontiguousarray(rgb).tobytes())
            except (BrokenPipeError, OSError) as exc:
                raise RuntimeError(f"ffmpeg stopped: {self._stderr_tail() or exc}") from None
        else:
            self._cv.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def _stderr_tail(self) -> str:
        try:
            self._proc.wait(timeout=10)
            return self._proc.stderr.read().decode(errors="replace").strip().splitlines()[-1]
        except (subprocess.TimeoutExpired, IndexError, OSError, ValueError):
            return ""

    def _finish(self) -> None:
        if self._proc is not None:
            proc, self._proc = self._proc, None
            try:
                proc.stdin.close()
            except OSError:
                pass
            err = proc.stderr.read().decode(errors="replace").strip()
            if proc.wait() != 0 and self._error is None:
                self._error = RuntimeError(f"ffmpeg exit {proc.returncode}: {err.splitlines()[-1] if err else ''}")
        if self._cv is not None:
            self._cv.release()
            self._cv = None
