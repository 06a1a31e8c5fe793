"""Subject measurements + a skeleton table -> URDF text (lengths in mm, angles in rad).

Each segment becomes a chain of one-DOF joints; intermediate links are named
``<link>__<dof>``. The root segment (parent ``camera``) gets a fixed base rotation between its
translations and its rotations, so the rest pose faces the camera (``R_CAMERA_BODY``).
"""

from __future__ import annotations

import math
from xml.sax.saxutils import escape

from torchmocap.body.skeleton import R_CAMERA_BODY, SkeletonSpec
from torchmocap.body.subject import SubjectMeasurements

__all__ = ["ROOT_LINK", "build_urdf", "rpy_from_matrix"]

ROOT_LINK = "camera"


def rpy_from_matrix(R) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a 3x3 rotation (nested tuples)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2][0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2][1], R[2][2])
        yaw = math.atan2(R[1][0], R[0][0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-R[0][1], R[1][1])
    return roll, pitch, yaw


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def build_urdf(spec: SkeletonSpec, subject: SubjectMeasurements) -> str:
    """URDF text of ``spec`` for ``subject``; joints appear in table order."""
    links = [ROOT_LINK]
    joints = []
    for seg in spec.segments:
        parent = seg.parent
        xyz = seg.origin(subject)
        if seg.parent == ROOT_LINK:
            translations = [d for d in seg.dofs if d.kind == "prismatic"]
            rotations = [d for d in seg.dofs if d.kind != "prismatic"]
            ordered = translations + [None] + rotations  # None marks the fixed base rotation
        else:
            ordered = list(seg.dofs)
        for i, dof in enumerate(ordered):
            last = i == len(ordered) - 1
            child = seg.link if last else f"{seg.link}__{dof.name if dof else 'base'}"
            links.append(child)
            if dof is None:
                joints.append(
                    f'<joint name="{seg.link}__base_rotation" type="fixed"><parent link="{parent}"/>'
                    f'<child link="{child}"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy_from_matrix(R_CAMERA_BODY))}"/></joint>')
            else:
                joints.append(
                    f'<joint name="{escape(dof.name)}" type="{dof.kind}"><parent link="{parent}"/>'
                    f'<child link="{child}"/><origin xyz="{_fmt(xyz)}" rpy="0 0 0"/>'
                    f'<axis xyz="{_fmt(dof.axis)}"/>'
                    f'<limit lower="{dof.lower:.9g}" upper="{dof.upper:.9g}" effort="1" velocity="1"/></joint>')
            parent, xyz = child, (0.0, 0.0, 0.0)
    body = "\n".join([f'<link name="{escape(n)}"/>' for n in links] + joints)
    return f'<?xml version="1.0"?>\n<robot name="torchmocap_{spec.name}">\n{body}\n</robot>\n'
