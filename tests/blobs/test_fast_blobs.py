"""The fast blob stage (issue 17) against the code it replaced (``blob_reference``, kept as the
slow reference), OpenCV and the torch rig: the same blobs, centroids, matches and 3-D positions,
on random masks and on every frame of a rendered cluttered scene."""

import cv2
import numpy as np
import pytest
import torch

import blob_reference as ref
from torchmocap.blobs import BlobConfig, BlobObservation, attached_to_shirt, find_blobs, local_blobs, match_blobs
from torchmocap.blobs.components import component_stats
from torchmocap.blobs.host_rig import HostRig
from torchmocap.blobs.local_search import _component_near
from torchmocap.config import TrackConfig, replace_path
from torchmocap.geometry.camera import StereoRig
from torchmocap.tracking.tracker import Tracker

FIELDS = ("present", "centroids_px", "areas_px")


def _distorted_rig() -> StereoRig:
    """A 320 x 240 rig with lens distortion and a slightly rotated right camera."""
    K1 = [[390.0, 0.0, 161.3], [0.0, 390.4, 118.3], [0.0, 0.0, 1.0]]
    K2 = [[391.6, 0.0, 157.7], [0.0, 391.9, 120.7], [0.0, 0.0, 1.0]]
    R = cv2.Rodrigues(np.array([0.004, -0.0157, 0.0026]))[0]
    return StereoRig.create(K1, [-0.045, 0.03, 0.0006, -0.0004, 0.0], K2, [-0.04, 0.024, -0.0005, 0.0003, 0.0],
                            R, [-110.0, 0.8, -1.5], 320, 240)


def _blob_masks(rng, n_blobs: int, shift_px: float = 18.0, H: int = 240, W: int = 320):
    """``[2, 1, H, W]`` float masks of random ellipses, the right image's shifted left."""
    masks = np.zeros((2, H, W), np.uint8)
    for _ in range(n_blobs):
        u, v = rng.uniform(10, W - 10), rng.uniform(10, H - 10)
        axes = (int(rng.integers(2, 25)), int(rng.integers(2, 25)))
        angle = float(rng.uniform(0, 180))
        for c, du in enumerate((0.0, -shift_px * rng.uniform(0.7, 1.3))):
            cv2.ellipse(masks[c], (int(u + du), int(v + rng.integers(-1, 2))), axes, angle, 0, 360, 1, -1)
    noise = rng.random((2, H, W)) < 0.002  # single-pixel specks
    return torch.from_numpy((masks | noise).astype(np.float32))[:, None]


def _same(a: BlobObservation, b: BlobObservation) -> bool:
    """The same blobs: rows, centroids and areas bit for bit; 3-D positions to float32 rounding."""
    return all(torch.equal(getattr(a, f), getattr(b, f)) for f in FIELDS) and \
        torch.allclose(a.positions_mm, b.positions_mm, rtol=2e-7, atol=0.0)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_component_stats_equal_opencv_on_random_masks(connectivity):
    rng = np.random.default_rng(connectivity)
    masks = [np.zeros((7, 9), np.uint8), np.ones((5, 4), np.uint8), np.ones((1, 30), np.uint8)]
    masks += [(rng.random(tuple(rng.integers(1, 80, 2))) < rng.uniform(0.02, 0.8)).astype(np.uint8)
              for _ in range(200)]
    big = (rng.random((240, 320)) < 0.5).astype(np.uint8)
    masks += [big, big[37:101, 55:140]]  # a window of a larger image (not contiguous)
    for m in masks:
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(m, connectivity=connectivity,
                                                                      ltype=cv2.CV_32S)
        n2, labels2, stats2, centroids2 = component_stats(m, connectivity)
        assert n2 == n and np.array_equal(labels2, labels)
        assert np.array_equal(stats2[1:], stats[1:]) and np.array_equal(centroids2[1:], centroids[1:])


def test_host_rig_equals_the_torch_rig_and_opencv():
    rig = _distorted_rig()
    host = HostRig(rig)
    rng = np.random.default_rng(0)
    uv_l = rng.uniform([0.0, 0.0], [320.0, 240.0], (50, 2))
    uv_r = uv_l - np.stack((rng.uniform(5, 60, 50), rng.uniform(-3, 3, 50)), -1)
    for n in (1, 3, 50):  # the stopping rule depends on the points together: same sets on both sides
        tl, tr = torch.from_numpy(uv_l[:n]), torch.from_numpy(uv_r[:n])
        np.testing.assert_allclose(host.epipolar_distance(uv_l[:n], uv_r[:n]), rig.epipolar_distance(tl, tr).numpy(),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(host.triangulate(uv_l[:n], uv_r[:n]), rig.triangulate(tl, tr).numpy(),
                                   rtol=1e-13, atol=1e-9)
        np.testing.assert_allclose(host.left.undistort(uv_l[:n]), rig.left.undistort(tl).numpy(), rtol=0, atol=1e-15)
    # strong distortion at the corners: no convergence in 50 iterations, then the Newton steps
    strong = StereoRig.create(rig.left.K, [-0.5, -0.5, 0.05, 0.05, 0.0], rig.right.K, [0.0] * 5, np.eye(3),
                              [-110.0, 0.0, 0.0], 320, 240)
    corners = np.array([[0.0, 0.0], [319.0, 239.0], [0.0, 239.0], [160.0, 120.0]])
    np.testing.assert_allclose(HostRig(strong).left.undistort(corners),
                               strong.left.undistort(torch.from_numpy(corners)).numpy(), rtol=1e-12, atol=1e-12)
    # OpenCV's undistortion (its own iteration) as an independent reference
    K, D = rig.left.K.numpy(), rig.left.dist.numpy()[:5]
    cv = cv2.undistortPoints(uv_l[:, None], K, D,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15))[:, 0]
    np.testing.assert_allclose(host.left.undistort(uv_l), cv, rtol=0, atol=1e-9)


def test_find_and_match_blobs_equal_the_reference_on_random_masks():
    rig, rng = _distorted_rig(), np.random.default_rng(1)
    matched = 0
    for trial in range(60):
        skin = _blob_masks(rng, int(rng.integers(0, 9)))
        for c in range(2):
            a, b = find_blobs(skin[c]), ref.find_blobs(skin[c])
            assert torch.equal(a.centroids_px, b.centroids_px) and torch.equal(a.areas_px, b.areas_px)
            assert torch.equal(a.boxes_px, b.boxes_px)
        left, right = find_blobs(skin[0]), find_blobs(skin[1])
        for fast_rig in (rig, HostRig(rig)):
            il, ir, X = match_blobs(left, right, fast_rig)
            il0, ir0, X0 = ref.match_blobs(left, right, rig.to(dtype=torch.float64))
            assert torch.equal(il, il0) and torch.equal(ir, ir0), trial
            torch.testing.assert_close(X, X0, rtol=1e-13, atol=1e-9)
        matched += len(il)
    assert matched > 60  # the random masks do give matches


def test_component_near_equals_the_reference_on_random_windows():
    rng = np.random.default_rng(2)
    for _ in range(300):
        mask = (_blob_masks(rng, int(rng.integers(1, 6)), H=80, W=90)[0, 0].numpy() > 0.5).astype(np.uint8)
        whole = cv2.connectedComponents(mask, connectivity=8)[1]
        centre = rng.uniform([-5.0, -5.0], [95.0, 85.0])
        half, max_area, min_area = int(rng.integers(3, 30)), float(rng.uniform(50, 3000)), float(rng.uniform(0, 40))
        a = _component_near(mask, centre, half, max_area, min_area, whole)
        b = ref.component_near(mask, centre, half, max_area, min_area, whole)
        assert (a is None) == (b is None)
        if a is not None:
            assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[3] == b[3]
            assert all(np.array_equal(x, y) for x, y in zip(a[2], b[2]))


def test_attached_to_shirt_equals_the_whole_image_distance_transform():
    rng = np.random.default_rng(3)
    kept = dropped = 0
    for _ in range(200):
        shirt = torch.zeros(2, 1, 240, 320)
        for c in range(2):
            m = np.zeros((240, 320), np.uint8)
            for _ in range(int(rng.integers(0, 8))):
                x, y = int(rng.integers(0, 300)), int(rng.integers(0, 220))
                cv2.rectangle(m, (x, y), (x + int(rng.integers(2, 60)), y + int(rng.integers(2, 60))), 1, -1)
            shirt[c, 0] = torch.from_numpy(m.astype(np.float32))
        present = torch.from_numpy(rng.random(3) < 0.8)
        positions = torch.from_numpy(np.stack((rng.uniform(-500, 500, 3), rng.uniform(-500, 500, 3),
                                               rng.uniform(800, 5000, 3)), -1).astype(np.float32))
        centroids = rng.uniform([-3.0, -3.0], [323.0, 243.0], (3, 2, 2))
        for c in range(2):  # most near a shirt pixel: distances about the limit
            v, u = np.nonzero(shirt[c, 0].numpy())
            if len(u):
                pick = rng.integers(0, len(u), 3)
                centroids[:, c] = np.stack((u[pick], v[pick]), -1) + rng.normal(0.0, 20.0, (3, 2))
        centroids = torch.from_numpy(centroids.astype(np.float32))
        blobs = BlobObservation(positions, present, centroids, torch.ones(3, 2)).only(present)
        radii = (70.0, 45.0, 45.0)
        a = attached_to_shirt(blobs, shirt, radii, 390.0)
        b = ref.attached_to_shirt(blobs, shirt, radii, 390.0)
        assert torch.equal(a.present, b.present) and torch.equal(a.positions_mm, b.positions_mm)
        kept += int(a.present.sum())
        dropped += int((blobs.present & ~a.present).sum())
    assert kept > 30 and dropped > 30, (kept, dropped)  # both outcomes are exercised


@pytest.fixture(scope="module")
def cluttered_frames(tmp_path_factory):
    """Every frame's blob-search inputs of a tracked 1.2 s cluttered 320 x 240 scene."""
    from torchmocap.sources import open_sequence
    from torchmocap.synth.scene import make_scene

    seq = open_sequence(make_scene("procedural:wave", "cluttered", 1.2, 0, tmp_path_factory.mktemp("c") / "s"))
    cfg = replace_path(replace_path(TrackConfig(), "filter.particles", 200), "compute.device", "cpu")
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    frames, find = [], tracker.blob_search.find

    def recording_find(maps, shirt, last_estimate, last_blobs, settled):
        frames.append((maps, shirt, last_estimate, last_blobs, settled))
        return find(maps, shirt, last_estimate, last_blobs, settled)

    tracker.blob_search.find = recording_find
    for frame in seq.frames():
        tracker.step(frame.left, frame.right, frame.index, frame.time_s)
    return tracker, seq.rig, frames


def test_blob_search_equals_the_reference_on_every_frame(cluttered_frames, monkeypatch):
    import torchmocap.blobs.detection as detection
    import torchmocap.tracking.blob_search as blob_search

    tracker, rig, frames = cluttered_frames
    assert sum(f[4] for f in frames) >= 20  # settled frames: the local search and its fallback run
    fast = blob_search.BlobSearch(tracker.config, tracker.model, rig)
    fast_out = [fast.find(*f) for f in frames]
    monkeypatch.setattr(blob_search, "local_blobs", ref.local_blobs)
    monkeypatch.setattr(blob_search, "matched_blobs", ref.matched_blobs)
    monkeypatch.setattr(detection, "matched_blobs", ref.matched_blobs)
    monkeypatch.setattr(blob_search, "attached_to_shirt", ref.attached_to_shirt)
    monkeypatch.setattr(blob_search.BlobSearch, "_blob_discs", ref.blob_discs)
    slow = blob_search.BlobSearch(tracker.config, tracker.model, rig)
    slow_out = [slow.find(*f) for f in frames]
    assert sum(int(o.present.sum()) for o in slow_out) >= 2 * len(frames)
    for i, (a, b) in enumerate(zip(fast_out, slow_out)):
        assert _same(a, b), i


def test_local_blobs_equals_the_reference_around_random_predictions(cluttered_frames):
    tracker, rig, frames = cluttered_frames
    rng = np.random.default_rng(4)
    host = HostRig(rig)
    radii = tracker.blob_search.radii_mm
    found = 0
    for maps, *_ in frames:
        truth = tracker.blob_search.predicted_points(tracker.state.last_estimate)
        predicted = truth + torch.from_numpy(rng.normal(0.0, 60.0, (3, 3)).astype(np.float32))
        a = local_blobs(maps.skin, rig, predicted, radii, host_rig=host)
        b = ref.local_blobs(maps.skin, rig, predicted, radii)
        assert _same(a, b)
        found += int(a.present.sum())
    assert found > len(frames)


def test_blob_discs_equal_the_per_pixel_reference(cluttered_frames):
    tracker, _, _ = cluttered_frames
    search, rng = tracker.blob_search, np.random.default_rng(5)
    for _ in range(40):
        points = torch.from_numpy(np.stack((rng.uniform(-1500, 1500, 3), rng.uniform(-1200, 1200, 3),
                                            rng.uniform(150, 5000, 3)), -1))
        assert torch.equal(search._blob_discs(points, (240, 320)), ref.blob_discs(search, points, (240, 320)))
