"""The whole-image blob search takes the skin regions that touch the body first
(``blob_search.body_candidates_first``): larger skin-coloured background no longer crowds a
hand out of the ``max_candidates`` that enter the stereo matching."""

import cv2
import numpy as np
import pytest
import torch

from torchmocap.blobs import BlobConfig, find_blobs, matched_blobs
from torchmocap.body import BodyModel
from torchmocap.geometry import StereoRig
from torchmocap.tracking import TrackConfig
from torchmocap.tracking.blob_search import BlobSearch
from torchmocap.tracking.blob_search_config import BlobSearchConfig
from torchmocap.tracking.config import ConfigError, replace_path

W, H = 320, 240


def _reference_order(mask: np.ndarray, first: np.ndarray, config: BlobConfig) -> list[tuple[float, float]]:
    """The candidates' centroids by a slow loop over OpenCV's components: filtered as
    ``find_blobs`` documents; with more than ``max_candidates`` of them, those with a pixel in
    ``first`` before the others; each group by decreasing area (ties in label order)."""
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=config.connectivity)
    rows = []
    for k in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[k])
        if not (config.min_area_px <= area <= config.max_area_px) or max(w, h) / min(w, h) > config.max_aspect:
            continue
        if config.drop_border_blobs and not (x > 0 and y > 0 and x + w < mask.shape[1] and y + h < mask.shape[0]):
            continue
        touched = any(first[v, u] for v, u in zip(*np.nonzero(labels == k)))
        rows.append((not touched, -area, k, tuple(cents[k])))
    if len(rows) <= config.max_candidates:
        rows = [(False,) + r[1:] for r in rows]
    rows.sort()
    return [r[3] for r in rows[: config.max_candidates]]


def _discs(rng, count: int, radius_range) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    for _ in range(count):
        u, v = rng.integers(20, W - 20), rng.integers(20, H - 20)
        cv2.circle(m, (int(u), int(v)), int(rng.integers(*radius_range)), 1, -1)
    return m


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_regions_in_first_come_first_against_a_loop(seed):
    rng = np.random.default_rng(seed)
    mask = _discs(rng, 14, (3, 12))
    first = np.zeros((H, W), bool)
    first[rng.integers(0, H, 40), rng.integers(0, W, 40)] = True  # scattered pixels
    first |= _discs(rng, 3, (5, 15)) > 0
    config = BlobConfig()
    got = find_blobs(mask, config, first)
    want = _reference_order(mask, first, config)
    assert len(got) == len(want)
    torch.testing.assert_close(got.centroids_px, torch.tensor(want, dtype=torch.float64))
    # few regions: all of them, largest first, whatever ``first`` says
    few = _discs(rng, 3, (3, 12))
    torch.testing.assert_close(find_blobs(few, config, first).centroids_px,
                               torch.tensor(_reference_order(few, np.zeros_like(first), config), dtype=torch.float64))
    # without ``first``: the largest regions, as before
    plain = find_blobs(mask, config)
    torch.testing.assert_close(plain.centroids_px, torch.tensor(_reference_order(mask, np.zeros_like(first), config),
                                                                dtype=torch.float64))


def test_a_small_hand_beside_large_distractors_enters_the_matching():
    rig = StereoRig.paper_default(W, H)
    hand_mm = torch.tensor([[250.0, 150.0, 2500.0]], dtype=torch.float64)
    uv = rig.project_with_depth(hand_mm)[0][0]  # [C, 2]
    masks = np.zeros((2, 1, H, W), np.uint8)
    body = np.zeros((2, H, W), bool)
    for c in range(2):
        u, v = (int(round(x)) for x in uv[c].tolist())
        cv2.circle(masks[c, 0], (u, v), 4, 1, -1)  # the hand: ~50 px
        body[c, v - 20:v - 5, u - 6:u + 6] = True  # the sleeve just above it
        for k in range(7):  # larger skin-coloured background, at the same disparity
            cv2.circle(masks[c, 0], (20 + 40 * k - (4 if c else 0), 30), 9, 1, -1)
    skin = torch.from_numpy(masks).float()
    near = np.stack([cv2.dilate(b.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0 for b in body])
    config = BlobConfig()
    without = matched_blobs(skin, rig, config)
    with_first = matched_blobs(skin, rig, config, near)
    gap = lambda blobs: (blobs.positions_mm - hand_mm).norm(dim=-1).min().item() if len(blobs) else float("inf")  # noqa: E731
    assert gap(without) > 500.0  # six of seven distractors taken, the hand not
    assert gap(with_first) < 50.0


def test_near_body_is_the_square_neighbourhood_against_a_loop():
    search = BlobSearch(TrackConfig(), BodyModel(), StereoRig.paper_default(W, H))
    g = TrackConfig().blobs.arm_shirt_gap_px
    rng = np.random.default_rng(5)
    body = torch.zeros(2, 1, 40, 50)
    body[0, 0, rng.integers(0, 40, 6), rng.integers(0, 50, 6)] = 1.0
    body[1, 0, 10:14, 45:50] = 1.0
    got = search.near_body(body)
    want = np.zeros((2, 40, 50), bool)
    for c, v, u in zip(*np.nonzero(body[:, 0].numpy() > 0.5)):
        want[c, max(0, v - g):v + g + 1, max(0, u - g):u + g + 1] = True
    assert np.array_equal(got, want)


def test_body_candidates_first_is_validated_and_switchable():
    with pytest.raises(ConfigError, match="body_candidates_first"):
        BlobSearchConfig(body_candidates_first="yes")
    assert not replace_path(TrackConfig(), "blob_search.body_candidates_first", False).blob_search.body_candidates_first
