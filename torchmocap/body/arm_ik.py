"""Closed-form inverse kinematics of an arm: put its hand on a 3D point, changing it least.

The arm of ``body.skeleton`` is a 3-DOF shoulder (flexion about -y, abduction about +-x,
rotation about +-z, applied in that order in the torso's frame; the sign is +1 for the left
arm, -1 for the right) and an elbow (about -y of the upper arm). The hand sits ``upper_mm``
below the shoulder along the upper arm, then ``lower_mm`` (forearm and hand) along the forearm.

The elbow angle follows from the shoulder-to-target distance alone (law of cosines). The
shoulder rotations that then put the hand on the target are a one-parameter family (the swivel
about the shoulder-target axis); :func:`arm_to_point` takes the one nearest to the arm's
current rotation (the smallest rotation taking the current hand direction onto the target's),
so a particle keeps its own swivel. Everything is batched over leading axes; float32 or
float64.
"""

from __future__ import annotations

import math

import torch

from torchmocap.geometry.rotations import axis_rotation

__all__ = ["shoulder_rotation", "shoulder_angles", "minimal_rotation", "hand_in_shoulder_frame", "arm_to_point"]


def shoulder_rotation(flex: torch.Tensor, abd: torch.Tensor, rot: torch.Tensor, sign: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` R_torso_upperarm = Ry(-flex) Rx(sign abd) Rz(sign rot)."""
    return axis_rotation(1, -flex) @ axis_rotation(0, sign * abd) @ axis_rotation(2, sign * rot)


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def shoulder_angles(R: torch.Tensor, sign: torch.Tensor, near: torch.Tensor) -> torch.Tensor:
    """``[..., 3]`` (flex, abd, rot) with ``shoulder_rotation(...) == R [..., 3, 3]``: of the two
    Y-X-Z decompositions, the one nearest ``near [..., 3]`` (angles wrapped to within pi of it).

    Not the one within the joint limits: when the nearest is outside them, the other is a
    different arm configuration altogether, and the nearest clamped to the limits was measured
    the better proposal (acceptance scenes, cmu_002_05's overhead swings)."""
    beta = torch.asin((-R[..., 1, 2]).clamp(-1.0, 1.0))
    alpha = torch.atan2(R[..., 0, 2], R[..., 2, 2])
    gamma = torch.atan2(R[..., 1, 0], R[..., 1, 1])
    first = torch.stack((-alpha, sign * beta, sign * gamma), -1)
    second = torch.stack((-(alpha + math.pi), sign * (math.pi - beta), sign * (gamma + math.pi)), -1)
    first = near + _wrap(first - near)
    second = near + _wrap(second - near)
    pick_second = (second - near).abs().sum(-1, keepdim=True) < (first - near).abs().sum(-1, keepdim=True)
    return torch.where(pick_second, second, first)


def minimal_rotation(u: torch.Tensor, v: torch.Tensor, axis_if_opposite: torch.Tensor | None = None) -> torch.Tensor:
    """``[..., 3, 3]`` the smallest rotation taking direction ``u [..., 3]`` onto ``v [..., 3]``
    (Rodrigues: I + K + K^2 / (1 + cos) with K the cross product matrix of u x v).

    Within ~2.6 deg of opposite directions (cos < -0.999) that form is unstable and the axis
    ill-defined: a half turn about ``axis_if_opposite [..., 3]`` (a unit vector perpendicular to
    ``u``) if given, else the identity. A zero ``u`` or ``v`` gives the identity."""
    u = u / torch.linalg.norm(u, dim=-1, keepdim=True).clamp(min=1e-9)
    v = v / torch.linalg.norm(v, dim=-1, keepdim=True).clamp(min=1e-9)
    axis = torch.cross(u, v, dim=-1)
    c = (u * v).sum(-1)[..., None, None]
    zero = torch.zeros_like(axis[..., 0])
    K = torch.stack((torch.stack((zero, -axis[..., 2], axis[..., 1]), -1),
                     torch.stack((axis[..., 2], zero, -axis[..., 0]), -1),
                     torch.stack((-axis[..., 1], axis[..., 0], zero), -1)), -2)
    eye = torch.eye(3, dtype=u.dtype, device=u.device).expand_as(K)
    R = eye + K + K @ K / (1.0 + c).clamp(min=1e-6)
    if axis_if_opposite is None:
        fallback = eye
    else:
        a = axis_if_opposite / torch.linalg.norm(axis_if_opposite, dim=-1, keepdim=True).clamp(min=1e-9)
        fallback = 2.0 * a[..., :, None] * a[..., None, :] - eye  # a half turn about a
    opposite = c < -0.999
    R = torch.where(opposite, fallback, R)
    zero_input = (u.abs().sum(-1) == 0) | (v.abs().sum(-1) == 0)
    return torch.where(zero_input[..., None, None], eye, R)


def hand_in_shoulder_frame(elbow: torch.Tensor, upper_mm: float, lower_mm: float) -> torch.Tensor:
    """``[..., 3]`` the hand relative to the shoulder in the upper arm's frame, for an elbow
    angle ``elbow [...]`` (rad; the forearm turned by Ry(-elbow))."""
    return torch.stack((lower_mm * torch.sin(elbow), torch.zeros_like(elbow),
                        -upper_mm - lower_mm * torch.cos(elbow)), -1)


def arm_to_point(R_world_torso: torch.Tensor, shoulder_mm: torch.Tensor, target_mm: torch.Tensor,
                 arm_q: torch.Tensor, sign: torch.Tensor, upper_mm: float, lower_mm: float,
                 elbow_max: float = math.pi, reach_margin_mm: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """The arm angles that put the hand on ``target_mm``, changing the shoulder's rotation least.

    Args:
        R_world_torso: ``[..., 3, 3]`` the torso's (shoulder's parent's) rotation.
        shoulder_mm: ``[..., 3]`` the shoulder joint (world frame, mm).
        target_mm: ``[..., 3]`` where the hand should be (world frame, mm).
        arm_q: ``[..., 4]`` the current (flex, abd, rot, elbow) (rad).
        sign: ``[...]`` +1 left arm, -1 right arm.
        upper_mm, lower_mm: shoulder to elbow, elbow to hand.
        elbow_max: the elbow's upper limit (a target nearer the shoulder than it allows is
            pointed at with the elbow at its limit).
        reach_margin_mm: a target up to this much beyond the arm's length still counts as
            reachable (the straight arm points at it).
    Returns:
        ``(arm_q [..., 4], reachable [...] bool)``: the new angles (not clamped to the
        shoulder's limits) and whether the target lies within the arm's length plus
        ``reach_margin_mm``.
    """
    p = (R_world_torso.transpose(-1, -2) @ (target_mm - shoulder_mm)[..., None])[..., 0]  # torso frame
    d = torch.linalg.norm(p, dim=-1)
    cos_elbow = (d ** 2 - upper_mm ** 2 - lower_mm ** 2) / (2 * upper_mm * lower_mm)
    elbow = torch.acos(cos_elbow.clamp(-1.0, 1.0)).clamp(max=elbow_max)
    R_now = shoulder_rotation(arm_q[..., 0], arm_q[..., 1], arm_q[..., 2], sign)
    hand_now = (R_now @ hand_in_shoulder_frame(elbow, upper_mm, lower_mm)[..., None])[..., 0]
    # the upper arm's y axis is perpendicular to the hand's direction (the elbow bends about it)
    R_new = minimal_rotation(hand_now, p, axis_if_opposite=R_now[..., :, 1]) @ R_now
    angles = shoulder_angles(R_new, sign, arm_q[..., :3])
    reachable = d <= upper_mm + lower_mm + reach_margin_mm
    return torch.cat((angles, elbow[..., None]), -1), reachable
