import dataclasses

import pytest

from torchmocap.config import ConfigError, TrackConfig, config_from_dict, load_config, replace_path, save_config
from conftest import REPO


def test_default_preset_equals_defaults():
    assert load_config(REPO / "configs" / "paper_plus.yaml") == TrackConfig()


@pytest.mark.parametrize("name, changes", [
    ("partitioned.yaml", {("tracker", "partitioned"): True}),
    ("annealed.yaml", {("filter", "annealing_layers"): 3, ("tracker", "shoulder_pair_limit_rad"): 1.2}),
    ("fast.yaml", {("body", "edge_spacing_px"): 2.0, ("imaging", "backend"): "opencv", ("compute", "compile"): True,
                   ("body", "adaptive_edge_spacing"): False}),
    ("paper_exact.yaml", {  # the paper as published: every addition of ours off
        ("imaging", "skin_opening_px"): 1, ("blobs", "row_edge_disparity"): False, ("blobs", "drop_border_blobs"): False,
        ("blobs", "hands_at_arm_ends"): False,
        ("filter", "estimate"): "weighted_mean", ("tracker", "init_frames"): 0, ("tracker", "init_anchor"): "view",
        ("tracker", "init_needs_person"): False,
        ("tracker", "lost_confidence"): 0.0, ("tracker", "hand_proposal_fraction"): 0.0,
        ("tracker", "root_proposal_fraction"): 0.0,
        ("tracker", "upright_sigma_rad"): 0.0, ("tracker", "learn_colors"): False,
        ("blob_search", "local_search"): False, ("blob_search", "skin_background"): False,
        ("blob_search", "attached_to_shirt"): False, ("blob_search", "body_candidates_first"): False,
        ("cues", "hand_matching"): "labelled",
        ("cues", "torso_depth"): False}),
])
def test_other_presets_differ_from_the_default_only_where_they_say(name, changes):
    preset = load_config(REPO / "configs" / name)
    expected = TrackConfig()
    for (section, key), value in changes.items():
        expected = dataclasses.replace(expected, **{section: dataclasses.replace(getattr(expected, section), **{key: value})})
    assert preset == expected


def test_round_trip(tmp_path):
    cfg = replace_path(TrackConfig(), "body.edge_spacing_px", 2.0)
    save_config(cfg, tmp_path / "c.yaml")
    assert load_config(tmp_path / "c.yaml") == cfg


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        TrackConfig().body.kind = "full25"


@pytest.mark.parametrize("data, key", [
    ({"bodyy": {}}, "bodyy"),
    ({"body": {"spacing": 1}}, "body.spacing"),
    ({"body": {"edge_spacing_px": "wide"}}, "body.edge_spacing_px"),
    ({"body": {"edge_spacing_px": -1.0}}, "body.edge_spacing_px"),
    ({"body": {"kind": "octopus"}}, "body.kind"),
    ({"body": 3}, "body"),
    ({"tracker": {"hand_proposal_fraction": 1.5}}, "tracker.hand_proposal_fraction"),
    ({"tracker": {"hand_proposal_fraction": -0.1}}, "tracker.hand_proposal_fraction"),
])
def test_rejects_unknown_keys_and_wrong_types(data, key):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data, "preset.yaml")
    assert "preset.yaml" in str(err.value) and f"'{key}'" in str(err.value)


@pytest.mark.parametrize("value", [0.0, 2.0, "low"])
def test_rejects_a_depth_weight_outside_the_unit_interval(value):
    with pytest.raises(ConfigError, match=r"preset.yaml.*cues.blob_depth_weight"):
        config_from_dict({"cues": {"blob_depth_weight": value}}, "preset.yaml")


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("body: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_config(bad)
