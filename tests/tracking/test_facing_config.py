"""The front/back switches (tracker.turn_proposal_fraction, cues.facing_weight,
tracker.facing_*_fraction): off by default and in every preset; cues.hand_matching: either by
default and in every preset but paper_exact (labelled, the paper's); round trips through a YAML
file, bad values refused naming the file and the key, and a tracker built with them on has the
parts they switch on."""

import pytest

from torchmocap.config import ConfigError, TrackConfig, config_from_dict, load_config, replace_path, save_config
from torchmocap.geometry.camera import StereoRig
from torchmocap.tracking.tracker import Tracker
from conftest import REPO

ON = {"tracker": {"turn_proposal_fraction": 0.05, "facing_face_fraction": 0.8, "facing_back_fraction": 0.45},
      "cues": {"facing_weight": 2.0, "hand_matching": "facing"}}


@pytest.mark.parametrize("preset", sorted(p.name for p in (REPO / "configs").glob("*.yaml")))
def test_every_preset_lists_the_switches_off(preset):
    text = (REPO / "configs" / preset).read_text()
    matching = "labelled" if preset == "paper_exact.yaml" else "either"
    for key in ("turn_proposal_fraction: 0.0", "facing_weight: 0.0", f"hand_matching: {matching}",
                "facing_face_fraction:", "facing_back_fraction:", "facing_min_radius_px:"):
        assert key in text, (preset, key)
    cfg = load_config(REPO / "configs" / preset)
    assert (cfg.tracker.turn_proposal_fraction, cfg.cues.facing_weight, cfg.cues.hand_matching) == (0.0, 0.0, matching)


def test_round_trip_with_the_switches_on(tmp_path):
    cfg = config_from_dict(ON, "on.yaml")
    assert cfg != TrackConfig()
    save_config(cfg, tmp_path / "c.yaml")
    back = load_config(tmp_path / "c.yaml")
    assert back == cfg and back.cues.hand_matching == "facing" and back.tracker.turn_proposal_fraction == 0.05
    tracker = Tracker(replace_path(cfg, "compute.device", "cpu"), StereoRig.paper_default(dtype=float))
    assert tracker.turn_proposal is not None and tracker.turn_proposal.fraction == 0.05
    assert not tracker.likelihood.hands_either and tracker.likelihood.facing_weight == 2.0
    assert tracker.likelihood.hands_either_way(-0.5) and not tracker.likelihood.hands_either_way(0.5)
    plain = Tracker(replace_path(TrackConfig(), "compute.device", "cpu"), StereoRig.paper_default(dtype=float))
    assert plain.turn_proposal is None and plain.likelihood.hands_either
    exact = Tracker(replace_path(load_config(REPO / "configs" / "paper_exact.yaml"), "compute.device", "cpu"),
                    StereoRig.paper_default(dtype=float))
    assert not exact.likelihood.hands_either


@pytest.mark.parametrize("data, key", [
    ({"tracker": {"turn_proposal_fraction": 1.5}}, "tracker.turn_proposal_fraction"),
    ({"tracker": {"facing_back_fraction": 0.9}}, "tracker.facing_back_fraction"),
    ({"cues": {"facing_weight": -1.0}}, "cues.facing_weight"),
    ({"cues": {"hand_matching": "nearest"}}, "cues.hand_matching"),
])
def test_bad_values_are_refused_naming_the_file_and_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data, "preset.yaml")
    assert "preset.yaml" in str(err.value) and key in str(err.value)


def test_the_confidence_takes_the_hands_either_way_when_they_are_matched_so():
    import torch

    from torchmocap.blobs import BlobObservation
    from torchmocap.imaging import ImageMaps

    rig = StereoRig.paper_default(dtype=torch.float32)
    trackers = [Tracker(replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "cues.hand_matching", m), rig)
                for m in ("labelled", "either")]
    model = trackers[0].model
    q = model.rest_pose.clone()
    points = model.blob_points_from_links(model.link_poses(q[None]))[0]  # face, left, right hand
    blobs = BlobObservation(points[[0, 2, 1]], torch.ones(3, dtype=torch.bool), torch.zeros(3, 2, 2), torch.zeros(3, 2))
    H, W = rig.height, rig.width
    maps = ImageMaps(torch.zeros(2, 1, H, W), torch.zeros(2, 1, H, W), torch.zeros(2, 1, H, W))
    labelled, either = (t.likelihood.score(q, maps, blobs)[2] for t in trackers)
    hands_apart = float(torch.linalg.norm(points[1] - points[2]))
    assert labelled == pytest.approx(2 * hands_apart / 3, rel=1e-4)  # both hands off by their distance
    assert either == pytest.approx(0.0, abs=1e-3)


def test_hand_matching_facing_takes_the_hands_either_way_only_where_the_evidence_says_back():
    import torch

    from torchmocap.cues import log_p_distance_missing
    from torchmocap.cues.facing import log_p_distance_either_hands

    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "cues.hand_matching", "facing")
    lf = Tracker(cfg, StereoRig.paper_default(dtype=torch.float32)).likelihood
    assert lf.hands_either_way(None) is False and lf.hands_either_way(0.5) is False
    assert lf.hands_either_way(-0.2) is True
    g = torch.Generator().manual_seed(0)
    points = 300.0 * torch.randn(6, 3, 3, generator=g)
    blobs, present = 300.0 * torch.randn(3, 3, generator=g), torch.ones(3, dtype=torch.bool)
    rows = lf.hands_either_way(torch.tensor([-1.0, 0.0, 1.0, -0.5, 0.2, -0.1]))
    got = lf.blob_term(points, blobs, present, rows)
    s = cfg.cues
    labelled = log_p_distance_missing(points, blobs, present, s.sigma_d_mm, s.blob_depth_weight)
    best = log_p_distance_either_hands(points, blobs, present, s.sigma_d_mm, s.blob_depth_weight)
    torch.testing.assert_close(got, torch.tensor([best[0], labelled[1], labelled[2], best[3], labelled[4], best[5]]))
