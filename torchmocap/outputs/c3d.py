"""C3D export (docs/formats.md §5.6), written by the maintained ``c3d`` package (pure Python):
the run's key points as C3D points, in the Y-up export frame
(:data:`~torchmocap.outputs.frames.W_OUT_CAMERA`, as TRC and BVH), mm unless ``units`` says
otherwise.

* Points are stored as float32 (``POINT:SCALE`` = -1, the C3D convention for floating-point
  data), so the file keeps what joints.csv holds to float32 precision (2.4e-4 mm at 2-4 m)
  instead of the 16-bit integers of a positive scale.
* ``POINT:LABELS`` are the key point names, ``POINT:UNITS`` the units, ``POINT:RATE`` the frame
  rate, ``POINT:X_SCREEN`` / ``Y_SCREEN`` = ``+X`` / ``+Y`` (Y up on screen).
* C3D frames are consecutive and numbered from 1: C3D frame ``n + 1`` is the run's frame ``n``
  (the header's first frame is the run's first frame number + 1; ezc3d reports it as the run's
  frame number). Frames missing from the run's numbering, and key points without an estimate,
  are invalid points (residual -1; readers show them as gaps or NaN).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from torchmocap.outputs.errors import ExportError
from torchmocap.outputs.frames import UNIT_SCALE, W_OUT_CAMERA
from torchmocap.outputs.reader import Run

__all__ = ["write_c3d", "C3D_UNITS"]

C3D_UNITS = {"mm": "mm", "cm": "cm", "m": "m"}
"""``--units`` -> the ``POINT:UNITS`` string."""


def write_c3d(run: Run, path, units: str = "mm", fps: float | None = None) -> Path:
    """Write the run's key points as C3D (see the module docstring); ``units`` one of
    :data:`~torchmocap.outputs.frames.UNIT_SCALE`, ``fps`` default the run's. Returns the path.

    Raises:
        ExportError: unknown units, or frame numbers that are not increasing.
    """
    import c3d  # the package, imported only for this export

    if units not in UNIT_SCALE:
        raise ExportError(f"--units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    frames = np.asarray(run.frames, dtype=np.int64)
    if len(frames) > 1 and np.any(np.diff(frames) <= 0):
        raise ExportError(f"{run.folder / 'poses.csv'}: frame numbers are not increasing")
    rate = float(fps) if fps else run.fps
    first = int(frames[0])
    n = int(frames[-1]) - first + 1
    K = len(run.joint_names)
    # [n, K, 5]: x, y, z, residual (-1: invalid), camera mask; consecutive frames first..last
    points = np.zeros((n, K, 5), dtype=np.float64)
    points[..., 3] = -1.0
    rows = frames - first
    P = run.joints_mm @ W_OUT_CAMERA.T * UNIT_SCALE[units]
    ok = np.isfinite(P).all(axis=-1)  # [T, K]
    points[rows, :, :3] = np.where(ok[..., None], P, 0.0)
    points[rows, :, 3] = np.where(ok, 0.0, -1.0)
    writer = c3d.Writer(point_rate=rate, point_scale=-1.0, point_units=C3D_UNITS[units])
    writer.set_point_labels(list(run.joint_names))
    writer.set_start_frame(first + 1)
    writer.set_screen_axis("+X", "+Y")
    no_analog = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(points[i].astype(np.float32), no_analog) for i in range(n)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "No analog data found", UserWarning)  # we write none
        writer.write(fh)
    return path
