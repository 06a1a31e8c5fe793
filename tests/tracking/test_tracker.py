"""The tracker end to end on a small rendered scene, and the CLI's outputs and errors."""

import json

import numpy as np
import torch
import pytest

from torchmocap.config import TrackConfig, replace_path
from torchmocap.sources import open_sequence
from torchmocap.metrics import per_frame_error_mm
from torchmocap.synth.scene import make_scene
from torchmocap.track import main
from torchmocap.tracking.tracker import Tracker


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene") / "wave"
    make_scene("procedural:wave", "clean", 1.5, 0, out)
    return out


def test_tracker_initialises_itself_and_converges(scene):
    seq = open_sequence(scene)
    cfg = replace_path(TrackConfig(), "filter.particles", 400)
    cfg = replace_path(cfg, "compute.device", "cpu")
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    results = list(tracker.run(seq.frames()))
    est = np.stack([r.keypoints_mm.numpy() for r in results])
    err = per_frame_error_mm(est, seq.truth_joints_mm)
    # no pose given: the first estimate comes from the particle cloud around the shirt, on the first frame
    assert results[0].has_estimate and results[0].state in ("searching", "tracking")
    assert all(r.state == ("tracking" if r.confidence >= 0.2 else "searching" if i < 20 else "lost")
               for i, r in enumerate(results))
    # seeds 0-2 gave medians of 60-65 mm over frames 10-44 (first frame: 210-250 mm)
    assert np.median(err[10:]) < 100.0, err.round()
    assert np.median(err[10:]) < 0.6 * err[0]


def test_chunked_likelihood_equals_the_whole_batch(scene):
    import torch

    seq = open_sequence(scene)
    frame = seq[3]
    base = replace_path(TrackConfig(), "compute.device", "cpu")
    values = {}
    for chunk in (0, 128):  # 0: all at once
        # chunk 128: 128 particles a call on the reference path, 100 000 points (47 particles) on the fast one
        cfg = replace_path(replace_path(base, "compute.chunk_particles", chunk), "compute.fast_chunk_points",
                           100000 if chunk else 0)
        tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
        maps = tracker.image_line(torch.from_numpy(np.stack((frame.left, frame.right))).permute(0, 3, 1, 2))
        blobs = tracker.blob_search.detector(maps.skin)
        gen = torch.Generator().manual_seed(0)
        q = tracker.model.rest_pose + 0.05 * torch.randn(300, tracker.model.D, generator=gen)
        q[:, :3] = torch.from_numpy(seq.truth_poses[1][3, :3]).float()  # at the person's root
        for fast in (True, False):
            tracker.likelihood.use_fast_path = fast
            values[chunk, fast] = tracker.likelihood.make(maps, blobs)(q)
    for fast in (True, False):
        assert values[0, fast].shape == (300,) and float(values[0, fast].std()) > 0.1  # particles differ
        torch.testing.assert_close(values[128, fast], values[0, fast], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("likelihood", ["eq6+eq9", "eq2", "eq9"])
def test_fast_path_likelihood_equals_the_reference_path(scene, likelihood):
    import torch

    seq = open_sequence(scene)
    frame = seq[3]
    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "cues.likelihood", likelihood)
    tracker = Tracker(replace_path(replace_path(cfg, "compute.chunk_particles", 128), "compute.fast_chunk_points", 100000),
                      seq.rig, seq.subject, seq.fps)
    assert tracker.likelihood.use_fast_path
    maps = tracker.image_line(torch.from_numpy(np.stack((frame.left, frame.right))).permute(0, 3, 1, 2))
    blobs = tracker.blob_search.detector(maps.skin)
    gen = torch.Generator().manual_seed(1)
    q = tracker.model.rest_pose + 0.1 * torch.randn(300, tracker.model.D, generator=gen)
    q[:, :3] = torch.from_numpy(seq.truth_poses[1][3, :3]).float() + 100 * torch.randn(300, 3, generator=gen)
    q[:5, 0] += 1500.0  # partly outside the image
    fast = tracker.likelihood.make(maps, blobs)(q)
    tracker.likelihood.use_fast_path = False
    reference = tracker.likelihood.make(maps, blobs)(q)
    assert float(reference.std()) > 0.1
    torch.testing.assert_close(fast, reference, rtol=1e-5, atol=2e-4)
    # q that needs gradients (refinement) takes the differentiable reference path
    tracker.likelihood.use_fast_path = True
    q_grad = q[:20].clone().requires_grad_(True)
    tracker.likelihood.make(maps, blobs)(q_grad).sum().backward()
    assert q_grad.grad is not None and bool(q_grad.grad.abs().sum() > 0)


def test_cli_writes_outputs_frame_by_frame(scene, tmp_path):
    out = tmp_path / "run"
    rc = main([str(scene), "--out", str(out), "--particles", "100", "--max-frames", "6", "--quiet",
               "--device", "cpu", "--overlay"])
    assert rc == 0
    poses = (out / "poses.csv").read_text().strip().splitlines()
    joints = (out / "joints.csv").read_text().strip().splitlines()
    assert len(poses) == 1 + 6 and len(joints) == 1 + 6 * 11
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 6 and "mpjpe_mm" in summary["metrics"]
    assert (out / "config.yaml").exists() and (out / "overlay.mp4").stat().st_size > 0


def test_cli_bad_inputs_give_one_clear_error(scene, tmp_path, capsys):
    missing = tmp_path / "nothing"
    missing.mkdir()
    assert main([str(missing), "--out", str(tmp_path / "o1"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "calib" in err and "Traceback" not in err
    bad_cfg = tmp_path / "bad.yaml"
    bad_cfg.write_text("filter:\n  particlez: 3\n")
    assert main([str(scene), "--out", str(tmp_path / "o2"), "--config", str(bad_cfg), "--quiet"]) == 2
    assert "filter.particlez" in capsys.readouterr().err


def test_compile_failure_falls_back_to_eager_with_one_warning(monkeypatch):
    import torch

    from torchmocap.tracking import compute as tracker_module

    def broken_compile(fn, dynamic=False):
        def compiled(*args):
            raise RuntimeError("no C++ compiler")
        return compiled

    monkeypatch.setattr(torch, "compile", broken_compile)
    fn = tracker_module.compiled_or_eager(lambda x: x + 1)
    with pytest.warns(UserWarning, match="compute.compile: torch.compile failed"):
        assert fn(1) == 2
    assert fn(2) == 3  # eager from then on, no second warning


def test_compiled_function_errors_after_a_good_first_call_are_not_swallowed(monkeypatch):
    import torch

    from torchmocap.tracking import compute as tracker_module

    monkeypatch.setattr(torch, "compile", lambda fn, dynamic=False: fn)  # "compiles" fine
    calls = []

    def fn(x):
        calls.append(x)
        if x < 0:
            raise ValueError("bad input")
        return x

    wrapped = tracker_module.compiled_or_eager(fn)
    assert wrapped(1) == 1
    with pytest.raises(ValueError, match="bad input"):
        wrapped(-1)  # a real error, not a compile failure: raised, no fallback, no warning
    assert calls == [1, -1]


def test_split_particles_gives_equal_blocks_within_the_chunk():
    import torch

    from torchmocap.tracking.likelihood import split_particles

    q = torch.arange(1000.0)[:, None]
    assert [len(p) for p in split_particles(q, 521)] == [500, 500]
    assert [len(p) for p in split_particles(q, 300)] == [250, 250, 250, 250]
    assert len(split_particles(q, 0)) == 1 and len(split_particles(q, 1000)) == 1
    assert torch.equal(torch.cat(split_particles(q, 333)), q)


def test_adaptive_noise_amplifies_each_arm_by_its_hand_blob_distance():
    from torchmocap.geometry.camera import StereoRig
    from torchmocap.blobs import BlobObservation

    cfg = replace_path(replace_path(TrackConfig(), "tracker.adaptive_noise_mm", 150.0), "filter.amplification", 1.5)
    tracker = Tracker(cfg, StereoRig.paper_default(320, 240))
    assert tracker.adaptive_amplification(BlobObservation.missing()) == 1.5  # no estimate yet
    tracker.state.last_estimate = tracker.model.rest_pose.clone()
    predicted = tracker.blob_search.predicted_points(tracker.last_estimate).double()
    offsets = torch.tensor([[0.0, 0.0, 600.0], [0.0, 300.0, 0.0], [0.0, 0.0, 900.0]], dtype=torch.float64)
    blobs = BlobObservation((predicted + offsets).float(), torch.tensor([True, True, True]),
                            torch.zeros(3, 2, 2), torch.zeros(3, 2))
    amp = tracker.adaptive_amplification(blobs)
    names = tracker.model.dof_names
    for i, name in enumerate(names):
        want = 1.5 * (2.0 if name.startswith("left_") else 3.0 if name.startswith("right_") else 1.0)  # 300/150; 900/150 capped at 3
        assert float(amp[i]) == pytest.approx(want), name
    missing_right = BlobObservation(blobs.positions_mm, torch.tensor([True, True, False]), blobs.centroids_px, blobs.areas_px)
    amp = tracker.adaptive_amplification(missing_right)
    assert float(amp[names.index("right_elbow")]) == pytest.approx(1.5)


def test_shoulder_pair_prior_against_the_formula():
    from torchmocap.geometry.camera import StereoRig

    cfg = replace_path(replace_path(TrackConfig(), "tracker.shoulder_pair_limit_rad", 1.2),
                       "tracker.shoulder_pair_sigma_rad", 0.15)
    tracker = Tracker(cfg, StereoRig.paper_default(320, 240))
    names = tracker.model.dof_names
    q = torch.zeros(4, tracker.model.D)
    q[:, names.index("root_pitch")] = 0.1
    q[1, names.index("left_shoulder_flex")], q[1, names.index("left_shoulder_abd")] = 2.7, 2.5
    q[2, names.index("right_shoulder_flex")], q[2, names.index("right_shoulder_abd")] = 2.9, 0.3  # one large: free
    q[3, names.index("left_shoulder_flex")], q[3, names.index("left_shoulder_abd")] = 1.3, 1.4
    upright = -0.5 * (0.1 / 0.2) ** 2
    want = [upright, upright - 0.5 * ((2.5 - 1.2) / 0.15) ** 2, upright, upright - 0.5 * ((1.3 - 1.2) / 0.15) ** 2]
    np.testing.assert_allclose(tracker.likelihood.log_prior(q).double().numpy(), want, rtol=1e-5)
    off = Tracker(TrackConfig(), StereoRig.paper_default(320, 240))
    np.testing.assert_allclose(off.likelihood.log_prior(q).numpy(), [upright] * 4, rtol=1e-6)


def test_fallback_blobs_skip_regions_the_local_search_took(monkeypatch):
    """A globally matched blob on the pixels of one the local search found (matched to another
    partner: elsewhere in depth) is not given to a missing row; the same blob elsewhere is."""
    from torchmocap.tracking import blob_search as tracker_module
    from torchmocap.geometry.camera import StereoRig
    from torchmocap.blobs import BlobObservation
    from torchmocap.blobs.detection import MatchedBlobs

    rig = StereoRig.paper_default(320, 240)
    tracker = Tracker(TrackConfig(), rig)
    tracker.state.last_estimate = tracker.model.rest_pose.clone()
    predicted = tracker.blob_search.predicted_points(tracker.last_estimate)  # [3, 3] face, left hand, right hand
    left_hand = torch.tensor([0.0, 100.0, 2300.0], dtype=torch.float64)  # in front of the belly
    decoy = left_hand * 1.15  # on the left hand's left-camera ray, 345 mm deeper: its left pixels
    uv = rig.project(torch.stack((left_hand, decoy)))  # [2, 2 cameras, 2]
    assert (uv[0, 0] - uv[1, 0]).norm() < 1e-6
    local = BlobObservation(torch.stack((predicted[0], left_hand.float(), torch.zeros(3))),
                            torch.tensor([True, True, False]),
                            torch.stack((rig.project(predicted[0:1].double())[0].float(), uv[0].float(),
                                         torch.zeros(2, 2))), torch.zeros(3, 2))
    skin = torch.zeros(2, 1, 240, 320)

    def fallback(centroids_px):
        matched = MatchedBlobs(decoy[None], centroids_px[None], torch.full((1, 2), 100.0, dtype=torch.float64))
        monkeypatch.setattr(tracker_module, "matched_blobs", lambda skin, rig, config, first=None: matched)
        return tracker.blob_search._fallback_blobs(skin, predicted, local, tracker.last_estimate)

    # control: the decoy, 3D-far (> 150 mm) from the local left hand, is plausible for the right hand
    assert (decoy - left_hand).norm() > 150.0
    elsewhere = fallback(uv[1] + torch.tensor([[-30.0, 0.0], [-30.0, 0.0]], dtype=torch.float64))
    assert elsewhere.present.tolist() == [False, False, True]
    # on the local left hand's left-image pixels it is that region again: taken
    assert not fallback(uv[1]).present.any()
