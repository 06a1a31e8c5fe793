"""Bare arms cut down to their hands (``blobs.arm_ends``): drawn masks against their geometry, and
a rendered short-sleeved person against the truth."""

import cv2
import numpy as np
import pytest
import torch

from torchmocap.blobs import BlobDetector, split_bare_arms
from torchmocap.body import BodyModel
from torchmocap.config import TrackConfig
from torchmocap.imaging import ImageLine
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene

H, W = 240, 320


def _strip(mask, start, direction, length, width):
    """Draw a ``length x width`` px rectangle from ``start`` along unit ``direction``; returns its far
    end's centre (float64)."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    n = np.array([-d[1], d[0]])
    p0 = np.asarray(start, np.float64)
    p1 = p0 + length * d
    corners = np.array([p0 + 0.5 * width * n, p1 + 0.5 * width * n, p1 - 0.5 * width * n, p0 - 0.5 * width * n])
    cv2.fillConvexPoly(mask, np.round(corners).astype(np.int32), 1)
    return p1, d


def _person(direction=(0.25, 1.0)):
    """A shirt, a face above it, a bare arm from the shirt's side along ``direction``, a compact hand
    out of a long sleeve, and a long skin-coloured bar away from the shirt."""
    shirt = np.zeros((H, W), np.uint8)
    skin = np.zeros((H, W), np.uint8)
    cv2.rectangle(shirt, (130, 80), (190, 160), 1, -1)
    cv2.circle(skin, (160, 62), 12, 1, -1)  # face, 5 px above the collar
    tip, d = _strip(skin, (127, 95), direction, 70, 8)  # bare arm from the shirt's left side
    cv2.ellipse(skin, (200, 170), (5, 8), 0, 0, 360, 1, -1)  # hand out of a long sleeve
    cv2.rectangle(skin, (250, 20), (256, 120), 1, -1)  # a door frame
    shirt[cv2.dilate(skin, np.ones((5, 5), np.uint8)) > 0] = 0  # the arm hides the shirt; a rim between
    return skin, shirt, tip, d


def _as_pair(a):
    return torch.from_numpy(np.stack((a, a)).astype(np.float32))[:, None]


@pytest.mark.parametrize("direction", [(0.25, 1.0), (-1.0, 0.3), (-0.6, -1.0)])
def test_an_arm_is_cut_to_the_hand_at_its_far_end_and_the_rest_is_left_alone(direction):
    skin, shirt, tip, d = _person(direction)
    hands, arms = split_bare_arms(_as_pair(skin), _as_pair(shirt))
    hands, arms = hands[0, 0].numpy() > 0.5, arms[0, 0].numpy() > 0.5
    assert not (hands & arms).any() and ((hands | arms) == (skin > 0)).all()
    n, labels = cv2.connectedComponents(skin, connectivity=8)
    arm_label = labels[int(round(tip[1] - 3 * d[1])), int(round(tip[0] - 3 * d[0]))]
    others = (labels > 0) & (labels != arm_label)
    assert (hands[others]).all() and not arms[others].any()  # face, compact hand, door frame untouched
    kept = hands & (labels == arm_label)
    # the kept piece: the last 2.5 strip widths (8 px drawn) at the end away from the shirt
    ys, xs = np.nonzero(kept)
    expected = tip - 0.5 * 2.5 * 8.0 * d
    assert np.hypot(xs.mean() - expected[0], ys.mean() - expected[1]) < 1.5
    along = (xs - tip[0]) * d[0] + (ys - tip[1]) * d[1]
    assert along.min() > -2.5 * 8.0 - 3.5  # the rasterised strip is a little wider than drawn


def test_nothing_touches_the_shirt_nothing_is_cut():
    skin, shirt, _, _ = _person()
    far_shirt = np.zeros_like(shirt)
    cv2.rectangle(far_shirt, (10, 200), (40, 230), 1, -1)
    hands, arms = split_bare_arms(_as_pair(skin), _as_pair(far_shirt))
    assert float(arms.sum()) == 0.0 and torch.equal(hands, _as_pair(skin))


def test_each_image_is_cut_on_its_own():
    """The two images of a pair are labelled side by side: an arm at the right edge of the left
    image is not joined to the left edge of the right one."""
    skin, shirt, _, _ = _person((1.0, 0.0))
    skin_l, shirt_l = np.zeros_like(skin), np.zeros_like(shirt)
    shirt_l[100:140, 250:W] = 1
    skin_l[110:118, 200:250] = 1  # an arm held out to the left, hand at u = 200
    pair_skin = torch.from_numpy(np.stack((skin_l, np.roll(skin_l, -200, axis=1))).astype(np.float32))[:, None]
    pair_shirt = torch.from_numpy(np.stack((shirt_l, np.roll(shirt_l, -200, axis=1))).astype(np.float32))[:, None]
    hands, arms = split_bare_arms(pair_skin, pair_shirt)
    ys, xs = np.nonzero(hands[0, 0].numpy() > 0.5)
    assert xs.max() < 200 + 2.5 * 8 + 1  # the left image's hand: its far (left) end
    ys, xs = np.nonzero(hands[1, 0].numpy() > 0.5)
    assert xs.max() < 2.5 * 8 + 1 and xs.min() == 0


def test_split_bare_arms_rejects_masks_of_different_shapes():
    with pytest.raises(ValueError, match=r"\[C, 1, H, W\]"):
        split_bare_arms(torch.zeros(2, 1, 10, 10), torch.zeros(2, 1, 10, 12))


def test_the_hands_of_a_short_sleeved_person_are_found_at_the_hands(tmp_path):
    """A rendered short-sleeved person: with the cut, the triangulated hand blobs lie near the true
    hands; without it they are missing or at the forearm's middle."""
    seq_dir = make_scene("procedural:wave", "clean", 0.5, 3, tmp_path / "s", width=W, height=H,
                         randomise_body=True, sleeves="short", shirt_family="blue")
    seq = open_sequence(seq_dir)
    cfg = TrackConfig()
    line, detector = ImageLine(cfg.imaging, backend="opencv"), BlobDetector(cfg.blobs, seq.rig)
    names, poses = seq.truth_poses
    model = BodyModel(seq.subject)
    truth = model.blob_points_from_links(model.link_poses(torch.tensor(poses, dtype=torch.float32)))[:, 1:]
    meta_sleeves = (seq_dir / "meta.yaml").read_text()
    assert "sleeves: short" in meta_sleeves
    with_cut, without = [], []
    for frame in seq.frames():
        maps = line(np.stack((frame.left, frame.right)))
        hands, _ = split_bare_arms(maps.skin, maps.shirt)
        for mask, errors in ((hands, with_cut), (maps.skin, without)):
            obs = detector(mask)
            # either label may take either hand (labels by image side); the nearer true hand
            d = torch.cdist(obs.positions_mm[1:], truth[frame.index]).amin(-1)
            errors.append(torch.where(obs.present[1:], d, torch.full_like(d, float("inf"))))
    with_cut, without = torch.stack(with_cut), torch.stack(without)
    found = torch.isfinite(with_cut)
    assert float(found.float().mean()) > 0.8, with_cut
    assert float(with_cut[found].median()) < 100.0, with_cut
    near_without = torch.isfinite(without) & (without < 100.0)
    assert float(near_without.float().mean()) < 0.5 * float((with_cut < 100.0).float().mean()), (with_cut, without)


def test_a_hand_seen_edge_on_out_of_a_long_sleeve_is_not_cut():
    """As elongated as a bare arm (14 x 3 px), but under half as long as the shirt is tall (80 px):
    a hand, kept whole (its centroid is the hand's)."""
    skin, shirt, _, _ = _person()
    skin[:] = 0
    shirt[:] = 0
    cv2.rectangle(shirt, (130, 80), (190, 160), 1, -1)
    cv2.rectangle(shirt, (191, 100), (200, 150), 1, -1)  # a long sleeve hanging beside it
    skin[152:166, 196:199] = 1  # the hand below the sleeve, edge-on
    hands, arms = split_bare_arms(_as_pair(skin), _as_pair(shirt))
    assert float(arms.sum()) == 0.0
    skin[152:215, 196:199] = 1  # as long as a bare forearm and hand: cut
    hands, arms = split_bare_arms(_as_pair(skin), _as_pair(shirt))
    assert float(arms.sum()) > 0.0
