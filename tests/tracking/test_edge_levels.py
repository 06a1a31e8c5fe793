"""Edge points spaced at the person's distance (``tracking.edge_levels``, ``body.adaptive_edge_spacing``)."""

import math

import numpy as np
import pytest
import torch

from torchmocap.body import BodyModel
from torchmocap.config import ConfigError, TrackConfig, config_from_dict, replace_path
from torchmocap.geometry.camera import StereoRig
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene
from torchmocap.tracking.edge_levels import LEVEL_RATIO, MAX_LEVEL, EdgeLevels, edge_level
from torchmocap.tracking.state import TrackState
from torchmocap.tracking.tracker import Tracker


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene") / "wave"
    make_scene("procedural:wave", "clean", 1.0, 0, out)
    return out


def test_level_is_the_farthest_distance_not_beyond_the_depth():
    z_min = 1500.0
    distances = [z_min * LEVEL_RATIO**k for k in range(MAX_LEVEL + 1)]  # float64 reference
    rng = np.random.default_rng(0)
    for z in np.concatenate([rng.uniform(500.0, 12000.0, 300), distances, [d - 1e-3 for d in distances]]):
        expected = max(k for k in range(MAX_LEVEL + 1) if k == 0 or distances[k] <= z)  # a slow loop
        assert edge_level(float(z), z_min) == expected, z
    assert edge_level(None, z_min) == edge_level(float("nan"), z_min) == edge_level(-5.0, z_min) == 0


@pytest.mark.parametrize("level", [0, 2, 4])
@pytest.mark.parametrize("behind", [1.0, 1.2])
def test_points_lie_at_most_the_spacing_apart_behind_the_levels_distance(level, behind):
    """The rest pose facing the cameras with its nearest key point at ``behind`` x the level's
    distance: consecutive points of every line (the reference sampler's pixels, distortion
    included) lie at most Δ apart, and a level is not denser than it needs (its longest gaps
    come within 0.6 Δ of it at its own distance)."""
    model, rig, spacing = BodyModel(), StereoRig.paper_default(), 1.5
    levels = EdgeLevels(model, rig, spacing, 1500.0, model.edge_sampler(rig, spacing, 1500.0), torch.device("cpu"))
    sampler = levels.sampler(level)
    q = model.rest_pose.clone()[None]
    q[0, 2] = 0.0
    nearest = float(model.keypoints(q)[0, :, 2].min())
    q[0, 2] = levels.distance_mm(level) * behind - nearest  # the nearest key point at the depth
    assert float(model.keypoints(q)[0, :, 2].min()) == pytest.approx(levels.distance_mm(level) * behind)
    uv = sampler(model(q).link_poses).uv[0].double()  # [C, P, 2]
    line = sampler.line_of_point
    same_line = line[1:] == line[:-1]
    gaps = torch.linalg.norm(uv[:, 1:] - uv[:, :-1], dim=-1)[:, same_line]  # [C, gaps]
    assert float(gaps.max()) <= spacing
    if behind == 1.0:
        assert float(gaps.max()) >= 0.6 * spacing
    assert sampler.num_points < 0.95 * levels.sampler(0).num_points or level == 0


def test_a_far_level_gives_the_likelihood_of_the_dense_points(scene):
    """The same particles scored with level 0's points and with the level of the person's
    depth: the values agree to a small share of their spread, and rank the particles alike."""
    seq = open_sequence(scene)
    frame = seq[3]
    tracker = Tracker(replace_path(TrackConfig(), "compute.device", "cpu"), seq.rig, seq.subject, seq.fps)
    maps = tracker.image_line(torch.from_numpy(np.stack((frame.left, frame.right))).permute(0, 3, 1, 2))
    blobs = tracker.blob_search.detector(maps.skin)
    gen = torch.Generator().manual_seed(2)
    truth = torch.from_numpy(seq.truth_poses[1][3]).float()
    q = truth + 0.08 * torch.randn(200, tracker.model.D, generator=gen)
    q[:, :3] = truth[:3] + 40.0 * torch.randn(200, 3, generator=gen)
    depth = float(tracker.model.keypoints(truth[None])[0, :, 2].min())
    level = tracker.likelihood.edge_levels.level(depth)
    assert level >= 1, depth  # the scene's nearest key point is beyond 1.9 m
    dense = tracker.likelihood.make(maps, blobs)(q)
    sparse = tracker.likelihood.make(maps, blobs, depth_mm=depth)(q)
    assert tracker.likelihood.edge_levels.sampler(level).num_points < 0.85 * tracker.sampler.num_points
    assert not torch.equal(sparse, dense)  # other points were read
    assert float((sparse - dense).abs().max()) < 0.1 * float(dense.std())
    assert np.corrcoef(dense.numpy(), sparse.numpy())[0, 1] > 0.99
    tracker.likelihood.use_fast_path = False  # the reference path (BatchTracker's) reads the same level
    reference = tracker.likelihood.make(maps, blobs, depth_mm=depth)(q)
    torch.testing.assert_close(reference, sparse, rtol=1e-5, atol=2e-4)
    assert float((reference - tracker.likelihood.make(maps, blobs)(q)).abs().max()) > 1e-3
    tracker.likelihood.use_fast_path = True
    off = Tracker(replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "body.adaptive_edge_spacing", False),
                  seq.rig, seq.subject, seq.fps)
    assert off.likelihood.edge_levels.level(depth) == 0
    torch.testing.assert_close(off.likelihood.make(maps, blobs, depth_mm=depth)(q), dense)


def test_the_tracker_picks_the_level_of_the_last_estimates_nearest_key_point(scene):
    seq = open_sequence(scene)
    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "filter.particles", 100)
    cfg = replace_path(cfg, "tracker.init_frames", 3)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    seen = []
    make = tracker.likelihood.make

    def spy(*args, **kwargs):
        seen.append(kwargs.get("depth_mm"))
        return make(*args, **kwargs)

    tracker.likelihood.make = spy
    results = list(tracker.run(seq.frames(0, 8)))
    assert len(seen) == len(results) == 8  # a person on every frame
    assert seen[:3] == [None] * 3  # the start-up search: the densest level
    for i in range(3, 8):
        nearest = float(results[i - 1].keypoints_mm[:, 2].min())
        assert math.isfinite(nearest) and seen[i] == pytest.approx(nearest)
    assert max(tracker.likelihood.edge_levels.level(d) for d in seen) >= 1  # a sparser level was read


def test_no_depth_in_the_search_or_after_a_restart():
    state = TrackState(last_nearest_mm=2300.0)
    assert state.edge_depth_mm(False) == 2300.0 and state.edge_depth_mm(True) is None
    state.start(torch.zeros(4, 17))  # a (re-)initialisation forgets the lost track's depth
    assert state.edge_depth_mm(False) is None


@pytest.mark.parametrize("value", ["yes", 1])
def test_the_setting_must_be_a_boolean(value):
    with pytest.raises(ConfigError, match=r"preset.yaml.*body.adaptive_edge_spacing"):
        config_from_dict({"body": {"adaptive_edge_spacing": value}}, "preset.yaml")
