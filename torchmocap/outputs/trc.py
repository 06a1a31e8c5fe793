"""TRC (OpenSim marker trajectories, PathFileType 4) as Pose2Sim and OpenSim write and read it
(docs/formats.md §5.2): the run's key points in the Y-up export frame, metres by default.

Layout (tab separated; ``K`` markers, ``T`` rows)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    <fps>     <fps>       T          K           m      <fps>         <first frame>       <span>
    Frame#  Time  <name 1>  ''  ''  <name 2>  ''  ''  ...  <name K>  ''  ''
    ''      ''    X1  Y1  Z1  X2  Y2  Z2  ...  XK  YK  ZK  ''
    <blank line>
    <frame>  <time_s>  x1 y1 z1 ...                         (one row per frame of poses.csv)

Every marker name is followed by two empty columns (a tab after every column of its X/Y/Z
triple), so a reader that splits the line by tabs finds marker k at column 2 + 3 k. ``Frame#``
is the run's frame number (joints.csv's ``frame``, counted from 0 as Pose2Sim counts them), not
a row counter; ``Time`` the run's ``time_s``, or ``time_s[0] + (frame - frame[0]) / fps`` when
``fps`` is given. ``OrigDataStartFrame`` is the first frame number and ``OrigNumFrames`` the
span of frame numbers (``last - first + 1``; equal to ``NumFrames`` unless frames are missing).
A marker without an estimate has three empty fields.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from torchmocap.outputs.errors import ExportError
from torchmocap.outputs.frames import UNIT_SCALE, W_OUT_CAMERA
from torchmocap.outputs.reader import Run

__all__ = ["write_trc", "read_trc"]

HEADER_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame",
               "OrigNumFrames")


DECIMALS = {"mm": 3, "cm": 4, "m": 6}
"""Decimals written per unit: 1 um."""


def write_trc(run: Run, path, fps: float | None = None, units: str = "m") -> Path:
    """Write the run's key points as TRC (see the module docstring); ``units`` one of
    :data:`~torchmocap.outputs.frames.UNIT_SCALE` (default m), ``fps`` default the run's.
    Returns the path."""
    if units not in UNIT_SCALE:
        raise ExportError(f"--units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    path = Path(path)
    rate = float(fps) if fps else run.fps
    T, K = run.joints_mm.shape[:2]
    P = run.joints_mm @ W_OUT_CAMERA.T * UNIT_SCALE[units]
    frames = np.asarray(run.frames, dtype=np.int64)
    times = run.time_s[0] + (frames - frames[0]) / rate if fps else run.time_s
    span = int(frames[-1] - frames[0] + 1)
    values = (f"{rate:.6g}", f"{rate:.6g}", T, K, units, f"{rate:.6g}", int(frames[0]), span)
    head = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "\t".join(HEADER_KEYS),
        "\t".join(map(str, values)),
        "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in run.joint_names),
        "\t\t" + "".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}\t" for k in range(K)),
        "",
    ]
    d = DECIMALS[units]
    rows = [f"{frames[i]}\t{times[i]:.6f}\t" + "\t".join(f"{v:.{d}f}" if math.isfinite(v) else "" for v in P[i].ravel())
            for i in range(T)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(head + rows) + "\n")
    return path


def read_trc(path) -> tuple[list[str], np.ndarray, np.ndarray, dict, np.ndarray]:
    """Read a TRC file -> (marker names, time ``[T]``, positions ``[T, M, 3]`` in the file's frame
    and units (NaN where empty), header dict of the third line's values, ``Frame#`` ``[T]``).
    Marker names are read at the columns 2, 5, 8, ... of the tab-split name line.

    Raises:
        ExportError: not a TRC file, or a malformed line.
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise ExportError(f"{path}: not a TRC file (no PathFileType line)")
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    cols = lines[3].split("\t")
    names = [n for n in cols[2::3] if n]
    data = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    width = 3 * len(names)
    try:
        frames = np.array([int(r[0]) for r in data], dtype=np.int64)
        times = np.array([float(r[1]) for r in data])
        pos = np.array([[float(v) if v.strip() else np.nan for v in (r[2:] + [""] * width)[:width]] for r in data])
    except (ValueError, IndexError):
        raise ExportError(f"{path}: a data line is malformed") from None
    return names, times, pos.reshape(len(data), len(names), 3), header, frames
