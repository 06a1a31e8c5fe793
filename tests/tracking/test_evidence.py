"""States that are true: a sequence without a person never reaches ``tracking`` and writes no
coordinates; swapped cameras and a shirt that is not in the image stop the run with a message;
a shirt of another colour is found by itself."""

import colorsys
import csv
import shutil

import cv2
import numpy as np
import pytest
import torch

from conftest import tiny_scene
from torchmocap.config import TrackConfig, replace_path
from torchmocap.geometry.calib_io import save_calib
from torchmocap.imaging.colors import learn_colors
from torchmocap.outputs import RunWriter
from torchmocap.outputs.reader import read_joints, read_poses
from torchmocap.sources import SequenceError, open_sequence
from torchmocap.synth.scene import make_scene
from torchmocap.synth.scene_build import build_scene, load_scene_motion
from torchmocap.synth.scene_config import SceneConfig
from torchmocap.track import main as track_main
from torchmocap.tracking.evidence import CamerasSwapped, ShirtNotFound
from torchmocap.tracking.tracker import Tracker

W, H, FRAMES = 160, 120, 30


def _config(particles=60, **tracker):
    cfg = replace_path(replace_path(TrackConfig(), "filter.particles", particles), "compute.device", "cpu")
    for key, value in tracker.items():
        cfg = replace_path(cfg, f"tracker.{key}", value)
    return cfg


@pytest.fixture(scope="module")
def empty_room(tmp_path_factory):
    """A cluttered 160 x 120 room with nobody in it (the renderer's scene without the body), as a
    sequence folder."""
    cfg = SceneConfig.for_level("cluttered", width=W, height=H, seconds=FRAMES / 30.0, seed=1)
    scene = build_scene(cfg, load_scene_motion("procedural:wave", cfg))
    scene.primitives = lambda ft: [d.primitive(ft / cfg.fps) for d in scene.distractors]  # the room only
    out = tmp_path_factory.mktemp("empty") / "room"
    for side in ("left", "right"):
        (out / side).mkdir(parents=True)
    for i in range(FRAMES):
        for side, img in zip(("left", "right"), scene.render_frame(i)):
            cv2.imwrite(str(out / side / f"{i:06d}.png"), img[..., ::-1])
    save_calib(scene.rig, out / "calib.yaml")
    return out


@pytest.fixture(scope="module")
def wave(tmp_path_factory):
    return tiny_scene(tmp_path_factory, "wave")


@pytest.fixture(scope="module")
def red_scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("red") / "wave"
    make_scene("procedural:wave", "clean", 1.0, 3, out, width=W, height=H, shirt_rgb=(200, 40, 40))
    return out


def _noise_frames(n=FRAMES, seed=0):
    rng = np.random.default_rng(seed)
    return [(rng.integers(0, 256, (H, W, 3), dtype=np.uint8), rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
            for _ in range(n)]


def _assert_no_estimates(results):
    assert [r.state for r in results] == ["searching"] * len(results)
    for r in results:
        assert not r.has_estimate and r.confidence == 0.0
        assert torch.isnan(r.q).all() and torch.isnan(r.keypoints_mm).all()


def test_noise_never_tracks(empty_room):
    """Pure noise with configured colours: no person, so no frame initialises or tracks (the
    noise's shirt-coloured speckle never forms a region of human size with a face above it)."""
    rig = open_sequence(empty_room).rig
    tracker = Tracker(_config(learn_colors=False), rig)
    results = [tracker.step(left, right, i) for i, (left, right) in enumerate(_noise_frames())]
    _assert_no_estimates(results)
    assert "no person in view" in results[-1].note


def test_noise_confidence_is_low_even_when_started(empty_room):
    """Forced to start on noise (``init_needs_person`` off), the filter runs, but the estimate's
    confidence stays below ``tracker.tracking_confidence``: no frame is ``tracking``."""
    rig = open_sequence(empty_room).rig
    tracker = Tracker(_config(learn_colors=False, init_needs_person=False, init_frames=5), rig)
    results = [tracker.step(left, right, i) for i, (left, right) in enumerate(_noise_frames())]
    assert all(r.has_estimate for r in results)
    assert max(r.confidence for r in results) < 0.2
    # start-up (5 frames), lost (tracker.lost_frames = 15), the search restarted, lost again
    assert [r.state for r in results] == ((["searching"] * 5 + ["lost"] * 15) * 2)[:FRAMES]
    assert tracker.reinitialisations == 1


def test_empty_room_never_tracks(empty_room):
    seq = open_sequence(empty_room)
    tracker = Tracker(_config(learn_colors=False), seq.rig)
    _assert_no_estimates(list(tracker.run(seq.frames())))


def test_empty_room_stops_naming_the_colours_tool(empty_room):
    """Learning the colours on a room with nobody in it finds no shirt: the run stops after
    ``tracker.learn_colors_frames`` frames, all ``searching``, with the colours tool named."""
    seq = open_sequence(empty_room)
    tracker = Tracker(_config(learn_colors_frames=4), seq.rig)
    frames = list(seq.frames(0, 4))
    results = [tracker.step(f.left, f.right, f.index) for f in frames[:3]]
    _assert_no_estimates(results)
    with pytest.raises(ShirtNotFound, match=r"python -m torchmocap\.colors .*--shirt-box"):
        tracker.step(frames[3].left, frames[3].right, 3)
    assert issubclass(ShirtNotFound, SequenceError)  # a user error: one line, exit code 2


def test_track_command_reports_no_shirt(empty_room, tmp_path, capsys):
    assert track_main([str(empty_room), "--out", str(tmp_path / "out"), "--particles", "40", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "python -m torchmocap.colors" in err and "Traceback" not in err


@pytest.mark.parametrize("learn", [True, False])
def test_swapped_cameras_stop(wave, learn):
    """Left and right images swapped: the shirt region triangulates behind the rig (negative
    disparity) and the run stops within ``tracker.swap_check_frames`` frames."""
    seq = open_sequence(wave)
    tracker = Tracker(_config(learn_colors=learn), seq.rig, seq.subject, seq.fps)
    frames = list(seq.frames(0, 3))
    with pytest.raises(CamerasSwapped, match="left and right seem swapped") as info:
        for f in frames:
            tracker.step(f.right, f.left, f.index)
    assert f.index == 2  # after three frames in a row, not on the first
    assert "negative disparity" in str(info.value)
    # the same frames the right way round start at once
    tracker = Tracker(_config(learn_colors=learn), seq.rig, seq.subject, seq.fps)
    assert tracker.step(frames[0].left, frames[0].right, 0).has_estimate


def test_track_command_reports_swapped_folders(wave, tmp_path, capsys):
    seq = tmp_path / "swapped"
    shutil.copytree(wave, seq)
    (seq / "left").rename(seq / "tmp")
    (seq / "right").rename(seq / "left")
    (seq / "tmp").rename(seq / "right")
    assert track_main([str(seq), "--out", str(tmp_path / "out"), "--particles", "40", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "left and right seem swapped" in err and "Traceback" not in err


def test_red_shirt_is_found_by_itself(red_scene):
    """A red shirt and the default (blue) configuration: the tracker takes red, says so once,
    and tracks."""
    seq = open_sequence(red_scene)
    cfg = _config(particles=500)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    results = list(tracker.run(seq.frames()))
    h_min, h_max = tracker.image_line.config.shirt_hsi[:2]
    hue = 360.0 * colorsys.rgb_to_hsv(200 / 255, 40 / 255, 40 / 255)[0]  # 0 deg: the rendered shirt's hue
    inside = (h_min <= hue <= h_max) if h_min <= h_max else (hue >= h_min or hue <= h_max)
    assert inside, (h_min, h_max)
    assert "red" in tracker.color_note and "not the configured blue" in tracker.color_note
    assert cfg.imaging.shirt_hsi[:2] == (200.0, 250.0)  # the configuration was blue
    # the colours tool's automatic learning on the first frame gives the same shirt interval
    assert tracker.image_line.config.shirt_hsi == learn_colors(seq[0].left, imaging=cfg.imaging).shirt_hsi
    err = np.linalg.norm(np.stack([r.keypoints_mm.numpy() for r in results]) - seq.truth_joints_mm, axis=-1).mean(-1)
    # 160 x 120, N = 500, the hand blobs mostly not found: seeds 0-2 give 171, 87, 116 mm (N = 200:
    # 310, 122, 101; one seed in three starts with an arm 1 m off and never sees its hand)
    assert results[0].has_estimate and np.median(err[10:]) < 250.0, err.round()
    assert sum(r.state == "tracking" for r in results[10:]) >= 10


def test_configured_colour_not_in_the_image_never_starts(red_scene):
    """The configured blue on a red shirt, learning off: no shirt region, no start, no estimate."""
    seq = open_sequence(red_scene)
    tracker = Tracker(_config(learn_colors=False), seq.rig, seq.subject, seq.fps)
    _assert_no_estimates([tracker.step(f.left, f.right, f.index) for f in seq.frames(0, 5)])


def test_red_shirt_note_reaches_the_summary_once(red_scene, tmp_path):
    from torchmocap.pipeline import track_sequence

    seq = open_sequence(red_scene)
    tracker = Tracker(_config(particles=40), seq.rig, seq.subject, seq.fps)
    frames = list(seq.frames(0, 2))
    tracker.step(frames[0].left, frames[0].right, 0)
    note = tracker.take_color_note()
    assert note is not None and note.startswith("shirt colour: red")
    tracker.step(frames[1].left, frames[1].right, 1)
    assert tracker.take_color_note() is None  # said once
    summary = track_sequence(red_scene, tmp_path / "out", _config(particles=40), max_frames=2, quiet=True)
    assert summary["colors"].startswith("shirt colour: red")


def test_writer_leaves_frames_without_estimate_empty(empty_room, tmp_path):
    """joints.csv and poses.csv: a frame without an estimate has empty cells, every row its
    state; the reader gives NaN there."""
    seq = open_sequence(empty_room)
    tracker = Tracker(_config(learn_colors=False), seq.rig)
    frames = list(seq.frames(0, 2))
    results = [tracker.step(frames[0].left, frames[0].right, 0), tracker.missing_result(1, 1 / 30)]
    with RunWriter(tmp_path, tracker.model.dof_names, tracker.model.keypoint_names) as w:
        for r in results:
            w.write(r)
    with open(tmp_path / "joints.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "joint", "x_mm", "y_mm", "z_mm", "state"]
    assert len(rows) == 1 + 2 * tracker.model.K
    assert all(r[2:5] == ["", "", ""] for r in rows[1:])
    assert [r[5] for r in rows[1:]] == ["searching"] * tracker.model.K + ["missing"] * tracker.model.K
    poses = read_poses(tmp_path / "poses.csv")
    assert poses.state == ["searching", "missing"] and np.isnan(poses.q).all()
    assert np.isnan(read_joints(tmp_path / "joints.csv", poses.frames, tracker.model.keypoint_names)).all()


def test_batch_rows_without_a_person_rest(wave):
    """BatchTracker: a row of noise stays ``searching`` without an estimate while the row beside
    it starts on its person; that row equals the serial tracker's run."""
    from torchmocap.tracking import BatchTracker

    seq = open_sequence(wave)
    cfg = _config(particles=40, learn_colors=False, init_frames=2)
    batch = BatchTracker([Tracker(cfg, seq.rig, seq.subject, seq.fps) for _ in range(2)])
    serial = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    # BatchTracker evaluates the reference likelihood path; the fast path agrees to ~1e-5 (here
    # 1.5e-5 with the torso depth cue), enough to flip a resampling draw (tests/tracking/test_batch_tracker.py)
    serial.likelihood.use_fast_path = False
    noise = _noise_frames(4)
    for f, (nl, nr) in zip(seq.frames(0, 4), noise):
        person, empty = batch.step([(f.left, f.right), (nl, nr)], f.index)
        alone = serial.step(f.left, f.right, f.index)
        assert person.has_estimate and person.state == alone.state
        torch.testing.assert_close(person.q, alone.q, rtol=0, atol=1e-4)
        assert empty.state == "searching" and not empty.has_estimate
    assert batch.trackers[1].state.q is None


def test_only_a_region_at_a_person_distance_behind_the_cameras_says_swapped():
    """Swapped images put the shirt behind the cameras at the person's distance; a region far
    behind them (a disparity of a few pixels: two different regions of the shirt's colour
    matched across the images, as in dense clutter) is no evidence of a swap."""
    import torch

    from torchmocap.blobs import ShirtAnchor
    from torchmocap.tracking.config import TrackerConfig
    from torchmocap.tracking.evidence import looks_swapped

    t = TrackerConfig()
    near, far = t.person_depth_range_mm
    f_px, baseline_mm = 390.0, 110.0

    def anchor(disparity_px):
        depth = f_px * baseline_mm / disparity_px
        return ShirtAnchor(torch.zeros(3), torch.zeros(3), depth, disparity_px=disparity_px)

    assert looks_swapped(anchor(-17.0), t)  # 2.5 m behind: the images of a person 2.5 m away, swapped
    assert not looks_swapped(anchor(17.0), t)  # in front: no swap
    assert not looks_swapped(anchor(-2.7), t)  # 15.9 m behind: beyond any person distance
    assert -f_px * baseline_mm / -2.7 > far and near < f_px * baseline_mm / 17.0 < far
    assert not looks_swapped(None, t)


@pytest.mark.parametrize("face_u_right, problem", [(143.0, None), (141.5, None), (150.0, "not at the shirt's depth"),
                                                   (163.0, "not at the shirt's depth")])
def test_a_face_blob_must_lie_at_the_shirts_depth(face_u_right, problem):
    """A person's face is within ~0.2 m of the chest, under 1 px of disparity at 2.5 m on the
    paper's rig; a skin-coloured patch matched to a wrong partner (here 20 px off: behind the
    cameras) is no face above the shirt."""
    from torchmocap.blobs import BlobObservation, ShirtAnchor
    from torchmocap.body import SubjectMeasurements
    from torchmocap.tracking.config import TrackerConfig
    from torchmocap.tracking.evidence import person_problem

    f_px, baseline_mm, depth_mm = 390.0, 110.0, 2500.0
    disparity = f_px * baseline_mm / depth_mm  # 17.2 px
    s = SubjectMeasurements()
    top = torch.tensor([0.0, -250.0, depth_mm])
    anchor = ShirtAnchor(top, torch.tensor([0.0, 230.0, depth_mm]), depth_mm, width_mm=420.0,
                         disparity_px=disparity)
    present = torch.tensor([True, False, False])
    centroids = torch.zeros(3, 2, 2)
    centroids[0, 0] = torch.tensor([160.0, 60.0])
    centroids[0, 1] = torch.tensor([face_u_right, 60.0])
    blobs = BlobObservation(torch.zeros(3, 3), present, centroids, torch.full((3, 2), 200.0))
    got = person_problem(anchor, blobs, s, TrackerConfig())
    if problem is None:
        assert got is None, got
    else:
        assert got is not None and problem in got
