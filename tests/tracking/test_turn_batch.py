"""BatchTracker with the front/back switches on (turn proposal, facing cue, hands matched
either way) draws like Tracker.step: S = 1 gives the same particles and estimates."""

import numpy as np
import pytest
import torch
from conftest import tiny_scene

from torchmocap.config import TrackConfig, replace_path
from torchmocap.sources import open_sequence
from torchmocap.tracking.batch import BatchTracker
from torchmocap.tracking.tracker import Tracker

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def _tracker(seq):
    cfg = replace_path(TrackConfig(), "filter.particles", 80)
    for key, value in (("tracker.init_frames", 6), ("compute.chunk_particles", 16), ("compute.device", "cpu"),
                       ("tracker.turn_proposal_fraction", 0.2), ("cues.facing_weight", 2.0),
                       ("cues.hand_matching", "either")):
        cfg = replace_path(cfg, key, value)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    tracker.likelihood.use_fast_path = False  # as BatchTracker's (tests/tracking/test_batch_tracker.py)
    return tracker


def test_one_sequence_with_the_switches_on_reproduces_the_tracker(tmp_path_factory):
    seq = open_sequence(tiny_scene(tmp_path_factory, "wave"))
    serial, lead = _tracker(seq), _tracker(seq)
    assert serial.turn_proposal is not None
    batch = BatchTracker([lead])
    evidence = []
    for f in seq.frames(0, 10):
        a = serial.step(f.left, f.right, f.index, f.time_s)
        (b,) = batch.step([(f.left, f.right)], f.index, f.time_s)
        evidence.append(serial.facing(serial.image_maps(np.stack((f.left, f.right))), a.blobs))
        assert (a.state, a.index) == (b.state, b.index)
        torch.testing.assert_close(b.q, a.q, rtol=0, atol=1e-4, equal_nan=True)
    assert all(e is not None for e in evidence)  # the cue is on
    torch.testing.assert_close(batch.q[0], serial.q, rtol=0, atol=1e-3)
