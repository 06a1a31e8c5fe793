"""The turn proposal (torchmocap.tracking.turn_proposal): a moved particle's key points are its
old ones reflected in the frontal plane through the pelvis, left and right exchanged (float64
reflection), and the stated fraction moves."""

import pytest
import torch

from torchmocap.body import BodyModel
from torchmocap.tracking.turn_proposal import TurnProposal, depth_mirror_columns


def _particles(model, N, seed):
    g = torch.Generator().manual_seed(seed)
    q = model.rest_pose.expand(N, -1).clone()
    q[:, :3] = torch.tensor([100.0, 250.0, 2500.0]) + 150.0 * torch.randn(N, 3, generator=g)
    q = model.lower + torch.rand(q.shape, generator=g) * (model.upper - model.lower)
    q[:, 2] = 2500.0 + 300.0 * torch.randn(N, generator=g)
    return model.clamp(q)


def _mirrored_names(names):
    def swap(n):
        if n.startswith("left_"):
            return "right_" + n[5:]
        return "left_" + n[6:] if n.startswith("right_") else n
    return [names.index(swap(n)) for n in names]


def test_mirrored_particles_have_their_key_points_reflected_in_depth_with_sides_exchanged():
    model = BodyModel()
    q = _particles(model, 64, 0).double()
    model = model.double()
    mirrored = TurnProposal(model, 1.0).mirror(q)
    assert torch.equal(model.clamp(mirrored), mirrored)  # the mirror stays within the limits
    before = model.keypoints(q)  # [N, K, 3]
    after = model.keypoints(mirrored)
    pelvis_z = q[:, 2:3]  # the root translation is the pelvis (the reflection plane's depth)
    expected = before.clone()
    expected[..., 2] = 2 * pelvis_z - before[..., 2]  # camera z reflected through the pelvis
    expected = expected[:, _mirrored_names(model.keypoint_names)]
    torch.testing.assert_close(after, expected, atol=1e-6, rtol=0)
    # the blob points (face, hands) too: the face moves behind the head centre, the hands swap
    blobs = model.blob_points_from_links(model.link_poses(mirrored))
    head = model.keypoints(mirrored)[:, model.keypoint_names.index("head")]
    face_before = model.blob_points_from_links(model.link_poses(q))[:, 0]
    head_before = before[:, model.keypoint_names.index("head")]
    lateral = lambda p: p[..., :2]  # noqa: E731
    torch.testing.assert_close(lateral(blobs[:, 0] - head), lateral(face_before - head_before), atol=1e-6, rtol=0)


def test_mirroring_twice_is_the_identity_and_the_fraction_moves():
    model = BodyModel()
    q = _particles(model, 20000, 1)
    p = TurnProposal(model, 0.25)
    torch.testing.assert_close(p.mirror(p.mirror(q)), q, atol=1e-5, rtol=0)
    moved = p(q, torch.Generator().manual_seed(5))
    changed = (moved != q).any(-1)
    assert abs(float(changed.float().mean()) - 0.25) < 0.015
    torch.testing.assert_close(moved[changed], model.clamp(p.mirror(q[changed])))
    assert torch.equal(moved[~changed], q[~changed])


def test_a_body_without_mirror_dofs_is_refused():
    with pytest.raises(ValueError, match="left_elbow"):
        depth_mirror_columns(["root_yaw", "left_elbow"])
    with pytest.raises(ValueError, match="root_yaw"):
        depth_mirror_columns(["left_elbow", "right_elbow"])


def test_fast_path_equals_the_reference_path_with_the_facing_cue_and_either_hands():
    from torchmocap.blobs import BlobObservation
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.geometry.camera import StereoRig
    from torchmocap.imaging import ImageMaps
    from torchmocap.tracking.tracker import Tracker

    rig = StereoRig.paper_default(dtype=torch.float32)
    cfg = replace_path(TrackConfig(), "compute.device", "cpu")
    cfg = replace_path(replace_path(cfg, "cues.facing_weight", 2.0), "cues.hand_matching", "either")
    tracker = Tracker(cfg, rig)
    lf = tracker.likelihood
    assert lf.use_fast_path
    g = torch.Generator().manual_seed(0)
    H, W = rig.height, rig.width
    maps = ImageMaps(torch.rand(2, 1, H, W, generator=g), (torch.rand(2, 1, H, W, generator=g) > 0.5).float(),
                     torch.zeros(2, 1, H, W))
    blobs = BlobObservation(torch.tensor([[0.0, -300.0, 2500.0], [-250.0, 100.0, 2400.0], [250.0, 100.0, 2400.0]]),
                            torch.tensor([True, True, True]), torch.zeros(3, 2, 2), torch.zeros(3, 2))
    model = tracker.model
    q = _particles(model, 300, 2)
    q[:, :3] = torch.tensor([0.0, 250.0, 2500.0]) + 100.0 * torch.randn(300, 3, generator=g)
    fast = lf.make(maps, blobs, facing=-0.5)(q)
    lf.use_fast_path = False
    reference = lf.make(maps, blobs, facing=-0.5)(q)
    torch.testing.assert_close(fast, reference, rtol=1e-5, atol=2e-4)
    # the facing term itself: -0.5 * 2 nats times the cosine, from the head's forward axis (float64)
    without = lf.make(maps, blobs)(q)
    T = model.link_poses(q.double())[:, model.link_names.index("head")]
    centre = T[:, :3, 3] + T[:, :3, 2] * float(model.subject.neck_to_head)
    cosine = (T[:, :3, 0] * -centre).sum(-1) / centre.norm(dim=-1)
    torch.testing.assert_close((reference - without).double(), -1.0 * cosine.double(), rtol=1e-4, atol=1e-4)


def test_the_hand_proposal_either_way_moves_each_arm_onto_the_blob_that_fits_it():
    from torchmocap.tracking.hand_proposal import HandProposal

    model = BodyModel()
    q = model.rest_pose[None].clone()
    q[0, :3] = torch.tensor([0.0, 250.0, 2500.0])
    names = model.dof_names
    q[0, names.index("left_shoulder_abd")], q[0, names.index("right_shoulder_abd")] = 0.9, 0.3
    both = torch.cat((q, TurnProposal(model, 1.0).mirror(q)))  # a particle and its depth mirror
    hand_rows = [model.keypoint_names.index(n) for n in ("left_hand", "right_hand")]
    # the blobs: the particle's own hands drawn a sixth of the way to their shoulders (reachable)
    kp = model.keypoints(q)[0]
    shoulders = kp[[model.keypoint_names.index(n) for n in ("left_shoulder", "right_shoulder")]]
    hands = shoulders + (kp[hand_rows] - shoulders) * (5.0 / 6.0)
    present = torch.tensor([True, True])
    hp = HandProposal(model, fraction=1.0)
    moved = hp(both, hands, present, torch.Generator().manual_seed(0), either=True)
    after = model.keypoints(moved)[:, hand_rows]  # [2 particles, 2 hands, 3]
    # the particle: left hand on the left blob; its mirror: left hand on the right blob
    torch.testing.assert_close(after[0], hands, atol=2.0, rtol=0)
    torch.testing.assert_close(after[1], hands.flip(0), atol=2.0, rtol=0)
    labelled = model.keypoints(hp(both, hands, present, torch.Generator().manual_seed(0)))[:, hand_rows]
    assert float(torch.linalg.norm(labelled[1] - hands.flip(0), dim=-1).max()) > 100.0  # labels would cross its arms
