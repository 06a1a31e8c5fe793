"""Fused FK against pytorch-kinematics; bone lengths against the subject; joint limits."""

import pytest
import torch

from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.body.kinematics import reference_fk


def random_q(model, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, model.D, generator=g)
    return model.lower + u * (model.upper - model.lower)


@pytest.mark.parametrize("kind", ["upper17", "full25"])
def test_fused_fk_equals_pytorch_kinematics(kind):
    model = BodyModel(kind=kind)
    q = random_q(model, 128)
    fused = model.link_poses(q)
    ref = reference_fk(model.chain, q, model.dof_names, model.link_names)
    assert fused.shape == (128, len(model.link_names), 4, 4)
    assert (fused[..., :3, :3] - ref[..., :3, :3]).abs().max() < 1e-5
    assert (fused[..., :3, 3] - ref[..., :3, 3]).abs().max() < 2e-3  # mm at ~6 m: float32


def test_fused_fk_gradients_equal_pytorch_kinematics():
    model = BodyModel()
    q = random_q(model, 16, seed=1)
    w = torch.randn(16, len(model.link_names), 4, 4, generator=torch.Generator().manual_seed(2))
    w[..., :3, 3] *= 1e-3  # balance translation (mm) against rotation entries
    grads = []
    for fk in ("fused", "pk"):
        qq = q.clone().requires_grad_(True)
        poses = BodyModel(fk=fk).link_poses(qq)
        (poses * w).sum().backward()
        grads.append(qq.grad)
    assert torch.allclose(grads[0], grads[1], atol=1e-4, rtol=1e-3)


def test_dof_order_matches_pytorch_kinematics_chain():
    model = BodyModel()
    assert model.chain.get_joint_parameter_names() == model.dof_names
    assert model.D == 17 and len(BodyModel(kind="full25").dof_names) == 25


def test_bone_lengths_equal_subject_measurements():
    subject = SubjectMeasurements(shoulder_width=400, torso_length=520, neck_to_head=250, upper_arm_length=310,
                                  forearm_length=270, hand_length=90, hip_width=220, thigh_length=450, shin_length=430)
    model = BodyModel(subject, kind="full25")
    kp = model.keypoints(random_q(model, 64, seed=3)).double()
    i = {n: k for k, n in enumerate(model.keypoint_names)}
    d = lambda a, b: torch.linalg.norm(kp[:, i[a]] - kp[:, i[b]], dim=-1)  # noqa: E731
    expected = [
        (("pelvis", "neck"), subject.torso_length), (("neck", "head"), subject.neck_to_head),
        (("left_shoulder", "right_shoulder"), subject.shoulder_width), (("left_hip", "right_hip"), subject.hip_width),
    ]
    for side in ("left", "right"):
        expected += [((f"{side}_shoulder", f"{side}_elbow"), subject.upper_arm_length),
                     ((f"{side}_elbow", f"{side}_wrist"), subject.forearm_length),
                     ((f"{side}_wrist", f"{side}_hand"), subject.hand_length),
                     ((f"{side}_hip", f"{side}_knee"), subject.thigh_length),
                     ((f"{side}_knee", f"{side}_ankle"), subject.shin_length),
                     ((f"{side}_shoulder", "neck"), subject.shoulder_width / 2)]
    for (a, b), length in expected:
        assert torch.allclose(d(a, b), torch.full_like(d(a, b), length), atol=5e-3), (a, b)


def test_rest_pose_faces_camera_upright():
    model = BodyModel()
    kp = dict(zip(model.keypoint_names, model.keypoints(model.rest_pose[None])[0]))
    assert kp["head"][1] < kp["neck"][1] < kp["pelvis"][1]  # up is -y in the camera frame
    assert kp["left_shoulder"][0] > kp["right_shoulder"][0]  # subject's left is the image's right
    assert kp["left_hand"][1] > kp["left_elbow"][1] > kp["left_shoulder"][1]  # arms hang down
    assert 2000 < float(kp["pelvis"][2]) < 3000


def test_anatomical_directions():
    model = BodyModel()
    i = model.dof_names.index
    q = model.rest_pose.clone().repeat(3, 1)
    q[0, i("left_shoulder_flex")] = 1.5708  # arm forward: toward the camera (-z)
    q[1, i("left_shoulder_abd")] = 1.5708  # arm sideways: toward the subject's left (+x in image)
    q[2, i("root_yaw")] = 1.5708  # turn to the subject's left: the left shoulder moves away
    q[:, i("left_elbow")] = 0.0
    kp = model.keypoints(q)
    sh, el = model.keypoint_names.index("left_shoulder"), model.keypoint_names.index("left_elbow")
    assert kp[0, el, 2] < kp[0, sh, 2] - 250
    assert kp[1, el, 0] > kp[1, sh, 0] + 250
    assert kp[2, sh, 2] > model.rest_pose[2] + 150


def test_clamp_enforces_joint_limits():
    model = BodyModel()
    q = torch.randn(256, model.D, generator=torch.Generator().manual_seed(4)) * 10 + model.rest_pose
    q[:, 2] = torch.linspace(-9000, 9000, 256)
    qc = model.clamp(q)
    assert (qc >= model.lower).all() and (qc <= model.upper).all()
    inside = (q >= model.lower) & (q <= model.upper)
    assert torch.equal(qc[inside], q[inside])
    assert torch.equal(qc[q > model.upper], model.upper.expand_as(q)[q > model.upper])


def test_urdf_limits_reach_the_chain():
    model = BodyModel()
    lo, hi = model.chain.get_joint_limits()
    assert torch.allclose(torch.as_tensor(lo, dtype=torch.float32), model.lower)
    assert torch.allclose(torch.as_tensor(hi, dtype=torch.float32), model.upper)
