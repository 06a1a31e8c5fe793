"""Closed-form arm IK (torchmocap.body.arm_ik) against the body model's own FK."""

import math

import torch

from torchmocap.body import BodyModel
from torchmocap.body.arm_ik import (arm_to_point, hand_in_shoulder_frame, minimal_rotation, shoulder_angles,
                                     shoulder_rotation)


def _axis_angle(axis, angle):
    """Rotation matrix from the Rodrigues formula, float64 (an independent reference)."""
    axis = torch.tensor(axis, dtype=torch.float64)
    axis = axis / axis.norm()
    K = torch.tensor([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]],
                     dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_shoulder_rotation_is_the_joint_chain_and_angles_invert_it():
    g = torch.Generator().manual_seed(0)
    for sign in (1.0, -1.0):
        flex, abd, rot = (torch.rand(3, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor([2.0, 1.4, 1.5])
        R = shoulder_rotation(flex, abd, rot, torch.tensor(sign, dtype=torch.float64))
        ref = (_axis_angle((0, -1, 0), float(flex)) @ _axis_angle((sign, 0, 0), float(abd))
               @ _axis_angle((0, 0, sign), float(rot)))
        assert torch.allclose(R, ref, atol=1e-12)
        back = shoulder_angles(R, torch.tensor(sign, dtype=torch.float64), torch.stack((flex, abd, rot)) + 0.1)
        assert torch.allclose(back, torch.stack((flex, abd, rot)), atol=1e-9)


def test_shoulder_angles_picks_the_decomposition_near_the_current_pose():
    # abduction beyond 90 deg (arm raised sideways over the head) is the second Y-X-Z solution
    sign = torch.tensor(1.0, dtype=torch.float64)
    q = torch.tensor([0.3, 2.4, -0.5], dtype=torch.float64)
    R = shoulder_rotation(*q, sign)
    assert torch.allclose(shoulder_angles(R, sign, q + 0.2), q, atol=1e-9)


def test_minimal_rotation_turns_u_onto_v_by_their_angle():
    g = torch.Generator().manual_seed(1)
    u, v = torch.randn(2, 50, 3, generator=g, dtype=torch.float64)
    R = minimal_rotation(u, v)
    un, vn = u / u.norm(dim=-1, keepdim=True), v / v.norm(dim=-1, keepdim=True)
    assert torch.allclose((R @ un[..., None])[..., 0], vn, atol=1e-9)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(50, 3, 3), atol=1e-9)
    angle = torch.acos(((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
    assert torch.allclose(angle, torch.acos((un * vn).sum(-1)), atol=1e-6)


def test_arm_to_point_puts_the_models_hand_on_the_target():
    model = BodyModel()
    s = model.subject
    names = model.dof_names
    g = torch.Generator().manual_seed(2)
    N = 200
    u = torch.rand(N, model.D, generator=g)
    truth = model.lower + u * (model.upper - model.lower)
    truth[:, names.index("root_tz")] = 2500.0
    for side, sign in (("left", 1.0), ("right", -1.0)):
        cols = [names.index(f"{side}_{j}") for j in ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow")]
        truth[:, cols[3]] = 0.2 + 2.2 * torch.rand(N, generator=g)  # away from a straight arm
        links = model.link_poses(truth)
        hand = model.keypoints_from_links(links)[:, model.keypoint_names.index(f"{side}_hand")]
        start = truth.clone()
        start[:, cols] = model.lower[cols] + torch.rand(N, 4, generator=g) * (model.upper[cols] - model.lower[cols])
        start_links = model.link_poses(start)
        pelvis, upper = model.link_names.index("pelvis"), model.link_names.index(f"{side}_upper_arm")
        arm, reachable = arm_to_point(start_links[:, pelvis, :3, :3], start_links[:, upper, :3, 3], hand,
                                      start[:, cols], torch.full((N,), sign), s.upper_arm_length,
                                      s.forearm_length + s.hand_length)
        assert reachable.all()
        solved = start.clone()
        solved[:, cols] = arm
        new_hand = model.keypoints(solved)[:, model.keypoint_names.index(f"{side}_hand")]
        err = (new_hand - hand).norm(dim=-1)
        assert err.max() < 1.0, err.max()
        # the elbow is the truth's (the distance fixes it); the shoulder rotation changed least:
        # by the angle between the old and the new hand direction (seen from the shoulder)
        assert torch.allclose(arm[:, 3], truth[:, cols[3]], atol=2e-3)
        signs = torch.full((N,), sign, dtype=torch.float64)
        R_old = shoulder_rotation(*start[:, cols[:3]].double().unbind(-1), signs)
        R_new = shoulder_rotation(*arm[:, :3].double().unbind(-1), signs)
        turned = torch.acos((((R_new @ R_old.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
        R_torso = start_links[:, pelvis, :3, :3].double()
        old_dir = R_torso @ R_old @ hand_in_shoulder_frame(arm[:, 3].double(), s.upper_arm_length,
                                                           s.forearm_length + s.hand_length)[..., None]
        new_dir = (hand - start_links[:, upper, :3, 3]).double()[..., None]
        between = torch.acos(torch.nn.functional.cosine_similarity(old_dir[..., 0], new_dir[..., 0], dim=-1).clamp(-1, 1))
        assert torch.allclose(turned, between, atol=5e-3)


def test_minimal_rotation_of_opposite_and_zero_directions():
    u = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    v = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    axis = torch.tensor([[0.0, 1.0, 0.0]] * 3, dtype=torch.float64)
    R = minimal_rotation(u, v, axis_if_opposite=axis)
    assert torch.isfinite(R).all()
    torch.testing.assert_close(R[0], _axis_angle((0, 1, 0), math.pi))  # a half turn about the axis
    torch.testing.assert_close(R[1], torch.eye(3, dtype=torch.float64))  # same direction
    torch.testing.assert_close(R[2], torch.eye(3, dtype=torch.float64))  # zero: undefined, none
    torch.testing.assert_close(minimal_rotation(u[:1], v[:1])[0], torch.eye(3, dtype=torch.float64))
