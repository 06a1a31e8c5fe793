"""The one reader of a run folder (what ``python -m torchmocap.track --out OUT`` writes,
docs/formats.md §4).

A run folder holds ``poses.csv`` (frame,time_s,<dof names>,confidence,state), ``joints.csv``
(frame,joint,x_mm,y_mm,z_mm; left camera frame), ``summary.json`` and ``config.yaml`` (the body
model). :func:`load_run` reads all of it into a :class:`Run`; :func:`read_poses` and
:func:`read_joints` read one file each. The subject's measurements come from the first of
(:func:`subject_candidates`):

1. ``subject_path`` (``--subject``; an error when that file does not exist),
2. ``OUT/subject.yaml`` (what ``track`` used, written beside its outputs),
3. the ``subject.yaml`` of the sequence named in ``OUT/summary.json``,
4. else the bone lengths measured from ``joints.csv`` (they are constant in a run;
   :func:`measured_subject`), the other measurements at their defaults.

:attr:`Run.subject_source` says which one was used.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from torchmocap.body import SKELETONS, BodyModel, SubjectError, SubjectMeasurements, load_subject
from torchmocap.outputs.errors import ExportError
from torchmocap.schema import ConfigError
from torchmocap.tracking.config import load_config

__all__ = ["Run", "Poses", "load_run", "read_poses", "read_joints", "measured_subject", "subject_candidates",
           "read_truth_poses", "run_sequence"]


@dataclass
class Run:
    """A finished run, read back.

    Attributes:
        folder: the run folder.
        frames: ``[T]`` frame numbers; time_s ``[T]`` seconds.
        dof_names: the DOF columns; q ``[T, D]`` (rad; root translation mm).
        confidence: ``[T]``; state: T strings.
        joint_names: the K key point names of joints.csv, in the model's order.
        joints_mm: ``[T, K, 3]`` left camera frame (NaN where absent).
        config: the run's TrackConfig; subject: its SubjectMeasurements; subject_source: where
            they came from (a path and which candidate it was, or "measured from joints.csv").
    """

    folder: Path
    frames: np.ndarray
    time_s: np.ndarray
    dof_names: list[str]
    q: np.ndarray
    confidence: np.ndarray
    state: list[str]
    joint_names: list[str]
    joints_mm: np.ndarray
    config: object
    subject: object
    subject_source: str

    @property
    def fps(self) -> float:
        """Frames per second over the whole run's time span (30 when there is one frame): the
        span, not one time step, and then the roundest number within what the times' 1 us
        precision allows (30 from 5 frames at 0.033333 s, 29.97003 from 300 NTSC frames)."""
        if len(self.time_s) < 2:
            return 30.0
        steps = float(np.sum(np.diff(self.frames)))
        span = float(self.time_s[-1] - self.time_s[0])
        if span <= 0:
            return 30.0
        fps = steps / span
        tolerance = fps * 1e-6 / span  # each time is rounded to 0.5 us: the span to 1 us
        for decimals in range(7):
            if abs(round(fps, decimals) - fps) <= tolerance:
                return round(fps, decimals)
        return round(fps, 6)

    @property
    def angle_columns(self) -> np.ndarray:
        """``[D]`` bool: which DOF columns are angles (revolute, rad); the others are root
        translations (mm)."""
        return np.array([d.kind != "prismatic" for d in SKELETONS[self.config.body.kind].dofs], dtype=bool)

    def model(self) -> BodyModel:
        """The run's BodyModel in float64 (for exact exports)."""
        return BodyModel(self.subject, self.config.body.kind, "fused").to(torch.float64)


class Poses(NamedTuple):
    """The rows of a ``poses.csv``, in file order."""

    dof_names: list[str]
    frames: np.ndarray
    """``[T]`` frame numbers (int)."""
    time_s: np.ndarray
    """``[T]`` seconds."""
    q: np.ndarray
    """``[T, D]`` configurations (rad; root translation mm), float64."""
    confidence: np.ndarray
    """``[T]`` in [0, 1]."""
    state: list[str]
    """T states (``init``, ``tracking``, ``missing``)."""


def read_poses(path) -> Poses:
    """Read a run's ``poses.csv``.

    Raises:
        ExportError: the file is missing, has another header, a short line or a non-number.
    """
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: missing (is this a torchmocap output folder?)")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:2] != ["frame", "time_s"] or "confidence" not in rows[0] or "state" not in rows[0]:
        raise ExportError(f"{path}: expected the header frame,time_s,<dof names>,confidence,state")
    header = rows[0]
    ci, si = header.index("confidence"), header.index("state")
    dofs = header[2:ci]
    frames, times, q, conf, state = [], [], [], [], []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise ExportError(f"{path}: line {line} has {len(row)} fields, the header {len(header)}")
        try:
            frames.append(int(row[0]))
            times.append(float(row[1]))
            q.append([float(v) if v else np.nan for v in row[2:ci]])  # empty: no estimate
            conf.append(float(row[ci]))
        except ValueError:
            raise ExportError(f"{path}: line {line} is not a number where one is expected") from None
        state.append(row[si])
    if not frames:
        raise ExportError(f"{path}: no frames")
    return Poses(dofs, np.asarray(frames), np.asarray(times),
                 np.asarray(q, dtype=np.float64).reshape(len(frames), -1), np.asarray(conf), state)


def read_joints(path, frames: np.ndarray, names: list[str]) -> np.ndarray:
    """``[T, K, 3]`` key points (mm, left camera frame) of a run's ``joints.csv`` on ``frames
    [T]`` (frame numbers) for the K ``names``; NaN where a frame or joint has no row. Rows of
    other frames or joints are ignored.

    Raises:
        ExportError: the file is missing, has another header or a malformed line.
    """
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: missing (is this a torchmocap output folder?)")
    row_of = {int(f): i for i, f in enumerate(frames)}
    col = {n: j for j, n in enumerate(names)}
    out = np.full((len(frames), len(names), 3), np.nan)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or not {"frame", "joint", "x_mm", "y_mm", "z_mm"} <= set(reader.fieldnames):
            raise ExportError(f"{path}: expected the header frame,joint,x_mm,y_mm,z_mm")
        for line, row in enumerate(reader, start=2):
            try:
                i, j = row_of.get(int(row["frame"])), col.get(row["joint"])
                if i is not None and j is not None:
                    out[i, j] = [float(row[k]) if row[k] else np.nan for k in ("x_mm", "y_mm", "z_mm")]
            except (TypeError, ValueError):
                raise ExportError(f"{path}: line {line} is malformed") from None
    return out


def read_truth_poses(seq) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(dof names, frames [T], q [T, D])`` of a sequence's ``SEQ/truth/poses.csv``
    (docs/formats.md §1.6: ``frame``, an optional ``time_s``, then DOF columns; empty: NaN).

    Raises:
        ExportError: the file is missing, empty, has no ``frame`` column first, or a field that
            is not a number.
    """
    path = Path(seq) / "truth" / "poses.csv"
    if not path.is_file():
        raise ExportError(f"{path}: no truth poses (SEQ/truth/poses.csv)")
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r]
    if not rows or rows[0][0] != "frame":
        raise ExportError(f"{path}: expected the header frame,[time_s,]<dof names>")
    skip = 2 if rows[0][1:2] == ["time_s"] else 1
    names = rows[0][skip:]
    frames, q = [], []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(rows[0]):
            raise ExportError(f"{path}: line {line} has {len(row)} fields, the header {len(rows[0])}")
        try:
            frames.append(int(row[0]))
            q.append([float(v) if v.strip() else np.nan for v in row[skip:]])
        except ValueError:
            raise ExportError(f"{path}: line {line} is not a number where one is expected") from None
    if not frames:
        raise ExportError(f"{path}: no frames")
    return names, np.asarray(frames), np.asarray(q, dtype=np.float64).reshape(len(frames), len(names))


def measured_subject(names: list[str], joints: np.ndarray) -> SubjectMeasurements:
    """SubjectMeasurements with the bone lengths measured from joint positions ``joints
    [T, K, 3]`` (mm; median over frames) of the key points ``names``; the other measurements
    keep their defaults."""
    idx = {n: i for i, n in enumerate(names)}

    def length(a, b):
        if a not in idx or b not in idx:
            return None
        d = np.linalg.norm(joints[:, idx[a]] - joints[:, idx[b]], axis=-1)
        d = d[np.isfinite(d)]
        return float(np.median(d)) if len(d) else None

    values = {
        "shoulder_width": length("left_shoulder", "right_shoulder"),
        "torso_length": length("pelvis", "neck"),
        "neck_to_head": length("neck", "head"),
        "upper_arm_length": length("left_shoulder", "left_elbow"),
        "forearm_length": length("left_elbow", "left_wrist"),
        "hand_length": length("left_wrist", "left_hand"),
        "hip_width": length("left_hip", "right_hip"),
        "thigh_length": length("left_hip", "left_knee"),
        "shin_length": length("left_knee", "left_ankle"),
    }
    known = {f.name for f in fields(SubjectMeasurements)}
    return SubjectMeasurements(**{k: v for k, v in values.items() if v is not None and v > 0 and k in known})


def subject_candidates(folder, subject_path=None) -> list[tuple[Path, str]]:
    """``[(path, what it is), ...]``: where the subject's measurements of the run ``folder`` may
    be, in the order they are tried (see the module docstring)."""
    folder = Path(folder)
    candidates = []
    if subject_path is not None:
        candidates.append((Path(subject_path), "--subject"))
    candidates.append((folder / "subject.yaml", "the run's own"))
    if seq := run_sequence(folder):
        candidates.append((Path(seq) / "subject.yaml", "the sequence's, named in summary.json"))
    return candidates


def run_sequence(folder) -> str | None:
    """The sequence that a run folder's ``summary.json`` names (as written: relative to where the
    run was made), or None without a readable one."""
    try:
        sequence = json.loads((Path(folder) / "summary.json").read_text()).get("sequence")
    except (OSError, ValueError, AttributeError):  # no file, not JSON, not an object
        return None
    return sequence if isinstance(sequence, str) and sequence else None


def load_run(folder, subject_path=None) -> Run:
    """Read a run folder (see the module docstring).

    Raises:
        ExportError: a missing or malformed file, or DOF columns that do not match the run's
            body model.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ExportError(f"{folder}: no such run folder")
    cfg_path = folder / "config.yaml"
    try:
        cfg = load_config(cfg_path) if cfg_path.is_file() else load_config(None)
    except ConfigError as exc:
        raise ExportError(str(exc)) from None
    poses = read_poses(folder / "poses.csv")

    spec = SKELETONS[cfg.body.kind]
    want = [d.name for d in spec.dofs]
    if poses.dof_names != want:
        raise ExportError(f"{folder / 'poses.csv'}: DOF columns {','.join(poses.dof_names)} do not match the body "
                          f"model '{cfg.body.kind}' of {cfg_path} ({','.join(want)})")
    joint_names = [k.name for k in spec.keypoints]
    joints = read_joints(folder / "joints.csv", poses.frames, joint_names)
    subject, source = None, None
    candidates = subject_candidates(folder, subject_path)
    for i, (path, what) in enumerate(candidates):
        if path.is_file():
            try:
                subject, source = load_subject(path), f"{path} ({what})"
            except SubjectError as exc:
                raise ExportError(str(exc)) from None
            break
        if i == 0 and subject_path is not None:
            raise ExportError(f"{path}: subject file not found (--subject)")
    if subject is None:
        subject = measured_subject(joint_names, joints)
        source = ("bone lengths measured from joints.csv, the rest defaults (no "
                  + ", no ".join(str(p) for p, _ in candidates) + ")")
    return Run(folder, poses.frames, poses.time_s, poses.dof_names, poses.q, poses.confidence, poses.state,
               joint_names, joints, cfg, subject, source)
