"""BVH export: the run's joint angles on the run's skeleton (docs/formats.md §5.1,
docs/conventions.md §8).

Skeleton (from the body model's tables): the root joint ``pelvis`` has 6 channels (Xposition
Yposition Zposition, then its rotations); every segment of the model is a joint named after the
key point at its origin (neck, left_shoulder, left_elbow, ...; legs: left_hip, left_knee); key
points further along a link become children without motion (left_wrist, with three zero
rotation channels) and End Sites (``neck``'s End Site is the head centre, ``left_wrist``'s the
hand centre, ``left_knee``'s the ankle). :func:`bvh_joint_map` gives the key point -> BVH joint
name table. Each joint's Euler channel order is its DOF chain mapped to the output axes (root:
Yrotation Xrotation Zrotation = yaw, pitch, roll; shoulders: Xrotation Zrotation Yrotation =
flexion, abduction, rotation), so the channel values are the DOF angles themselves (degrees,
signs by axis direction); the local rotations are computed from the model's link poses
(``R_parent^T R_child``) and decomposed, so the file is exact for any chain. The rest pose (all
channels zero) is the model's zero configuration: upright, arms hanging. Frame: Y up
(:data:`torchmocap.outputs.frames.W_OUT_CAMERA`), mm unless ``units`` says otherwise.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchmocap.geometry.rotations import continuous_euler
from torchmocap.outputs.errors import ExportError
from torchmocap.outputs.frames import UNIT_SCALE, W_OUT_CAMERA
from torchmocap.outputs.reader import Run

__all__ = ["write_bvh", "bvh_joint_map"]


def _forward(run: Run, model=None):
    """(link rotations [T, L, 3, 3], link origins [T, L, 3] mm, key points [T, K, 3] mm) in the
    camera frame (float64), plus the model; warns when the key points differ from joints.csv."""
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
    with torch.no_grad():
        pose = model(torch.zeros(1, model.D, dtype=model.lower.dtype))
    nodes = _bvh_nodes(model, pose.link_poses[0, :, :3, :3].numpy(), pose.link_poses[0, :, :3, 3].numpy(),
                       pose.keypoints_mm[0].numpy())
    out = {}
    for n in nodes:
        if n.name in model.keypoint_names:
            out[n.name] = f"{nodes[n.parent].name}_EndSite" if n.kind == "end" else n.name
    return out


def _hierarchy(nodes: list[_Node], scale: float) -> list[str]:
    """The HIERARCHY section's lines (offsets in the output frame, times ``scale``)."""
    W = W_OUT_CAMERA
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
    return lines


def write_bvh(run: Run, path, units: str = "mm", fps: float | None = None) -> Path:
    """Write the run's motion as BVH (see the module docstring); ``units`` one of
    :data:`~torchmocap.outputs.frames.UNIT_SCALE`, ``fps`` default the run's. Returns the path."""
    if units not in UNIT_SCALE:
        raise ExportError(f"--units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    scale = UNIT_SCALE[units]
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

    lines = _hierarchy(nodes, scale)
    rate = float(fps) if fps else run.fps
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / rate:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
