"""Zero-phase Butterworth smoothing of a run's trajectories before export (docs/formats.md §5.7).

The filter is Pose2Sim's (and the biomechanics convention of a "4th-order zero-lag
Butterworth", Winter 2009 §3.4): a low-pass Butterworth of half the requested ``order`` run
forward and then backward (``scipy.signal.sosfiltfilt``), so the phase cancels and the whole
filter has the requested order. Its gain at frequency ``f`` is the squared magnitude of the
half-order digital filter (bilinear transform, so with the pre-warped frequencies):

    |H(f)|^2 = 1 / (1 + (tan(pi f / fps) / tan(pi fc / fps)) ** order)

which is 1/2 (-6 dB) at the cutoff ``fc``.

Frames without an estimate do not enter the filter: each run of consecutive valid frames
(consecutive frame numbers, finite values, and a state other than those in
:data:`INVALID_STATES`) is filtered on its own and the frames between runs are left as they
are. Runs of at most :func:`min_frames` = 3 (order / 2 + 1) frames (scipy's default edge
padding, and Pose2Sim's) are left unfiltered.

Ends: each run is extended by its odd reflection over ``3 fps / cutoff`` frames (at most the
run's length - 1), three time constants of the filter, so a trajectory of constant velocity
passes unchanged to ~1e-8 of its span up to the run's ends. (scipy's and Pose2Sim's default
of 3 (order / 2 + 1) = 9 frames leaves a transient there: 0.8 mm at 300 mm/s, 100 fps, 6 Hz.)

:func:`butterworth_zero_phase` is numpy/scipy only; :func:`smooth_run` applies it to a
:class:`torchmocap.outputs.reader.Run`: the key points, and the DOFs (angles unwrapped first,
so that a turn through +-180 degrees is not a jump) that the BVH export writes.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from scipy import signal

from torchmocap.outputs.errors import ExportError

__all__ = ["INVALID_STATES", "Smoothing", "butterworth_zero_phase", "valid_runs", "butterworth_gain",
           "min_frames", "padlen", "smooth_run"]

INVALID_STATES = ("missing",)
"""Run states (poses.csv's ``state``) of frames never filtered nor used. A ``searching`` frame
has an estimate in the start-up search (finite values, filtered like the others) and none
before a person is found (empty cells: left out by the finiteness test)."""


class Smoothing(NamedTuple):
    """What :func:`smooth_run` did: a one-line description for the console."""

    cutoff_hz: float
    order: int
    fps: float
    runs: int
    """Runs of valid frames that were filtered."""
    filtered_frames: int
    unfiltered_frames: int
    """Valid frames in runs too short to filter (left as they are)."""
    invalid_frames: int
    """Frames without an estimate (left as they are)."""

    def describe(self) -> str:
        text = (f"smoothed: zero-phase Butterworth, order {self.order}, cutoff {self.cutoff_hz:g} Hz at "
                f"{self.fps:g} fps, {self.filtered_frames} frames in {self.runs} run(s)")
        if self.unfiltered_frames:
            text += f", {self.unfiltered_frames} frames in runs too short to filter left as they are"
        if self.invalid_frames:
            text += f", {self.invalid_frames} frames without an estimate left as they are"
        return text


def _check(fps: float, cutoff_hz: float, order: int) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise ExportError(f"smoothing: the frame rate must be a positive number, got {fps}")
    if not 0 < cutoff_hz < fps / 2:
        raise ExportError(f"--cutoff {cutoff_hz:g} Hz: must be above 0 and below half the frame rate "
                          f"({fps / 2:g} Hz at {fps:g} fps)")
    if order < 2 or order % 2:
        raise ExportError(f"--order {order}: must be an even number >= 2 (a Butterworth of half that order "
                          "runs forward and backward)")


def min_frames(order: int) -> int:
    """Runs of at most this many frames are too short to filter (scipy's default padding)."""
    return 3 * (order // 2 + 1)


def padlen(n: int, fps: float, cutoff_hz: float, order: int) -> int:
    """Frames of odd-reflection padding at each end of a run of ``n`` frames (module docstring)."""
    return min(n - 1, max(min_frames(order), int(np.ceil(3.0 * fps / cutoff_hz))))


def butterworth_gain(f_hz, fps: float, cutoff_hz: float, order: int = 4):
    """The zero-phase filter's gain at ``f_hz`` (the formula of the module docstring)."""
    ratio = np.tan(np.pi * np.asarray(f_hz, dtype=np.float64) / fps) / np.tan(np.pi * cutoff_hz / fps)
    return 1.0 / (1.0 + ratio ** order)


def valid_runs(valid: np.ndarray, frames: np.ndarray | None = None) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` row ranges of consecutive valid rows (``valid [T]`` bool); with
    ``frames [T]`` (frame numbers) a jump in the numbering also ends a run."""
    valid = np.asarray(valid, dtype=bool)
    if not len(valid):
        return []
    joined = valid[1:] & valid[:-1]  # row i + 1 continues the run of row i
    if frames is not None:
        joined &= np.diff(np.asarray(frames)) == 1
    starts = np.flatnonzero(valid & np.concatenate(([True], ~joined)))
    stops = np.flatnonzero(valid & np.concatenate((~joined, [True]))) + 1
    return list(zip(starts.tolist(), stops.tolist()))


def butterworth_zero_phase(x: np.ndarray, fps: float, cutoff_hz: float, order: int = 4,
                           valid: np.ndarray | None = None, frames: np.ndarray | None = None) -> np.ndarray:
    """Zero-phase low-pass of ``x [T, ...]`` along its first axis (see the module docstring).

    Args:
        x: ``[T, ...]`` samples at ``fps`` (any trailing shape; float64 result).
        fps: frames per second; cutoff_hz: the cutoff (0 < cutoff < fps / 2); order: even, >= 2.
        valid: ``[T]`` bool, the frames to use (default all); rows with a non-finite value are
            never used.
        frames: ``[T]`` frame numbers; a jump in them ends a run (default: none).

    Returns:
        ``[T, ...]``: each run of valid frames filtered, the other rows as in ``x``.

    Raises:
        ExportError: a cutoff at or above half the frame rate, or an odd order.
    """
    _check(fps, cutoff_hz, order)
    x = np.asarray(x, dtype=np.float64)
    flat = x.reshape(len(x), -1)
    ok = np.isfinite(flat).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    sos = signal.butter(order // 2, cutoff_hz / (fps / 2), btype="low", output="sos")
    out = flat.copy()
    for start, stop in valid_runs(ok, frames):
        n = stop - start
        if n > min_frames(order):
            out[start:stop] = signal.sosfiltfilt(sos, flat[start:stop], axis=0,
                                                 padlen=padlen(n, fps, cutoff_hz, order))
    return out.reshape(x.shape)


def smooth_run(run, cutoff_hz: float, order: int = 4, fps: float | None = None):
    """``(run, Smoothing)``: a copy of ``run`` (a :class:`~torchmocap.outputs.reader.Run`) with
    its key points ``joints_mm [T, K, 3]`` and its DOFs ``q [T, D]`` smoothed. Angles (the
    revolute DOFs, :attr:`Run.angle_columns`) are unwrapped along each run of frames first, so
    a turn through +-pi is filtered as the turn it is; they stay unwrapped (continuous) in the
    result. Frames whose state is one of :data:`INVALID_STATES`, or without finite key points
    and DOFs, are left as they are and end a run.

    Raises:
        ExportError: a cutoff at or above half the frame rate, or an odd order.
    """
    rate = float(fps) if fps else run.fps
    _check(rate, cutoff_hz, order)
    T = len(run.frames)
    ok = np.array([s not in INVALID_STATES for s in run.state], dtype=bool)
    ok &= np.isfinite(run.joints_mm.reshape(T, -1)).all(axis=1) & np.isfinite(run.q).all(axis=1)
    runs = valid_runs(ok, run.frames)
    q = run.q.astype(np.float64).copy()
    angles = run.angle_columns
    for start, stop in runs:  # unwrap the angles within each run (gaps keep their values)
        q[start:stop, angles] = np.unwrap(q[start:stop, angles], axis=0)
    q = butterworth_zero_phase(q, rate, cutoff_hz, order, ok, run.frames)
    joints = butterworth_zero_phase(run.joints_mm, rate, cutoff_hz, order, ok, run.frames)
    long_runs = [(a, b) for a, b in runs if b - a > min_frames(order)]
    filtered = sum(b - a for a, b in long_runs)
    report = Smoothing(cutoff_hz, order, rate, len(long_runs), filtered, int(ok.sum()) - filtered,
                       T - int(ok.sum()))
    return dataclasses.replace(run, q=q, joints_mm=joints), report
