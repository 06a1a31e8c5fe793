"""Per-frame tables of a run: the wide CSV and JSON exports (left camera frame, mm;
docs/formats.md §5.3-5.4), and :func:`json_safe`, the project's one NaN cleaning for JSON."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from torchmocap.outputs.reader import Run

__all__ = ["json_safe", "write_wide_csv", "write_json"]


def json_safe(value):
    """``value`` with every non-finite float (NaN, +-inf) replaced by None, recursively through
    dicts, lists and tuples (tuples become lists): JSON has no NaN, ``json.dumps`` would write
    an invalid ``NaN``."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(x) for k, x in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(x) for x in value]
    return value


def write_wide_csv(run: Run, path) -> Path:
    """One row per frame: frame,time_s,confidence,state,<joint>_x_mm,<joint>_y_mm,<joint>_z_mm,...
    (left camera frame, mm). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "confidence", "state"]
                   + [f"{n}_{a}_mm" for n in run.joint_names for a in "xyz"])
        for i in range(len(run.frames)):
            w.writerow([int(run.frames[i]), f"{run.time_s[i]:.6f}", f"{run.confidence[i]:.4f}", run.state[i]]
                       + ["" if not math.isfinite(v) else f"{v:.3f}" for v in run.joints_mm[i].ravel()])
    return path


def write_json(run: Run, path) -> Path:
    """``{"units", "frame_of_reference", "fps", "joints", "frames": [{frame, time_s, confidence,
    state, positions_mm: K x [x, y, z]}]}`` (left camera frame; null where absent). Returns the
    path."""
    path = Path(path)
    doc = {
        "units": "mm",
        "frame_of_reference": "left camera: x right, y down, z forward (OpenCV)",
        "fps": run.fps,
        "joints": run.joint_names,
        "frames": [
            {"frame": int(run.frames[i]), "time_s": float(run.time_s[i]), "confidence": float(run.confidence[i]),
             "state": run.state[i],
             "positions_mm": json_safe([[round(float(v), 3) for v in p] for p in run.joints_mm[i]])}
            for i in range(len(run.frames))],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))
    return path
