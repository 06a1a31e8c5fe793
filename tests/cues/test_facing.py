"""The front/back cues (torchmocap.cues.facing, torchmocap.tracking.facing_evidence): the
evidence's sign on rendered front and back views (the head blob found by OpenCV), the cue's sign
on a particle and its depth mirror, and Eq. 9 with the hands matched either way against a slow
loop."""

import itertools

import cv2
import numpy as np
import pytest
import torch

from torchmocap.body import BodyModel
from torchmocap.cues import log_p_distance_missing
from torchmocap.cues.facing import facing_towards_camera, log_p_distance_either_hands, log_p_facing
from torchmocap.imaging import ImageLine, ImagingConfig
from torchmocap.synth.mocap_data import PACKAGED_MOCAP
from torchmocap.synth.scene_build import build_scene, load_scene_motion
from torchmocap.synth.scene_config import SceneConfig
from torchmocap.tracking.facing_evidence import blob_skin_above, facing_evidence, frame_facing_evidence
from torchmocap.tracking.turn_proposal import TurnProposal


def _rendered(facing_deg, randomise_body=False):
    cfg = SceneConfig(width=320, height=240, seconds=0.1, facing_deg=facing_deg, randomise_body=randomise_body, seed=3)
    scene = build_scene(cfg, load_scene_motion(PACKAGED_MOCAP / "cmu_002_05.bvh", cfg))
    left, right = scene.render_frame(0)
    maps = ImageLine(ImagingConfig(backend="opencv"))(np.stack((left, right)))
    head = torch.from_numpy(scene.truth_joints(0)[2])  # the head centre, left camera frame
    return maps, scene, head


def _head_blob(maps, scene, head):
    """The head's skin blob in each image, found independently (OpenCV's connected components:
    the one nearest the projected head centre): centroids ``[C, 2]`` and the head's radius in px."""
    uv, z = scene.rig.project_with_depth(head[None].double())
    centroids = []
    for c in range(2):
        mask = (maps.skin[c, 0].numpy() > 0.5).astype(np.uint8)
        n, _, _, centres = cv2.connectedComponentsWithStats(mask, connectivity=8)
        k = 1 + int(np.argmin(np.linalg.norm(centres[1:] - uv[0, c].numpy(), axis=1)))
        centroids.append(centres[k])
    radius = float(scene.motion.subject.head_radius) * float(scene.rig.left.K[0, 0]) / z[0]
    return torch.tensor(np.array(centroids)), radius


@pytest.mark.parametrize("randomise_body", [False, True])
@pytest.mark.parametrize("facing_deg, sign", [(0.0, 1.0), (180.0, -1.0)])
def test_the_evidence_says_face_on_a_front_view_and_hair_on_a_back_view(facing_deg, sign, randomise_body):
    maps, scene, head = _rendered(facing_deg, randomise_body)
    centroids, radius = _head_blob(maps, scene, head)
    share, inside = blob_skin_above(maps.skin, centroids, radius)
    assert inside
    evidence = facing_evidence(share, inside, 0.8, 0.55)  # the tracker's defaults
    # a face: skin above the blob's centre (+1); the nape: hair there (the renderer's hair reaches
    # down to about the head's centre, so the evidence is weaker, but of the right sign)
    assert (evidence == 1.0) if sign > 0 else (evidence < -0.1), (share, evidence)


def test_the_evidence_is_none_for_a_blob_at_the_border_and_linear_between():
    maps, scene, head = _rendered(0.0)
    centroids, radius = _head_blob(maps, scene, head)
    at_border = centroids.clone()
    at_border[:, 1] = 2.0  # the disc reaches above the image
    share, inside = blob_skin_above(maps.skin, at_border, radius)
    assert not inside and facing_evidence(share, inside, 0.75, 0.5) == 0.0
    assert facing_evidence(torch.tensor([0.6, 0.65], dtype=torch.float64), True, 0.75, 0.5) == pytest.approx(0.0)
    assert facing_evidence(torch.tensor([0.3, 0.4], dtype=torch.float64), True, 0.75, 0.5) == -1.0
    assert facing_evidence(torch.tensor([0.9, 0.85], dtype=torch.float64), True, 0.75, 0.5) == 1.0


def test_the_cue_favours_the_face_towards_the_cameras_and_the_mirror_away():
    model = BodyModel().double()
    q = model.rest_pose[None].clone().double()
    mirrored = TurnProposal(model, 1.0).mirror(q)
    i = model.link_names.index("head")
    facing = []
    for pose in (q, mirrored):
        T = model.link_poses(pose)[0, i]
        centre = T[:3, 3] + T[:3, 2] * float(model.subject.neck_to_head)
        facing.append(facing_towards_camera(T[:3, 0][None], centre[None]))
        # an independent float64 formula: the rest pose faces -z, the camera sits at the origin
        expected = float(torch.dot(T[:3, 0], -centre / centre.norm()))
        assert float(facing[-1]) == pytest.approx(expected, abs=1e-12)
    assert float(facing[0]) > 0.9 and float(facing[1]) < -0.9
    face, back = (log_p_facing(f, 1.0, 2.0) for f in facing)
    assert float(face) > float(back)
    face, back = (log_p_facing(f, -1.0, 2.0) for f in facing)
    assert float(face) < float(back)


def test_either_hands_is_the_best_labelling_of_the_two_hands():
    g = torch.Generator().manual_seed(0)
    points = 300.0 * torch.randn(50, 3, 3, generator=g, dtype=torch.float64)
    blobs = 300.0 * torch.randn(3, 3, generator=g, dtype=torch.float64)
    for present in itertools.product([False, True], repeat=3):
        present = torch.tensor(present)
        got = log_p_distance_either_hands(points, blobs, present, 45.0, 0.5)
        for n in range(points.shape[0]):  # slow: each particle, both labellings
            best = -float("inf")
            for order in ([0, 1, 2], [0, 2, 1]):
                d, k = 0.0, 0
                for row in range(3):
                    if present[order[row]]:
                        diff = points[n, row] - blobs[order[row]]
                        d += float(diff[0] ** 2 + diff[1] ** 2 + 0.5 * diff[2] ** 2)
                        k += 1
                best = max(best, -0.5 / 45.0 ** 2 * d / max(k, 1))
            assert float(got[n]) == pytest.approx(best, rel=1e-12, abs=1e-12)
    assert torch.equal(log_p_distance_either_hands(points, blobs, torch.tensor([True, False, False]), 45.0),
                       log_p_distance_missing(points, blobs, torch.tensor([True, False, False]), 45.0))


def test_the_frames_evidence_needs_a_face_blob_and_a_head_large_enough():
    from torchmocap.blobs import BlobObservation
    from torchmocap.tracking.config import TrackerConfig

    maps, scene, head = _rendered(0.0)
    centroids, radius = _head_blob(maps, scene, head)
    focal = float(scene.rig.left.K[0, 0])
    head_radius = float(scene.motion.subject.head_radius)

    def blobs(depth_mm, present=True):
        positions = torch.zeros(3, 3)
        positions[0] = torch.tensor([0.0, 0.0, depth_mm])
        return BlobObservation(positions, torch.tensor([present, False, False]),
                               torch.cat((centroids[None].float(), torch.zeros(2, 2, 2))), torch.zeros(3, 2))

    cfg = TrackerConfig()
    depth = float(head[2])
    assert frame_facing_evidence(maps.skin, blobs(depth), focal, head_radius, cfg) == 1.0  # the face
    assert frame_facing_evidence(maps.skin, blobs(depth, present=False), focal, head_radius, cfg) == 0.0
    far = head_radius * focal / (0.9 * cfg.facing_min_radius_px)  # the head under the least radius
    assert frame_facing_evidence(maps.skin, blobs(far), focal, head_radius, cfg) == 0.0
