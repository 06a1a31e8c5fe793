"""The run writer: a run folder's outputs (docs/formats.md §4), written frame by frame so
nothing computed is lost; :mod:`torchmocap.outputs.reader` reads them back."""

from __future__ import annotations

import csv
import json
import os
import math
from pathlib import Path

from torchmocap.outputs.tables import json_safe

__all__ = ["RunWriter"]


class RunWriter:
    """Writes ``poses.csv``, ``joints.csv`` (flushed every frame) and, at the end, ``summary.json``.

    Args:
        out_dir: the output folder (created).
        dof_names: the model's DOF names (columns of poses.csv).
        joint_names: the key point names (rows of joints.csv).
    """

    def __init__(self, out_dir, dof_names, joint_names):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.joint_names = list(joint_names)
        self._poses_f = open(self.out / "poses.csv", "w", newline="")
        self._joints_f = open(self.out / "joints.csv", "w", newline="")
        self._poses = csv.writer(self._poses_f)
        self._joints = csv.writer(self._joints_f)
        self._poses.writerow(["frame", "time_s", *dof_names, "confidence", "state"])
        self._joints.writerow(["frame", "joint", "x_mm", "y_mm", "z_mm", "state"])

    def write(self, result) -> None:
        """Append one ``FrameResult`` and flush. A frame without an estimate (NaN: ``searching``
        before a person is found, ``missing``) gets empty DOF and coordinate cells; its state
        says why. Every row of both files ends with the frame's state."""
        fmt = lambda v, spec: format(v, spec) if math.isfinite(v) else ""  # noqa: E731
        self._poses.writerow([result.index, f"{result.time_s:.6f}", *(fmt(v, ".6g") for v in result.q.tolist()),
                              f"{result.confidence:.4f}", result.state])
        for name, p in zip(self.joint_names, result.keypoints_mm.tolist()):
            self._joints.writerow([result.index, name, *(fmt(v, ".3f") for v in p), result.state])
        self._poses_f.flush()
        self._joints_f.flush()

    def write_summary(self, summary: dict) -> None:
        """Write ``summary.json`` (non-finite numbers as null), whole or not at all: into a
        temporary file that then replaces it (a run killed while writing keeps the old one)."""
        path = self.out / "summary.json"
        tmp = path.with_name(".summary.json.tmp")
        tmp.write_text(json.dumps(json_safe(summary), indent=2))
        os.replace(tmp, path)

    def close(self) -> None:
        self._poses_f.close()
        self._joints_f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
