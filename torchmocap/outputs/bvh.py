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

What is ours and what is a package's: the file is serialised by the maintained ``pybvh``
package (its ``Bvh`` of nodes, root positions and per-joint Euler angles in each joint's own
channel order, written as given). Ours is what no BVH package has: the hierarchy built from the
body model (names, offsets from the subject, channel orders from the DOF axes) and the
rotations, decomposed per frame into Euler angles that stay continuous through +-180 degrees
(:func:`torchmocap.geometry.rotations.continuous_euler`) so that each channel is the DOF angle
itself. (bvhio writes from quaternions, decomposing each frame on its own, so a turn past 180
degrees would jump by 360 and the channels would no longer be the DOF angles.)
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

__all__ = ["write_bvh", "bvh_joint_map", "check_model", "filled_dofs"]


def filled_dofs(q: np.ndarray) -> tuple[np.ndarray, int]:
    """``(q [T, D], filled)``: the DOFs with the rows that have no estimate (any non-finite
    value: ``searching``, ``missing``) filled, as BVH has no missing frames: interpolated
    linearly between the nearest rows with one before and after, held before the first and
    after the last; ``filled`` is how many rows were.

    Raises:
        ExportError: no row has an estimate.
    """
    q = np.asarray(q, dtype=np.float64)
    valid = np.isfinite(q).all(axis=1)
    if not valid.any():
        raise ExportError("no frame of the run has an estimate (every frame searching or missing): nothing to export")
    rows = np.arange(len(q))
    prev = np.maximum.accumulate(np.where(valid, rows, -1))  # the last valid row at or before each row
    nxt = np.minimum.accumulate(np.where(valid, rows, len(q))[::-1])[::-1]  # the first at or after
    prev = np.where(prev < 0, nxt, prev)
    nxt = np.where(nxt >= len(q), prev, nxt)
    w = np.where(nxt > prev, (rows - prev) / np.maximum(nxt - prev, 1), 0.0)[:, None]
    return (1 - w) * q[prev] + w * q[nxt], int((~valid).sum())


def _forward(run: Run, model=None):
    """(link rotations [T, L, 3, 3], link origins [T, L, 3] mm, key points [T, K, 3] mm) in the
    camera frame (float64), plus the model; rows without an estimate filled (:func:`filled_dofs`)."""
    model = model or run.model()
    with torch.no_grad():
        pose = model(torch.as_tensor(filled_dofs(run.q)[0], dtype=torch.float64))
    R = pose.link_poses[..., :3, :3].numpy()
    t = pose.link_poses[..., :3, 3].numpy()
    return R, t, pose.keypoints_mm.numpy(), model


def check_model(run: Run, model=None, keypoints_mm: np.ndarray | None = None) -> float:
    """The largest distance (mm) between the key points of the run's body model (with its
    subject) on its DOFs (``keypoints_mm [T, K, 3]`` when already computed) and joints.csv;
    warns when it is over 1 mm (the wrong subject)."""
    kp = keypoints_mm if keypoints_mm is not None else _forward(run, model)[2]
    err = np.abs(kp - run.joints_mm)
    worst = float(np.nanmax(err)) if np.isfinite(err).any() else 0.0
    if worst > 1.0:
        warnings.warn(f"{run.folder}: the body model with the subject {run.subject_source} is up to {worst:.1f} mm "
                      f"away from joints.csv: give the run's subject.yaml with --subject", stacklevel=3)
    return worst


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


def _pybvh_nodes(nodes: list[_Node], scale: float) -> list:
    """The hierarchy as pybvh nodes (same depth-first order; offsets in the output frame, times
    ``scale``; the root's offset is zero, its position channels hold its whole position)."""
    import pybvh.bvhnode as bn  # pybvh (the BVH serialisation) takes ~0.2 s to import: only on export

    W = W_OUT_CAMERA
    out: list = []
    for n in nodes:
        off = (n.rest_mm - nodes[n.parent].rest_mm) @ W.T * scale if n.parent >= 0 else np.zeros(3)
        parent = out[n.parent] if n.parent >= 0 else None
        if n.kind == "root":
            node = bn.BvhRoot(n.name, off, pos_channels="XYZ", rot_channels=n.order)
        elif n.kind == "end":
            node = bn.BvhEndSite(f"{nodes[n.parent].name}_EndSite", off, parent)
        else:
            node = bn.BvhJoint(n.name, off, rot_channels=n.order, parent=parent)
        if parent is not None:
            parent.children = parent.children + [node]
        out.append(node)
    return out


def write_bvh(run: Run, path, units: str = "mm", fps: float | None = None, check: bool = True) -> Path:
    """Write the run's motion as BVH (see the module docstring); ``units`` one of
    :data:`~torchmocap.outputs.frames.UNIT_SCALE`, ``fps`` default the run's; ``check``: warn
    (:func:`check_model`) when the model does not reproduce the run's key points (off for a
    smoothed run, whose DOFs and key points are filtered apart; check the raw run instead).
    Returns the path."""
    if units not in UNIT_SCALE:
        raise ExportError(f"--units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    scale = UNIT_SCALE[units]
    R, t, kp, model = _forward(run)
    if check:
        check_model(run, model, kp)
    with torch.no_grad():
        rest = model(torch.zeros(1, model.D, dtype=torch.float64))
    rest_R = rest.link_poses[0, :, :3, :3].numpy()
    rest_t = rest.link_poses[0, :, :3, 3].numpy()
    nodes = _bvh_nodes(model, rest_R, rest_t, rest.keypoints_mm[0].numpy())
    W = W_OUT_CAMERA
    # G_l = W R_l (W R_rest_l)^T: each link's rotation relative to its rest, in the output frame
    G = W @ R @ np.swapaxes(W @ rest_R, -1, -2)  # [T, L, 3, 3]
    T = R.shape[0]
    angles = []  # per joint (not End Sites), [T, 3] rad in its channel order
    for n in nodes:
        if n.kind == "end":
            continue
        if n.kind == "fixed":
            angles.append(np.zeros((T, 3)))
        elif n.kind == "root":
            angles.append(continuous_euler(G[:, n.link], n.order))
        else:
            local = np.swapaxes(G[:, nodes[n.parent].link], -1, -2) @ G[:, n.link]
            angles.append(continuous_euler(local, n.order))
    import pybvh  # as above: only on export

    rate = float(fps) if fps else run.fps
    bvh = pybvh.Bvh(_pybvh_nodes(nodes, scale), root_pos=(t[:, nodes[0].link] @ W.T) * scale,
                    joint_angles=np.stack(angles, axis=1), frame_time=1.0 / rate, world_up="+y",
                    warn_on_disagreement=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pybvh.write_bvh_file(bvh, path)
    return path
