"""Skin blobs: filtering, stereo matching, triangulation (torchmocap.blobs.detection), labelling
(torchmocap.blobs.labelling)."""

import cv2
import numpy as np
import pytest
import torch

from torchmocap.geometry import StereoRig
from torchmocap.blobs import (BlobConfig, BlobDetector, BlobObservation, Blobs, assign_nearest, detect_blobs, find_blobs,
                              label_blobs, local_blobs, match_blobs)
from torchmocap.imaging import ImageLine
from torchmocap.blobs.local_search import row_edge_disparity

SKIN = (220, 170, 140)
BACKGROUND = (90, 110, 100)
W, H = 320, 240
# head (face), subject's left hand (image right: x > 0 when facing the cameras), right hand
TRUTH = torch.tensor([[0.0, -450.0, 2500.0], [380.0, 120.0, 2300.0], [-360.0, 160.0, 2700.0]],
                     dtype=torch.float64)
RADII_MM = (95.0, 45.0, 45.0)


@pytest.fixture(scope="module")
def rig():
    return StereoRig.paper_default(W, H)


def _disc(im: np.ndarray, u: float, v: float, r: float, colour=SKIN) -> None:
    """Filled disc with a sub-pixel centre (cv2 fixed point, 4 fractional bits)."""
    cv2.circle(im, (round(u * 16), round(v * 16)), max(1, round(r * 16)), colour, -1, cv2.LINE_8, 4)


def _scene(rig, points=TRUTH, radii=RADII_MM, hide=(), distractors=()):
    """Stereo pair [2, H, W, 3] uint8 of skin discs at the projections of 3D points.

    hide: (row, camera) pairs not drawn; distractors: (camera, u, v, r_px) discs drawn in one
    image only.
    """
    uv, z = rig.project_with_depth(points)
    f = float(rig.left.K[0, 0])
    imgs = []
    for c in range(2):
        im = np.full((H, W, 3), BACKGROUND, np.uint8)
        for k in range(points.shape[0]):
            if (k, c) not in hide:
                _disc(im, *uv[k, c].tolist(), f * radii[k] / float(z[k, c]))
        for cam, u, v, r in distractors:
            if cam == c:
                _disc(im, u, v, r)
        imgs.append(im)
    return np.stack(imgs), uv


def _skin(imgs) -> torch.Tensor:
    """[2, 1, H, W] skin masks (the OpenCV line: identical masks, fast on a busy CPU)."""
    return ImageLine(backend="opencv")(list(imgs)).skin


def test_find_blobs_filters_by_area_and_aspect():
    m = np.zeros((60, 80), np.uint8)
    cv2.circle(m, (20, 30), 6, 1, -1)  # ~113 px: kept
    m[2:4, 2:4] = 1  # 4 px: too small
    m[5:50, 70:72] = 1  # 2 x 45: too elongated
    cv2.rectangle(m, (40, 40), (60, 55), 1, -1)  # 21 x 16 = 336 px: kept by default, too big below
    blobs = find_blobs(torch.from_numpy(m).float()[None], BlobConfig(min_area_px=20, max_aspect=3.5))
    assert len(blobs) == 2
    assert blobs.areas_px[0] == 336 and blobs.areas_px[1] == float(m[20:41, 10:31].sum())
    torch.testing.assert_close(blobs.centroids_px[1], torch.tensor([20.0, 30.0], dtype=torch.float64))
    small = find_blobs(m, BlobConfig(min_area_px=20, max_area_px=200))
    assert len(small) == 1 and small.areas_px[0] < 200
    loose = find_blobs(m, BlobConfig(min_area_px=2, max_aspect=30.0))
    assert len(loose) == 4


def test_triangulated_positions_and_labels(rig):
    imgs, uv = _scene(rig)
    obs = detect_blobs(_skin(imgs), rig)
    assert isinstance(obs, BlobObservation)
    assert obs.positions_mm.shape == (3, 3) and obs.positions_mm.dtype == torch.float32
    assert obs.present.tolist() == [True, True, True]
    assert obs.centroids_px.shape == (3, 2, 2) and obs.areas_px.shape == (3, 2)
    err = obs.positions_mm.double() - TRUTH
    # a 0.1 px disparity error moves the depth by ~15 mm at 2.5 m; x and y are far better
    assert err[:, :2].abs().max() < 3.0, err
    assert err[:, 2].abs().max() < 15.0, err
    assert (obs.centroids_px.double() - uv).abs().max() < 0.2
    assert obs.areas_px[0].min() > 3 * obs.areas_px[1:].max()  # the face is the large blob


def test_one_sided_distractor_is_not_matched(rig):
    uv = rig.project(TRUTH)
    # a hand-sized skin disc in the left image only, on the right hand's epipolar line at a
    # position whose only partner would lie behind the cameras, and another one off all lines
    v_rh = float(uv[2, 0, 1])
    distractors = [(0, 60.0, v_rh, 7.0), (0, 280.0, 215.0, 7.0)]
    imgs, _ = _scene(rig, distractors=distractors)
    skin = _skin(imgs)
    assert len(find_blobs(skin[0])) == 5 and len(find_blobs(skin[1])) == 3
    obs = detect_blobs(skin, rig)
    assert obs.present.all()
    assert (obs.positions_mm.double() - TRUTH).norm(dim=-1).max() < 15.0
    left_u = obs.centroids_px[:, 0, 0]
    assert ((left_u - 60.0).abs() > 5).all() and ((left_u - 280.0).abs() > 5).all()


def test_missing_blobs_are_flagged(rig):
    imgs, _ = _scene(rig, hide=[(2, 1)])  # right hand hidden in the right image
    obs = detect_blobs(_skin(imgs), rig)
    assert obs.present.tolist() == [True, True, False]
    assert torch.all(obs.positions_mm[2] == 0) and torch.all(obs.centroids_px[2] == 0)
    assert torch.all(obs.areas_px[2] == 0)
    assert (obs.positions_mm[:2].double() - TRUTH[:2]).norm(dim=-1).max() < 15.0
    empty = detect_blobs(torch.zeros(2, 1, H, W), rig)
    assert not empty.present.any() and torch.all(empty.positions_mm == 0)


def test_size_ratio_rejects_match(rig):
    radii = (95.0, 45.0, 45.0)
    imgs, _ = _scene(rig, radii=radii, hide=[(1, 1)])
    uv, z = rig.project_with_depth(TRUTH)
    _disc(imgs[1], *uv[1, 1].tolist(), 2.0 * 390.0 * 45.0 / float(z[1, 1]))  # 4x the area
    obs = detect_blobs(_skin(imgs), rig)
    assert obs.present.tolist() == [True, False, True]
    obs_loose = detect_blobs(_skin(imgs), rig, BlobConfig(max_size_ratio=5.0))
    assert obs_loose.present.tolist() == [True, True, True]


def _blobs_from_points(rig, points: torch.Tensor, area: float = 150.0) -> tuple[Blobs, Blobs]:
    uv = rig.project(points)
    n = points.shape[0]
    boxes = torch.tensor([[0.0, 0.0, 14.0, 14.0]], dtype=torch.float64).expand(n, 4)
    areas = torch.full((n,), area, dtype=torch.float64)
    return Blobs(uv[:, 0], areas, boxes), Blobs(uv[:, 1], areas, boxes)


def test_matching_two_hands_on_one_epipolar_line(rig):
    # 120 mm apart at 2.5 m: 19 px apart in the image, ~17 px disparity, so the left image's
    # right blob could also pair with the right image's left blob (depth ~1.2 m) -- a greedy
    # matcher taking that pair first would lose a hand; the matching must keep both.
    pts = torch.tensor([[-60.0, 0.0, 2500.0], [60.0, 0.0, 2500.0]], dtype=torch.float64)
    left, right = _blobs_from_points(rig, pts)
    perm = torch.tensor([1, 0])
    il, ir, X = match_blobs(left, right.select(perm), rig)
    assert il.tolist() == [0, 1] and perm[ir].tolist() == [0, 1]
    torch.testing.assert_close(X, pts, atol=1e-6, rtol=0)
    # the depth gate: at 1.2 m, nothing in front of 1.5 m is plausible -> only true pairs
    il, ir, _ = match_blobs(left, right, rig, BlobConfig(min_depth_mm=2400.0))
    assert il.tolist() == [0, 1] and ir.tolist() == [0, 1]
    il, _, _ = match_blobs(left, right, rig, BlobConfig(min_depth_mm=2600.0))
    assert il.numel() == 0


def test_heuristic_labels_sides_and_head():
    X = torch.tensor([[380.0, 120.0, 2300.0], [0.0, -450.0, 2500.0], [-360.0, 160.0, 2700.0]],
                     dtype=torch.float64)
    uv = torch.tensor([[224.0, 140.0], [160.0, 49.0], [107.0, 143.0]], dtype=torch.float64)
    area = torch.tensor([200.0, 730.0, 150.0], dtype=torch.float64)
    assert label_blobs(X, uv, area).tolist() == [1, 0, 2]
    # hands raised above the head but small: the head is still the large blob
    uv_raised = uv.clone()
    uv_raised[[0, 2], 1] = 20.0
    assert label_blobs(X, uv_raised, area).tolist() == [1, 0, 2]
    # one hand only: its side follows from its position relative to the head
    assert label_blobs(X[[1, 2]], uv[[1, 2]], area[[1, 2]]).tolist() == [0, -1, 1]
    assert label_blobs(X[[0, 1]], uv[[0, 1]], area[[0, 1]]).tolist() == [1, 0, -1]
    # a blob beyond arm's reach of the head is not a hand
    far = X.clone()
    far[2] = torch.tensor([-1500.0, 160.0, 4500.0], dtype=torch.float64)
    assert label_blobs(far, uv, area).tolist() == [1, 0, -1]


def test_labels_follow_predictions_and_previous(rig):
    # the subject has turned its back: its left hand is now on the image's left (x < 0)
    turned = TRUTH[[0, 2, 1]].clone()
    imgs, _ = _scene(rig, points=turned)
    skin = _skin(imgs)
    plain = detect_blobs(skin, rig)
    assert (plain.positions_mm.double() - turned).norm(dim=-1)[1:].min() > 500  # image sides
    predicted = turned + torch.tensor([30.0, -20.0, 40.0], dtype=torch.float64)
    obs = detect_blobs(skin, rig, predicted_mm=predicted)
    assert obs.present.all()
    assert (obs.positions_mm.double() - turned).norm(dim=-1).max() < 15.0
    detector = BlobDetector(BlobConfig(), rig)
    prev = detector(skin, predicted_mm=predicted)
    again = detector(skin, previous=prev)
    torch.testing.assert_close(again.positions_mm, prev.positions_mm)
    # a prediction farther than the gate leaves that label missing instead of guessing
    off = predicted.clone()
    off[1] += torch.tensor([0.0, 600.0, 0.0], dtype=torch.float64)
    obs_off = detect_blobs(skin, rig, predicted_mm=off)
    assert obs_off.present.tolist() == [True, False, True]
    # a previous observation with a missing hand: that hand is taken by its image side
    partial = BlobObservation(prev.positions_mm * torch.tensor([[1.0], [1.0], [0.0]]),
                              torch.tensor([True, True, False]), prev.centroids_px, prev.areas_px)
    obs_partial = detector(skin, previous=partial)
    assert obs_partial.present.all()
    assert (obs_partial.positions_mm.double() - turned).norm(dim=-1).max() < 15.0


def test_local_blobs_depth_survives_a_hand_touching_the_face_in_one_image(rig):
    uv = rig.project(TRUTH)
    f = float(rig.left.K[0, 0])
    r_face = f * RADII_MM[0] / 2500.0
    # a hand-sized disc touching the face's side in the right image only
    touching = (1, float(uv[0, 1, 0]) - r_face - 4.0, float(uv[0, 1, 1]) + 3.0, 6.0)
    for distractors in ((), (touching,)):
        imgs, _ = _scene(rig, distractors=distractors)
        skin = _skin(imgs)
        robust = local_blobs(skin, rig, TRUTH.float(), RADII_MM)
        assert robust.present.all()
        err = (robust.positions_mm.double() - TRUTH).norm(dim=-1)
        assert err.max() < 15.0, (distractors, err)
        plain = local_blobs(skin, rig, TRUTH.float(), RADII_MM, row_edges=False)
        plain_err = (plain.positions_mm[0].double() - TRUTH[0]).norm()
        if distractors:  # the merged right centroid is pulled ~1.5 px: hundreds of mm in depth
            assert robust.areas_px[0, 1] > robust.areas_px[0, 0] + 50 and plain_err > 100.0, plain_err
        else:
            assert plain_err < 15.0


def test_row_edge_disparity_of_a_shifted_ellipse():
    v, u = np.mgrid[0:60, 0:80] + 0.5
    def rows(cu):  # an ellipse sampled at pixel centres, centre column cu
        inside = ((u - cu) / 14.0) ** 2 + ((v - 30.0) / 20.0) ** 2 <= 1.0
        r = np.flatnonzero(inside.any(1))
        return r, inside[r].argmax(1), inside.shape[1] - 1 - inside[r][:, ::-1].argmax(1)
    for shift in (17.0, 17.3, 17.5, 16.8):
        d = row_edge_disparity(rows(50.0), rows(50.0 - shift), dv=0)
        assert abs(d - shift) < 0.15, (shift, d)
    left, right = rows(50.0), rows(50.0 - 17.3)
    right[1][5:12] -= 9  # an attachment widening 7 of 40 rows on one side
    assert abs(row_edge_disparity(left, right, dv=0) - 17.3) < 0.2
    shifted = (right[0] + 2, right[1], right[2])  # the same blob two rows lower in the right image
    assert abs(row_edge_disparity(left, shifted, dv=2) - 17.3) < 0.2


def test_row_edge_disparity_without_a_majority_shift_is_none():
    v = np.arange(4)
    left = (v, np.full(4, 20), np.full(4, 30))
    right = (v, np.array([3, 3, 13, 13]), np.array([13, 13, 23, 23]))  # half shift 17, half 7
    assert row_edge_disparity(left, right, dv=0) is None
    assert row_edge_disparity(left, (v[:2], right[1][:2], right[2][:2]), dv=0) is None  # 2 rows


def test_assign_nearest_against_a_loop_over_assignments():
    import itertools
    rng = np.random.default_rng(0)
    for trial in range(40):
        K = int(rng.integers(0, 6))
        X = torch.from_numpy(rng.normal(0, 300, (K, 3)))
        P = torch.from_numpy(rng.normal(0, 300, (3, 3)))
        allowed = torch.from_numpy(rng.random((3, K)) < 0.6)
        best, best_key = None, None
        for a in itertools.product(range(-1, K), repeat=3):
            used = [x for x in a if x >= 0]
            if len(used) != len(set(used)) or any(x >= 0 and not allowed[r, x] for r, x in enumerate(a)):
                continue
            key = (-len(used), sum(float((P[r] - X[x]).norm()) for r, x in enumerate(a) if x >= 0))
            if best_key is None or key < best_key:
                best, best_key = a, key
        got = assign_nearest(X, P, allowed)
        assert tuple(got.tolist()) == best, (trial, got, best)


def test_local_blobs_drop_a_hand_merged_with_something_larger_in_one_image(rig):
    uv, z = rig.project_with_depth(TRUTH)
    f = float(rig.left.K[0, 0])
    r_hand = f * RADII_MM[1] / float(z[1, 0])
    # a skin region a little larger than the hand, touching it in the left image only (a hand
    # passing in front of the face): the merged left blob is > 1.6 times the right one
    touching = (0, float(uv[1, 0, 0]) + 2.0 * r_hand, float(uv[1, 0, 1]), 1.2 * r_hand)
    alone = local_blobs(_skin(_scene(rig)[0]), rig, TRUTH.float(), RADII_MM)
    merged = local_blobs(_skin(_scene(rig, distractors=(touching,))[0]), rig, TRUTH.float(), RADII_MM)
    assert alone.present.all()
    assert merged.present.tolist() == [True, False, True]
    lenient = local_blobs(_skin(_scene(rig, distractors=(touching,))[0]), rig, TRUTH.float(), RADII_MM,
                          hand_area_ratio=10.0, area_factor=10.0)
    assert bool(lenient.present[1])
    assert lenient.areas_px[1, 0] > 1.6 * lenient.areas_px[1, 1]


def test_local_blobs_a_hand_window_on_the_faces_edge_finds_no_hand(rig):
    """A hand predicted just beside the face (a fast hand the estimate lags behind) whose window
    holds only the face's edge: that part of the face is hand-sized, but it is the face's."""
    imgs, _ = _scene(rig, hide=((1, 0), (1, 1)))  # the left hand is out of view
    skin = _skin(imgs)
    predicted = TRUTH.clone()
    predicted[1] = TRUTH[0] + torch.tensor([RADII_MM[0] + 1.6 * RADII_MM[1], 0.0, 0.0], dtype=torch.float64)
    fooled = local_blobs(skin, rig, predicted.float(), RADII_MM, hands_off_face=False)
    assert bool(fooled.present[1])  # the face's edge, taken for the hand
    assert (fooled.positions_mm[1].double() - TRUTH[0]).norm() < 200.0
    checked = local_blobs(skin, rig, predicted.float(), RADII_MM)
    assert checked.present.tolist() == [True, False, True]


def test_local_blobs_two_hands_on_one_blob_only_the_nearer_keeps_it(rig):
    """In a side view one hand hides the other: both hands' windows end on the one visible
    blob, and only the hand predicted nearer to it keeps it."""
    points = TRUTH.clone()
    points[2] = TRUTH[1] + torch.tensor([10.0, 5.0, 250.0], dtype=torch.float64)  # behind the left hand
    imgs, _ = _scene(rig, points=points, hide=((2, 0), (2, 1)))  # hidden behind it
    skin = _skin(imgs)
    predicted = points.clone()
    predicted[2] = points[2] + torch.tensor([60.0, 0.0, 0.0], dtype=torch.float64)
    both = local_blobs(skin, rig, predicted.float(), RADII_MM, one_hand_per_blob=False)
    assert both.present.all()
    assert torch.allclose(both.centroids_px[1], both.centroids_px[2])
    one = local_blobs(skin, rig, predicted.float(), RADII_MM)
    assert one.present.tolist() == [True, True, False]
    assert (one.positions_mm[1].double() - points[1]).norm() < 15.0
    predicted[1] = points[1] + torch.tensor([-90.0, 0.0, 0.0], dtype=torch.float64)  # now the right is nearer
    swapped = local_blobs(skin, rig, predicted.float(), RADII_MM)
    assert swapped.present.tolist() == [True, False, True]


def test_blobs_touching_the_image_border_are_dropped(rig):
    # find_blobs: a region cut by the border is dropped, the same region inside is kept
    m = np.zeros((60, 80), np.uint8)
    cv2.circle(m, (3, 30), 8, 1, -1)  # cut by the left border
    cv2.circle(m, (40, 30), 8, 1, -1)
    kept = find_blobs(m, BlobConfig())
    assert kept.centroids_px.shape[0] == 1 and abs(float(kept.centroids_px[0, 0]) - 40.0) < 0.5
    assert find_blobs(m, BlobConfig(drop_border_blobs=False)).centroids_px.shape[0] == 2
    # local_blobs: a hand partly outside the right image (its left border) is missing
    points = TRUTH.clone()
    uv = rig.project(points)
    f = float(rig.left.K[0, 0])
    disparity = float(uv[2, 0, 0] - uv[2, 1, 0])
    points[2, 0] += (disparity + 2.0 - float(uv[2, 0, 0])) * float(points[2, 2]) / f  # right-image u ~ 2 px
    skin = _skin(_scene(rig, points=points)[0])
    cut = local_blobs(skin, rig, points.float(), RADII_MM)
    assert cut.present.tolist() == [True, True, False]
    kept = local_blobs(skin, rig, points.float(), RADII_MM, drop_border_blobs=False, row_edges=False)  # centroids
    assert bool(kept.present[2]) and (kept.positions_mm[2].double() - points[2]).norm() > 200.0
