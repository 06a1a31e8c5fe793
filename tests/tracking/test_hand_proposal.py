"""The hand-blob proposal (torchmocap.tracking.hand_proposal): arms moved onto their blobs."""

import torch

from torchmocap.body import BodyModel
from torchmocap.body.arm_ik import arm_to_point
from torchmocap.tracking.hand_proposal import HandProposal
from torchmocap.blobs import BlobObservation


def _particles(model, N, seed):
    g = torch.Generator().manual_seed(seed)
    q = model.rest_pose.expand(N, -1).clone()
    q[:, 2] = 2500.0
    q = q + 0.2 * torch.randn(q.shape, generator=g) * model.is_angle
    return model.clamp(q)


def test_every_picked_arm_reaches_its_blob_and_nothing_else_moves():
    model = BodyModel()
    names = model.keypoint_names
    q = _particles(model, 300, 0)
    truth = model.rest_pose.clone()
    truth[2] = 2500.0
    for side, flex, elbow in (("left", 0.9, 1.2), ("right", 0.4, 0.6)):
        truth[model.dof_names.index(f"{side}_shoulder_flex")] = flex
        truth[model.dof_names.index(f"{side}_elbow")] = elbow
    hands = model.keypoints(truth[None])[0, [names.index("left_hand"), names.index("right_hand")]]
    proposal = HandProposal(model, fraction=1.0, reach_margin_mm=0.0)
    moved = proposal(q, hands, torch.tensor([True, False]), torch.Generator().manual_seed(1))
    left = [model.dof_names.index(f"left_{j}") for j in ("shoulder_flex", "shoulder_abd", "shoulder_rot", "elbow")]
    kp = model.keypoints(moved)
    err = (kp[:, names.index("left_hand")] - hands[0]).norm(dim=-1)
    s = model.subject
    reach = (model.keypoints(q)[:, names.index("left_shoulder")] - hands[0]).norm(dim=-1)
    reachable = reach < s.upper_arm_length + s.forearm_length + s.hand_length
    assert reachable.float().mean() > 0.5
    # every reachable one is on the blob unless the shoulder's limits clamped its solution
    links = model.link_poses(q)
    arm, _ = arm_to_point(links[:, 0, :3, :3], links[:, model.link_names.index("left_upper_arm"), :3, 3],
                          hands[0].expand(len(q), 3), q[:, left], torch.ones(len(q)), s.upper_arm_length,
                          s.forearm_length + s.hand_length, float(model.upper[left[3]]))
    clamped = ((arm < model.lower[left]) | (arm > model.upper[left])).any(-1)
    assert (err[reachable & ~clamped] < 1.0).all(), err[reachable & ~clamped].max()
    assert (reachable & ~clamped).float().mean() > 0.5
    assert torch.equal(moved[~reachable], q[~reachable])
    # with a margin, a blob a little out of reach gets a straight arm pointing at it
    pointing = HandProposal(model, fraction=1.0, reach_margin_mm=150.0)(
        q, hands, torch.tensor([True, False]), torch.Generator().manual_seed(1))
    near = ~reachable & (reach < s.upper_arm_length + s.forearm_length + s.hand_length + 150.0)
    assert near.sum() > 10
    kp = model.keypoints(pointing[near])
    shoulder = kp[:, names.index("left_shoulder")]
    arm = kp[:, names.index("left_hand")] - shoulder
    to_blob = hands[0] - shoulder
    cos = (arm * to_blob).sum(-1) / (arm.norm(dim=-1) * to_blob.norm(dim=-1))
    clamped_near = clamped[near]
    assert (cos[~clamped_near] > 0.9995).all() and (~clamped_near).sum() > 5
    assert (pointing[near][:, left[3]] == 0).all()  # straight
    # the right blob is missing: the right arm, and everything but the left arm, is unchanged
    others = [i for i in range(model.D) if i not in left]
    assert torch.equal(moved[:, others], q[:, others])


def test_the_fraction_of_moved_particles_and_the_batched_rows():
    model = BodyModel()
    N, S = 2000, 2
    q = torch.stack([_particles(model, N, 2), _particles(model, N, 3)])  # [S, N, D]
    bent = q[:, 0].clone()
    for side in ("left", "right"):
        bent[:, model.dof_names.index(f"{side}_elbow")] = 1.4
    hand_points = [model.keypoint_names.index(f"{side}_hand") for side in ("left", "right")]
    hands = model.keypoints(bent)[:, hand_points] + 40.0  # [S, 2, 3]: reachable from most particles
    present = torch.tensor([[True, True], [True, False]])
    blobs = BlobObservation(torch.cat((torch.zeros(S, 1, 3), hands), 1),
                            torch.cat((torch.ones(S, 1, dtype=torch.bool), present), 1),
                            torch.zeros(0), torch.zeros(0))
    moved = HandProposal(model, fraction=0.3).for_blobs(blobs, torch.Generator().manual_seed(4))(q)
    left_elbow = model.dof_names.index("left_elbow")
    right_elbow = model.dof_names.index("right_elbow")
    share = (moved[..., left_elbow] != q[..., left_elbow]).float().mean(-1)  # [S]
    # binomial(2000, 0.3): sd ~0.01; a few arms are out of reach of the blob
    assert ((share > 0.25) & (share < 0.34)).all(), share
    assert (moved[0, :, right_elbow] != q[0, :, right_elbow]).float().mean() > 0.25
    assert torch.equal(moved[1, :, right_elbow], q[1, :, right_elbow])  # row 1's right blob is missing


def test_torso_and_shoulders_from_the_fused_frames_equal_pytorch_kinematics():
    """The fused FK's particle-last frames, read without ``link_poses``, against the reference
    chain's (pytorch-kinematics) pelvis rotation and upper-arm origins."""
    fused, reference = BodyModel(fk="fused"), BodyModel(fk="pk")
    q = _particles(fused, 64, seed=3)
    R_torso, shoulders = HandProposal(fused, 0.5).torso_and_shoulders(q)
    poses = reference.link_poses(q.double()).double()
    links = fused.link_names
    arms = [links.index("left_upper_arm"), links.index("right_upper_arm")]
    torch.testing.assert_close(R_torso.double(), poses[:, links.index("pelvis"), :3, :3], rtol=0, atol=1e-5)
    torch.testing.assert_close(shoulders.double(), poses[:, arms, :3, 3], rtol=0, atol=1e-2)  # mm, float32 FK
    pk_R, pk_shoulders = HandProposal(reference, 0.5).torso_and_shoulders(q)  # the link_poses path
    torch.testing.assert_close(pk_R.double(), R_torso.double(), rtol=0, atol=1e-5)
    torch.testing.assert_close(pk_shoulders.double(), shoulders.double(), rtol=0, atol=1e-2)
