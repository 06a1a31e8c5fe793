"""Export a finished run: BVH (joint angles on our skeleton), TRC (OpenSim markers), wide CSV,
JSON, and pictures.

    python -m torchmocap.outputs.export OUT --format bvh|trc|csv|json|plots [--output FILE] [--truth SEQ]

OUT is the tracker's output folder: ``poses.csv`` (frame,time_s,<dof names>,confidence,state),
``joints.csv`` (frame,joint,x_mm,y_mm,z_mm; left camera frame) and ``config.yaml`` (the body
model). The subject's measurements come from ``--subject``, else ``OUT/subject.yaml``, else the
``subject.yaml`` of the sequence named in ``OUT/summary.json``, else they are measured from
``joints.csv`` (bone lengths are constant in a run); every export checks that the model
reproduces ``joints.csv`` and warns when it does not.

Coordinate frames:

* BVH and TRC use a Y-up frame (what Blender's BVH importer and OpenSim expect): the left camera
  frame turned 180 degrees about its x axis, ``(x, y, z)_out = (x, -y, -z)_camera``: x to the
  camera's right, y up, z from the scene toward the camera. A person facing the camera faces +z.
* CSV and JSON keep the left camera frame of ``joints.csv`` (x right, y down, z forward).
* Units: mm everywhere (BVH: ``--units cm`` or ``m`` to scale; import a mm BVH into Blender
  with Scale 0.001 to get metres).

BVH skeleton (from the body model's tables): the root joint ``pelvis`` has 6 channels
(Xposition Yposition Zposition, then its rotations); every segment of the model is a joint
named after the key point at its origin (neck, left_shoulder, left_elbow, ...; legs: left_hip,
left_knee); key points further along a link become children without motion (left_wrist, with
three zero rotation channels) and End Sites (``neck``'s End Site is the head centre,
``left_wrist``'s the hand centre, ``left_knee``'s the ankle). :func:`bvh_joint_map` gives the
key point -> BVH joint name table. Each joint's Euler channel order is its DOF chain mapped to
the output axes (root: Yrotation Xrotation Zrotation = yaw, pitch, roll; shoulders: Xrotation
Zrotation Yrotation = flexion, abduction, rotation), so the channel values are the DOF angles
themselves (degrees, signs by axis direction); the local rotations are computed from the
model's link poses (``R_parent^T R_child``) and decomposed, so the file is exact for any chain.
The rest pose (all channels zero) is the model's zero configuration: upright, arms hanging.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import warnings
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

__all__ = ["ExportError", "Run", "load_run", "write_bvh", "write_trc", "write_wide_csv", "write_json",
           "read_trc", "bvh_joint_map", "euler_from_matrix", "continuous_euler", "main", "W_OUT_CAMERA"]

W_OUT_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Rotation from the left camera frame (y down, z forward) to the Y-up export frame of BVH/TRC."""

_UNIT_SCALE = {"mm": 1.0, "cm": 0.1, "m": 0.001}


class ExportError(ValueError):
    """A run folder is incomplete or malformed; the message names the file and the problem."""


# ---------------------------------------------------------------------------------------------
# Reading a run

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
            they came from (a path, or "measured from joints.csv").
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
        """Frames per second over the whole run's time span (30 when there is one frame); the
        span, not one rounded time step, keeps the rate exact to the written 1 us precision."""
        if len(self.time_s) < 2:
            return 30.0
        steps = np.diff(self.frames)
        span = float(self.time_s[-1] - self.time_s[0])
        return round(float(np.sum(steps)) / span, 6) if span > 0 else 30.0  # times are written to 1 us

    def model(self):
        """The run's BodyModel in float64 (for exact exports)."""
        import torch

        from torchmocap.body import BodyModel

        return BodyModel(self.subject, self.config.body.kind, "fused").to(torch.float64)


def _read_poses(path: Path):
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
            q.append([float(v) for v in row[2:ci]])
            conf.append(float(row[ci]))
        except ValueError:
            raise ExportError(f"{path}: line {line} is not a number where one is expected") from None
        state.append(row[si])
    if not frames:
        raise ExportError(f"{path}: no frames")
    return dofs, np.asarray(frames), np.asarray(times), np.asarray(q, dtype=np.float64).reshape(len(frames), -1), \
        np.asarray(conf), state


def _read_joints(path: Path, frames: np.ndarray, names: list[str]) -> np.ndarray:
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
                    out[i, j] = (float(row["x_mm"]), float(row["y_mm"]), float(row["z_mm"]))
            except (TypeError, ValueError):
                raise ExportError(f"{path}: line {line} is malformed") from None
    return out


def _measured_subject(names: list[str], joints: np.ndarray):
    """SubjectMeasurements with the bone lengths measured from joint positions (median over
    frames); the other measurements keep their defaults."""
    from torchmocap.body import SubjectMeasurements

    idx = {n: i for i, n in enumerate(names)}

    def length(a, b, half=False):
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


def load_run(folder, subject_path=None) -> Run:
    """Read a run folder (see the module docstring).

    Raises:
        ExportError: a missing or malformed file, or DOF columns that do not match the run's
            body model.
    """
    from torchmocap.body import SubjectError, load_subject
    from torchmocap.body.skeleton import SKELETONS
    from torchmocap.tracking.config import ConfigError, load_config

    folder = Path(folder)
    if not folder.is_dir():
        raise ExportError(f"{folder}: no such run folder")
    cfg_path = folder / "config.yaml"
    try:
        cfg = load_config(cfg_path) if cfg_path.is_file() else load_config(None)
    except ConfigError as exc:
        raise ExportError(str(exc)) from None
    dofs, frames, times, q, conf, state = _read_poses(folder / "poses.csv")

    spec = SKELETONS[cfg.body.kind]
    want = [d.name for d in spec.dofs]
    if dofs != want:
        raise ExportError(f"{folder / 'poses.csv'}: DOF columns {','.join(dofs)} do not match the body model "
                          f"'{cfg.body.kind}' of {cfg_path} ({','.join(want)})")
    joint_names = [k.name for k in spec.keypoints]
    joints = _read_joints(folder / "joints.csv", frames, joint_names)
    candidates = []
    if subject_path is not None:
        candidates.append(Path(subject_path))
    candidates.append(folder / "subject.yaml")
    summary = folder / "summary.json"
    if summary.is_file():
        try:
            seq = json.loads(summary.read_text()).get("sequence")
            if seq:
                candidates.append(Path(seq) / "subject.yaml")
        except (json.JSONDecodeError, AttributeError):
            pass
    subject, source = None, "measured from joints.csv"
    for i, path in enumerate(candidates):
        if path.is_file():
            try:
                subject, source = load_subject(path), str(path)
            except SubjectError as exc:
                raise ExportError(str(exc)) from None
            break
        if i == 0 and subject_path is not None:
            raise ExportError(f"{path}: subject file not found")
    if subject is None:
        subject = _measured_subject(joint_names, joints)
    return Run(folder, frames, times, dofs, q, conf, state, joint_names, joints, cfg, subject, source)


def _forward(run: Run, model=None):
    """(link rotations [T, L, 3, 3], link origins [T, L, 3], key points [T, K, 3]) in the camera
    frame (float64), plus the model; warns when the key points differ from joints.csv."""
    import torch

    model = model or run.model()
    with torch.no_grad():
        pose = model(torch.as_tensor(run.q, dtype=torch.float64))
    R = pose.link_poses[..., :3, :3].numpy()
    t = pose.link_poses[..., :3, 3].numpy()
    kp = pose.keypoints_mm.numpy()
    err = np.abs(kp - run.joints_mm)
    worst = float(np.nanmax(err)) if np.isfinite(err).any() else 0.0
    if worst > 1.0:
        warnings.warn(f"{run.folder}: the body model with the subject {run.subject_source} is up to {worst:.1f} mm "
                      f"away from joints.csv: give the run's subject.yaml with --subject", stacklevel=3)
    return R, t, kp, model


# ---------------------------------------------------------------------------------------------
# Euler angles

def euler_from_matrix(R: np.ndarray, axes: str) -> np.ndarray:
    """Angles ``[..., 3]`` (rad) with ``R = R_a0(x0) @ R_a1(x1) @ R_a2(x2)`` for a Tait-Bryan
    order ``axes`` such as ``"ZXY"`` (the product order of BVH channels; column vectors).

    At gimbal lock (middle angle +-90 degrees) the last angle is set to 0.
    """
    i, j, k = ("XYZ".index(a) for a in axes.upper())
    if len({i, j, k}) != 3:
        raise ValueError(f"euler_from_matrix: {axes!r} is not a Tait-Bryan order")
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    R = np.asarray(R, dtype=np.float64)
    sb = np.clip(sign * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    lock = np.abs(sb) > 1.0 - 1e-12
    if np.any(lock):  # x0 and x2 rotate about the same axis: put it all into x0
        a_lock = np.arctan2(sign * R[..., k, j], R[..., j, j])
        a = np.where(lock, a_lock, a)
        c = np.where(lock, 0.0, c)
    return np.stack((a, b, c), axis=-1)


def continuous_euler(R: np.ndarray, axes: str) -> np.ndarray:
    """Euler angles ``[T, 3]`` (rad) of rotations ``R [T, 3, 3]`` that change continuously over
    time: every rotation has two Tait-Bryan solutions, ``(a, b, c)`` and
    ``(a + pi, pi - b, c + pi)``; each frame takes the one nearest to the previous frame (angles
    free to leave [-pi, pi]), the first frame the one with the middle angle in [-pi/2, pi/2]."""
    first = euler_from_matrix(R, axes)
    second = first + np.array([np.pi, 0.0, np.pi])
    second[:, 1] = np.pi - first[:, 1]
    out = np.empty_like(first)
    prev = first[0]
    for t in range(len(first)):
        best, best_d = None, np.inf
        for cand in (first[t], second[t]):
            cand = prev + (cand - prev + np.pi) % (2 * np.pi) - np.pi  # nearest 2 pi copy
            d = float(np.abs(cand - prev).sum())
            if d < best_d:
                best, best_d = cand, d
        out[t] = prev = best
    return out


# ---------------------------------------------------------------------------------------------
# BVH

@dataclass
class _Node:
    name: str
    parent: int
    rest_mm: np.ndarray  # rest position, camera frame
    kind: str  # root, joint, fixed, end
    link: int  # link index (root/joint: its own link; fixed/end: the link it rides on)
    order: str = "ZXY"


def _axis_letter(v: np.ndarray) -> str | None:
    k = int(np.argmax(np.abs(v)))
    return "XYZ"[k] if abs(v[k]) > 0.999 else None


def _channel_order(seg, C: np.ndarray) -> str:
    """Euler order of a segment: its rotation DOFs' axes in the output frame, in chain order,
    completed with the unused axes (ZXY order) when it has fewer than three."""
    letters = []
    for d in seg.dofs:
        if d.kind == "prismatic":
            continue
        letter = _axis_letter(C @ np.asarray(d.axis, dtype=np.float64))
        if letter is None or letter in letters:
            return "ZXY"
        letters.append(letter)
    for letter in "ZXY":
        if letter not in letters:
            letters.append(letter)
    return "".join(letters)


def _bvh_nodes(model, rest_R, rest_t, rest_kp) -> list[_Node]:
    """The BVH hierarchy of a model (depth-first order, parents first)."""
    spec = model.spec
    links = model.link_names
    kp_names = model.keypoint_names
    segment_of_link = {s.link: s for s in spec.segments}
    children: dict[str, list] = {s.link: [] for s in spec.segments}
    for s in spec.segments:
        if s.parent in children:
            children[s.parent].append(s)
    # name each segment after the key point at its origin
    seg_name, used = {}, set()
    for s in spec.segments:
        li = links.index(s.link)
        d = np.linalg.norm(rest_kp - rest_t[li], axis=-1)
        cand = [kp_names[k] for k in np.argsort(d) if d[k] < 1e-6 and kp_names[k] not in used]
        name = cand[0] if cand else s.link
        seg_name[s.link] = name
        used.add(name)
    nodes: list[_Node] = []

    def add_segment(s, parent: int):
        li = links.index(s.link)
        C = W_OUT_CAMERA @ rest_R[li]
        kind = "root" if parent < 0 else "joint"
        nodes.append(_Node(seg_name[s.link], parent, rest_t[li], kind, li, _channel_order(s, C)))
        me = len(nodes) - 1
        for child in children[s.link]:
            add_segment(child, me)
        # key points riding on this link, not at a segment origin: a chain outward
        extra = [k for k, kp in enumerate(spec.keypoints) if kp.link == s.link and kp_names[k] not in used]
        extra.sort(key=lambda k: float(np.linalg.norm(rest_kp[k] - rest_t[li])))
        prev = me
        for n, k in enumerate(extra):
            last = n == len(extra) - 1
            nodes.append(_Node(kp_names[k], prev, rest_kp[k], "end" if last else "fixed", li))
            prev = len(nodes) - 1
        if not extra and not children[s.link]:  # a leaf without key points: a short End Site
            tip = rest_t[li] + rest_R[li] @ np.array([0.0, 0.0, -50.0])
            nodes.append(_Node(f"{seg_name[s.link]}_tip", me, tip, "end", li))

    roots = [s for s in spec.segments if s.parent not in segment_of_link]
    if len(roots) != 1:
        raise ExportError(f"body model {model.kind}: expected one root segment, found {len(roots)}")
    add_segment(roots[0], -1)
    return nodes


def bvh_joint_map(model) -> dict[str, str]:
    """Key point name -> the name :func:`torchmocap.synth.bvh.parse_bvh` gives its BVH joint
    (End Sites are named ``<parent>_EndSite`` there), for the files :func:`write_bvh` writes."""
    import torch

    with torch.no_grad():
        pose = model(torch.zeros(1, model.D, dtype=model.lower.dtype))
    nodes = _bvh_nodes(model, pose.link_poses[0, :, :3, :3].numpy(), pose.link_poses[0, :, :3, 3].numpy(),
                       pose.keypoints_mm[0].numpy())
    out = {}
    for n in nodes:
        if n.name in model.keypoint_names:
            out[n.name] = f"{nodes[n.parent].name}_EndSite" if n.kind == "end" else n.name
    return out


def write_bvh(run: Run, path, units: str = "mm", fps: float | None = None) -> Path:
    """Write the run's motion as BVH (see the module docstring). Returns the path."""
    import torch

    if units not in _UNIT_SCALE:
        raise ExportError(f"--units must be one of {', '.join(_UNIT_SCALE)}, got {units!r}")
    scale = _UNIT_SCALE[units]
    R, t, _, model = _forward(run)
    with torch.no_grad():
        rest = model(torch.zeros(1, model.D, dtype=torch.float64))
    rest_R = rest.link_poses[0, :, :3, :3].numpy()
    rest_t = rest.link_poses[0, :, :3, 3].numpy()
    nodes = _bvh_nodes(model, rest_R, rest_t, rest.keypoints_mm[0].numpy())
    W = W_OUT_CAMERA
    # G_l = W R_l (W R_rest_l)^T: each link's rotation relative to its rest, in the output frame
    G = W @ R @ np.swapaxes(W @ rest_R, -1, -2)  # [T, L, 3, 3]
    T = R.shape[0]
    columns = []
    for n in nodes:
        if n.kind == "end":
            continue
        if n.kind == "fixed":
            columns.append(np.zeros((T, 3)))
            continue
        if n.kind == "root":
            local = G[:, n.link]
            columns.append((t[:, n.link] @ W.T) * scale)
        else:
            local = np.swapaxes(G[:, nodes[n.parent].link], -1, -2) @ G[:, n.link]
        columns.append(np.degrees(continuous_euler(local, n.order)))
    motion = np.concatenate(columns, axis=1)

    lines = ["HIERARCHY"]

    def emit(idx: int, depth: int):
        n = nodes[idx]
        pad = "\t" * depth
        off = (n.rest_mm - (nodes[n.parent].rest_mm if n.parent >= 0 else 0.0)) @ W.T * scale
        if n.parent < 0:
            off = np.zeros(3)  # the root's position channels hold its whole position
        if n.kind == "end":
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}",
                          f"{pad}}}"])
            return
        lines.append(f"{pad}{'ROOT' if n.kind == 'root' else 'JOINT'} {n.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        rot = " ".join(f"{a}rotation" for a in n.order)
        if n.kind == "root":
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot}")
        for k, c in enumerate(nodes):
            if c.parent == idx:
                emit(k, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    rate = float(fps) if fps else run.fps
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / rate:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------------------------
# TRC, CSV, JSON

def write_trc(run: Run, path, fps: float | None = None) -> Path:
    """OpenSim marker trajectories (TRC, PathFileType 4) of the key points, mm, Y-up frame."""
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


def write_wide_csv(run: Run, path) -> Path:
    """One row per frame: frame,time_s,confidence,state,<joint>_x_mm,<joint>_y_mm,<joint>_z_mm,...
    (left camera frame, mm)."""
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
    state, positions_mm: K x [x, y, z]}]}`` (left camera frame; null where absent)."""
    path = Path(path)
    doc = {
        "units": "mm",
        "frame_of_reference": "left camera: x right, y down, z forward (OpenCV)",
        "fps": run.fps,
        "joints": run.joint_names,
        "frames": [
            {"frame": int(run.frames[i]), "time_s": float(run.time_s[i]), "confidence": float(run.confidence[i]),
             "state": run.state[i],
             "positions_mm": [[None if not math.isfinite(v) else round(float(v), 3) for v in p]
                              for p in run.joints_mm[i]]}
            for i in range(len(run.frames))],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))
    return path


# ---------------------------------------------------------------------------------------------
# Command line

DEFAULT_NAMES = {"bvh": "motion.bvh", "trc": "joints.trc", "csv": "joints_wide.csv", "json": "joints.json",
                 "plots": "plots"}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.outputs.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", metavar="OUT", help="a finished run folder (python -m torchmocap.track --out OUT)")
    ap.add_argument("--format", required=True, choices=tuple(DEFAULT_NAMES))
    ap.add_argument("--output", default=None,
                    help="output file (plots: a folder); default OUT/" + ", OUT/".join(DEFAULT_NAMES.values()))
    ap.add_argument("--subject", default=None, help="subject.yaml of the run (default: see above)")
    ap.add_argument("--units", default="mm", choices=tuple(_UNIT_SCALE), help="BVH units (default mm)")
    ap.add_argument("--fps", type=float, default=None, help="frame rate (default: from poses.csv's time_s)")
    ap.add_argument("--truth", default=None, metavar="SEQ", help="plots: dashed truth from SEQ/truth/poses.csv")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        run = load_run(args.out, args.subject)
        target = Path(args.output) if args.output else Path(args.out) / DEFAULT_NAMES[args.format]
        if args.format == "bvh":
            write_bvh(run, target, args.units, args.fps)
            print(f"wrote {target}: {len(run.frames)} frames at {args.fps or run.fps:.3g} fps, units {args.units}, "
                  f"Y up (Blender: File > Import > Motion Capture (.bvh)"
                  + (", Scale 0.001 for metres)" if args.units == "mm" else ")"))
        elif args.format == "trc":
            write_trc(run, target, args.fps)
            print(f"wrote {target}: {len(run.joint_names)} markers x {len(run.frames)} frames, mm, Y up")
        elif args.format == "csv":
            write_wide_csv(run, target)
            print(f"wrote {target}: one row per frame, left camera frame, mm")
        elif args.format == "json":
            write_json(run, target)
            print(f"wrote {target}: left camera frame, mm")
        else:
            from torchmocap.viz.plots import write_plots

            for p in write_plots(run, target, truth_seq=args.truth, fps=args.fps):
                print(f"wrote {p}")
        print(f"subject: {run.subject_source}")
    except (ExportError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
