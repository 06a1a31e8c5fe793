"""The run writer: a run folder's outputs (docs/formats.md §4), written as the frames come and
flushed in batches, so that a run that ends in any way keeps what it computed;
:mod:`torchmocap.outputs.reader` reads them back."""

from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path

from torchmocap.outputs.tables import json_safe

__all__ = ["RunWriter", "FLUSH_FRAMES", "FLUSH_S"]

FLUSH_FRAMES = 30
"""The CSV rows reach the files at least every this many frames ..."""
FLUSH_S = 1.0
"""... and at least every this many seconds (the first frame written after it flushes)."""
_BUFFER_BYTES = 1 << 20  # holds far more than FLUSH_FRAMES frames: the files grow only at a flush


class RunWriter:
    """Writes ``poses.csv``, ``joints.csv`` (rows flushed in batches) and ``summary.json``.

    Rows are kept in the files' buffers and written out every ``flush_frames`` frames, when
    ``flush_s`` seconds have passed since the last flush, before every ``summary.json`` and on
    :meth:`close` (the end of a ``with`` block, also on an exception or Ctrl-C). Each flush
    writes whole rows of both files (all key points of a frame with its pose row), so a run
    killed outright (SIGKILL, power) keeps every frame up to the last flush, complete.

    Args:
        out_dir: the output folder (created).
        dof_names: the model's DOF names (columns of poses.csv).
        joint_names: the key point names (rows of joints.csv).
        flush_frames: flush after this many frames (1: every frame).
        flush_s: flush on the first frame this many seconds after the last flush.
    """

    def __init__(self, out_dir, dof_names, joint_names, flush_frames: int = FLUSH_FRAMES, flush_s: float = FLUSH_S):
        if isinstance(flush_frames, bool) or int(flush_frames) != flush_frames or flush_frames < 1:
            raise ValueError(f"RunWriter: flush_frames must be an integer >= 1, got {flush_frames!r}")
        if not flush_s >= 0:
            raise ValueError(f"RunWriter: flush_s must be >= 0, got {flush_s!r}")
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.joint_names = list(joint_names)
        self.flush_frames, self.flush_s = int(flush_frames), float(flush_s)
        self._poses_f = open(self.out / "poses.csv", "w", newline="", buffering=_BUFFER_BYTES)
        self._joints_f = open(self.out / "joints.csv", "w", newline="", buffering=_BUFFER_BYTES)
        self._poses = csv.writer(self._poses_f)
        self._joints = csv.writer(self._joints_f)
        self._poses.writerow(["frame", "time_s", *dof_names, "confidence", "state"])
        self._joints.writerow(["frame", "joint", "x_mm", "y_mm", "z_mm", "state"])
        self.pending = 0  # frames written since the last flush
        self.flushed_frames = 0  # frames in the files on disk
        self.flush()
        self._last_flush = time.monotonic()

    def write(self, result) -> None:
        """Append one ``FrameResult`` (flushed with its batch). A frame without an estimate
        (NaN: ``searching`` before a person is found, ``missing``) gets empty DOF and coordinate
        cells; its state says why. Every row of both files ends with the frame's state."""
        fmt = lambda v, spec: format(v, spec) if math.isfinite(v) else ""  # noqa: E731
        self._poses.writerow([result.index, f"{result.time_s:.6f}", *(fmt(v, ".6g") for v in result.q.tolist()),
                              f"{result.confidence:.4f}", result.state])
        state = result.state
        self._joints.writerows([result.index, name, *(fmt(v, ".3f") for v in p), state]
                               for name, p in zip(self.joint_names, result.keypoints_mm.tolist()))
        self.pending += 1
        if self.pending >= self.flush_frames or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the rows kept so far to both files (joints first: a frame in poses.csv on disk
        always has its key points in joints.csv); nothing after :meth:`close`."""
        if self._poses_f.closed:
            return
        self._joints_f.flush()
        self._poses_f.flush()
        self.flushed_frames += self.pending
        self.pending = 0
        self._last_flush = time.monotonic()

    def write_summary(self, summary: dict) -> None:
        """Flush the rows, then write ``summary.json`` (non-finite numbers as null), whole or not
        at all: into a temporary file that then replaces it (a run killed while writing keeps
        the old one)."""
        self.flush()
        path = self.out / "summary.json"
        tmp = path.with_name(".summary.json.tmp")
        tmp.write_text(json.dumps(json_safe(summary), indent=2))
        os.replace(tmp, path)

    def close(self) -> None:
        """Flush and close the files (safe to call twice)."""
        if self._poses_f.closed:
            return
        try:
            self.flush()
        finally:
            self._joints_f.close()
            self._poses_f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
