"""Which shirt colour the start-up takes: the first candidate, in the order of preference (the
configured colour, then those found in the image), that shows a person; the depth edges reach the
person test and the colour learning of the left image."""

import numpy as np
import pytest
import torch

import torchmocap.tracking.colours as colours
from torchmocap.blobs import ShirtAnchor
from torchmocap.imaging import ImagingConfig
from torchmocap.imaging.colors import LearnedColors
from torchmocap.tracking.evidence import ShirtNotFound

H, W = 24, 32
BLUE, GREEN, RED = (200.0, 250.0, 0.35, 1.0, 0.08, 0.95), (90.0, 120.0, 0.2, 0.8, 0.1, 0.6), (340.0, 10.0, 0.2, 0.8,
                                                                                                0.1, 0.6)
SKIN = (15.0, 35.0, 0.1, 0.4, 0.2, 0.8)


@pytest.fixture
def candidates(monkeypatch):
    """The configured blue (its skin learned) and two colours found in the image, green and red."""
    learned = lambda hsi: LearnedColors(hsi, SKIN, np.zeros((H, W), bool), np.zeros((H, W), bool), "auto", "auto")  # noqa: E731
    seen = {}

    def record(name):
        def fn(*args, depth_edges=None, **kw):
            seen[name] = depth_edges if depth_edges is not None else args[-1]  # passed by keyword or last
            return {"learn_colors": learned(GREEN), "learn_skin_for_shirt": SKIN,
                    "shirt_candidates": [learned(GREEN), learned(RED)]}[name]
        return fn

    for name in ("learn_colors", "learn_skin_for_shirt", "shirt_candidates"):
        monkeypatch.setattr(colours, name, record(name))
    return seen


def _person_problem(with_person: set, calls: list):
    """A person test that finds a person on the lines of the ``with_person`` colours only."""
    anchor = ShirtAnchor(torch.zeros(3), torch.zeros(3), 2500.0)

    def problem(maps, depth_edges):
        calls.append(depth_edges)
        hue = None
        for name, iv in (("blue", BLUE), ("green", GREEN), ("red", RED)):
            if problem.line_hsi[:2] == iv[:2]:
                hue = name
        return (None if hue in with_person else "no face blob above the shirt"), anchor
    return problem


def _run(with_person, monkeypatch, depth_edges=None):
    calls = []
    problem = _person_problem(with_person, calls)
    real_line = colours.ImageLine

    class Line(real_line):  # the person test reads which colours the line was made with
        def __init__(self, config, *a, **kw):
            super().__init__(config, *a, **kw)
            problem.line_hsi = config.shirt_hsi

    monkeypatch.setattr(colours, "ImageLine", Line)
    left = right = np.zeros((H, W, 3), np.uint8)
    line, note = colours.learn_image_line(left, right, ImagingConfig(shirt_hsi=BLUE), problem, depth_edges)
    return line.config.shirt_hsi, note, calls


def test_the_configured_colour_first(candidates, monkeypatch):
    hsi, note, _ = _run({"blue", "green", "red"}, monkeypatch)
    assert hsi == BLUE and "the configured interval" in note


def test_then_the_colours_found_in_the_image_in_their_order(candidates, monkeypatch):
    hsi, note, _ = _run({"green", "red"}, monkeypatch)
    assert hsi == GREEN and "not the configured blue" in note


def test_only_candidates_that_show_a_person_count(candidates, monkeypatch):
    hsi, _, _ = _run({"red"}, monkeypatch)
    assert hsi == RED
    with pytest.raises(ShirtNotFound, match="no face blob above the shirt"):
        _run(set(), monkeypatch)


def test_depth_edges_reach_the_person_test_and_the_left_edges_the_learning(candidates, monkeypatch):
    edges = np.zeros((2, H, W), bool)
    edges[0, 3, 4] = True
    _, _, calls = _run({"red"}, monkeypatch, depth_edges=edges)
    assert len(calls) == 3 and all(c is edges for c in calls)
    assert all(e is not None and e[3, 4] and e.shape == (H, W) for e in candidates.values())


def test_tracker_with_depth_edges_starts_on_the_person(tmp_path_factory):
    """``tracker.init_depth_jump_px`` on: the colour learning and the start-up run on the cut shirt
    mask, and the start's shirt region lies at the person's depth (the rendered pelvis's)."""
    from conftest import tiny_scene
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.sources import open_sequence
    from torchmocap.tracking.evidence import person_shirt
    from torchmocap.tracking.tracker import Tracker

    seq = open_sequence(tiny_scene(tmp_path_factory, "wave"))
    cfg = replace_path(replace_path(TrackConfig(), "filter.particles", 60), "compute.device", "cpu")
    tracker = Tracker(replace_path(cfg, "tracker.init_depth_jump_px", 2.5), seq.rig, seq.subject, seq.fps)
    frame = seq[0]
    edges = tracker.frame_depth_edges(frame.left, frame.right)
    assert edges is not None and edges.shape == (2, 120, 160) and edges.any()
    result = tracker.step(frame.left, frame.right, 0)
    assert result.has_estimate
    _, anchor = person_shirt(tracker.image_maps(np.stack((frame.left, frame.right))), seq.rig, edges)
    pelvis_z = seq.truth_joints_mm[0][list(tracker.model.keypoint_names).index("pelvis"), 2]
    assert anchor is not None and abs(anchor.depth_mm - pelvis_z) < 300.0
    assert tracker.frame_depth_edges(frame.left, frame.right) is None  # started: no more disparity maps
