"""BatchTracker: S sequences in one batched filter behave like S Trackers run one by one."""

import numpy as np
import pytest
from conftest import TINY_SCENES as SCENES, tiny_scene
import torch

from torchmocap.tracking.batch import BatchTracker, batch_key
from torchmocap.config import ConfigError, TrackConfig, replace_path
from torchmocap.sources import open_sequence
from torchmocap.metrics import per_frame_error_mm
from torchmocap.tracking.tracker import Tracker





@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return {name: open_sequence(tiny_scene(tmp_path_factory, name)) for name in SCENES}


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def _cfg(particles, seed=0, init_frames=None, adaptive_noise_mm=0.0, torso_cue=False):
    cfg = replace_path(TrackConfig(), "filter.particles", particles)
    cfg = replace_path(replace_path(cfg, "cues.torso_depth", torso_cue), "cues.torso_outlier_nats", 4.5 if torso_cue else 0.0)
    cfg = replace_path(cfg, "tracker.adaptive_noise_mm", adaptive_noise_mm)
    if init_frames is not None:  # a short search phase: reach tracking within a few frames
        cfg = replace_path(cfg, "tracker.init_frames", init_frames)
    cfg = replace_path(cfg, "compute.chunk_particles", 16)  # the Tracker's own chunks must not split rows
    return replace_path(replace_path(cfg, "compute.device", "cpu"), "tracker.seed", seed)


def _tracker(seq, particles, seed=0, init_frames=None, adaptive_noise_mm=0.0, torso_cue=False):
    tracker = Tracker(_cfg(particles, seed, init_frames, adaptive_noise_mm, torso_cue), seq.rig, seq.subject, seq.fps)
    # BatchTracker evaluates the reference likelihood path (its maps are per sequence); the
    # serial tracker it is compared with draw for draw must too: the fast path's values agree
    # to ~1e-5, enough to flip a resampling draw now and then
    tracker.likelihood.use_fast_path = False
    return tracker


def _errors(results, seq):
    est = np.stack([r.keypoints_mm.numpy() for r in results])
    return per_frame_error_mm(est, seq.truth_joints_mm[:len(results)])


@pytest.mark.parametrize("amplified", [False, True])
def test_one_sequence_reproduces_the_tracker(scenes, amplified):
    """S = 1 draws the same random numbers in the same order as Tracker.step: same particles,
    estimates and states, through initialisation, the switch to tracking and a missing frame
    (and with a per-DOF adaptive amplification, here a fixed one: the tiny scene's hands are
    too small to be found)."""
    seq = scenes["wave"]
    frames = list(seq.frames(0, 12))
    mm = 150.0 if amplified else 0.0
    serial = _tracker(seq, 80, init_frames=6, adaptive_noise_mm=mm)
    lead = _tracker(seq, 80, init_frames=6, adaptive_noise_mm=mm)
    if amplified:
        for t in (serial, lead):
            t.adaptive_amplification = lambda blobs: torch.linspace(1.0, 3.0, t.model.D)
    batch = BatchTracker([lead])
    for f in frames:
        left, right = (None, None) if f.index == 3 else (f.left, f.right)
        a = serial.step(left, right, f.index, f.time_s)
        (b,) = batch.step([(left, right)], f.index, f.time_s)
        assert (a.state, a.index) == (b.state, b.index)
        torch.testing.assert_close(b.q, a.q, rtol=0, atol=1e-5, equal_nan=True)  # NaN: no estimate
        torch.testing.assert_close(b.keypoints_mm, a.keypoints_mm, rtol=0, atol=1e-3, equal_nan=True)
        assert b.confidence == pytest.approx(a.confidence, abs=1e-5)
        assert torch.equal(a.blobs.present, b.blobs.present)
    assert a.state == "tracking"
    torch.testing.assert_close(batch.q[0], serial.q, rtol=0, atol=1e-4)


def test_one_sequence_reproduces_the_tracker_with_the_torso_depth_cue(scenes):
    """The torso depth cue batched (each row's measurement, ``TorsoRows``) draws as the serial
    tracker does, on frames with and without a measured band."""
    seq = scenes["wave"]
    serial = _tracker(seq, 80, init_frames=4, torso_cue=True)
    batch = BatchTracker([_tracker(seq, 80, init_frames=4, torso_cue=True)])
    measured = []
    measure = serial.measure_torso
    serial.measure_torso = lambda maps: measured.append(measure(maps)) or measured[-1]
    for f in seq.frames(0, 10):
        left, right = (None, None) if f.index == 5 else (f.left, f.right)
        a = serial.step(left, right, f.index, f.time_s)
        (b,) = batch.step([(left, right)], f.index, f.time_s)
        assert a.state == b.state
        torch.testing.assert_close(b.q, a.q, rtol=0, atol=1e-5, equal_nan=True)
    assert sum(m is not None for m in measured) >= 5  # the cue was on most frames
    torch.testing.assert_close(batch.q[0], serial.q, rtol=0, atol=1e-4)


def test_two_sequences_track_like_serial(scenes):
    """Two sequences in one batch (S = 2) track to errors like those of the two runs one by one.

    Threshold: at N = 120 the error over the last 10 of 24 frames of one run spreads by ~40 mm (std)
    from seed to seed on these scenes, and now and then a run loses the person on these tiny
    1 s scenes (one of 8 runs at 409 mm): each mode runs 2 seeds, so the mean over the two
    sequences and seeds of one mode has a standard error of ~20 mm and the difference of the
    two modes' means ~28 mm; 120 mm is 4 of those. ``tests/evaluation/test_suite.py`` compares 4 runs
    per mode.
    """
    names, n, T = ("wave", "turn"), 120, 24
    frames = {name: list(scenes[name].frames(0, T)) for name in names}
    err_b, err_s = [], []
    for seed in (0, 1):
        batch = BatchTracker([_tracker(scenes[name], n, seed) for name in names])
        batched = [[], []]
        for i in range(T):
            for k, r in enumerate(batch.step([(frames[name][i].left, frames[name][i].right) for name in names], i)):
                batched[k].append(r)
        assert batch.q.shape == (2, n, batch.D)
        assert all(r.state == "tracking" for k in range(2) for r in batched[k][20:])  # init_frames = 20
        err_b.append([_errors(batched[k], scenes[name])[-10:].mean() for k, name in enumerate(names)])
        err_s.append([_errors(list(_tracker(scenes[name], n, seed).run(frames[name])), scenes[name])[-10:].mean()
                      for name in names])
    err_b, err_s = np.array(err_b).mean(0), np.array(err_s).mean(0)  # per sequence, over the seeds
    assert err_b.max() < 400.0, (err_b.round(), err_s.round())  # both near the person (the filter ran)
    assert abs(err_b.mean() - err_s.mean()) < 120.0, (err_b.round(), err_s.round())


def test_rows_in_different_phases_and_lengths(scenes):
    """A row re-initialised mid-run searches (annealed filter) while the others track, in the
    same frame; a sequence that has ended rests (None)."""
    seq = scenes["wave"]
    # 200 particles: with 40 the confidence of a 160 x 120 frame hovers at the loss threshold
    batch = BatchTracker([_tracker(seq, 200, s, init_frames=3) for s in range(3)])
    frames = list(seq.frames(0, 8))
    for f in frames[:4]:
        out = batch.step([(f.left, f.right)] * 3, f.index)
    assert all(r.state == "tracking" for r in out)
    batch.trackers[1].state.q = None  # as the Tracker does after a loss
    q_before = batch.q[2].clone()
    f = frames[4]
    out = batch.step([(f.left, f.right), (f.left, f.right), None], f.index)
    assert out[0].state == "tracking" and out[2] is None
    assert out[1].has_estimate and out[1].state == ("tracking" if out[1].confidence >= 0.2 else "searching")
    assert batch.trackers[1].state.frames_since_init == 1 and batch.trackers[0].state.frames_since_init == 5
    assert torch.equal(batch.q[2], q_before)  # the ended row did not move
    for f in frames[5:7]:
        out = batch.step([(f.left, f.right), (f.left, f.right), None], f.index)
    assert out[1].state in ("searching", "tracking") and out[0].state == "tracking"  # start-up: never lost
    assert batch.trackers[1].state.q is not None and batch.trackers[1].state.log_w is not None
    assert np.isfinite(out[1].keypoints_mm.numpy()).all()


def test_chunked_likelihood_equals_one_call(scenes):
    """Chunks of the particles of all rows (chunk_particles) give the same particles."""
    seq = scenes["wave"]
    a = BatchTracker([_tracker(seq, 40, s, init_frames=2) for s in range(2)])
    b = BatchTracker([_tracker(seq, 40, s, init_frames=2) for s in range(2)], chunk_particles=30)  # 15 + 15 + 10
    for f in seq.frames(0, 4):
        ra, rb = a.step([(f.left, f.right)] * 2, f.index), b.step([(f.left, f.right)] * 2, f.index)
        torch.testing.assert_close(b.q, a.q, rtol=0, atol=1e-4)
        assert [r.state for r in ra] == [r.state for r in rb]
    with pytest.raises(ValueError, match="chunk_particles"):
        BatchTracker([_tracker(seq, 40)], chunk_particles=0)


def test_incompatible_trackers_are_refused(scenes):
    a = _tracker(scenes["wave"], 50)
    assert batch_key(a) == batch_key(_tracker(scenes["turn"], 50, seed=7))  # same subject and rig
    with pytest.raises(ConfigError, match="differ"):
        BatchTracker([a, _tracker(scenes["wave"], 60)])
    part = replace_path(_cfg(50), "tracker.partitioned", True)
    with pytest.raises(ConfigError, match="partitioned"):
        BatchTracker([Tracker(part, scenes["wave"].rig, scenes["wave"].subject, scenes["wave"].fps)])
    with pytest.raises(ValueError, match="2 entries"):
        BatchTracker([a, _tracker(scenes["wave"], 50, 1)]).step([None])
