"""TRC (OpenSim marker trajectories, PathFileType 4): the run's key points, mm, Y-up frame
(docs/formats.md §5.2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from torchmocap.outputs.errors import ExportError
from torchmocap.outputs.frames import W_OUT_CAMERA
from torchmocap.outputs.reader import Run

__all__ = ["write_trc", "read_trc"]


def write_trc(run: Run, path, fps: float | None = None) -> Path:
    """OpenSim marker trajectories (TRC, PathFileType 4) of the key points, mm, Y-up frame;
    ``fps`` default the run's. Returns the path."""
    path = Path(path)
    rate = float(fps) if fps else run.fps
    T, K = run.joints_mm.shape[:2]
    P = run.joints_mm @ W_OUT_CAMERA.T
    head = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:.6g}\t{rate:.6g}\t{T}\t{K}\tmm\t{rate:.6g}\t1\t{T}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in run.joint_names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(K)),
        "",
    ]
    rows = []
    for i in range(T):
        vals = "\t".join("" if not math.isfinite(v) else f"{v:.4f}" for v in P[i].ravel())
        rows.append(f"{i + 1}\t{run.time_s[i]:.6f}\t{vals}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(head + rows) + "\n")
    return path


def read_trc(path) -> tuple[list[str], np.ndarray, np.ndarray, dict]:
    """Read a TRC file -> (marker names, time ``[T]``, positions ``[T, M, 3]`` in the file's frame
    and units, header dict of the third line's values)."""
    path = Path(path)
    lines = path.read_text().splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise ExportError(f"{path}: not a TRC file (no PathFileType line)")
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    header = dict(zip(keys, values))
    names = [n for n in lines[3].split("\t")[2:] if n]
    data = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    times = np.array([float(r[1]) for r in data])
    pos = np.array([[float(v) if v else np.nan for v in r[2:2 + 3 * len(names)]] for r in data])
    return names, times, pos.reshape(len(data), len(names), 3), header
