"""The skin-background model: static clutter is removed, the kept-out face never is."""

import math

import torch

from torchmocap.blobs import SkinBackground


def _frame(face_at=(10, 10)):
    skin = torch.zeros(2, 1, 40, 60)
    skin[:, :, 20:30, 40:50] = 1.0  # static skin-coloured clutter
    r, c = face_at
    skin[:, :, r:r + 6, c:c + 6] = 1.0  # the face
    return skin


def _face_discs():
    keep = torch.zeros(2, 1, 40, 60, dtype=torch.bool)
    keep[:, :, 8:18, 8:18] = True
    return keep


def test_static_clutter_becomes_background_after_the_expected_frame_count():
    bg = SkinBackground(rate=1 / 30, threshold=0.85)
    # a pixel is background once 1 - (1 - rate)^n > threshold
    n_expected = math.ceil(math.log(1 - 0.85) / math.log(1 - 1 / 30))
    removed_at = None
    for i in range(100):
        out = bg.update(_frame(), _face_discs())
        if removed_at is None and out[0, 0, 25, 45] == 0:
            removed_at = i
        assert out[0, 0, 12, 12] == 1.0, "the kept-out face must never be removed"
    # the mask returned at update i uses the mean of the i frames before it
    assert removed_at == n_expected


def test_nothing_is_learned_without_a_prediction():
    bg = SkinBackground()
    for _ in range(200):
        out = bg.update(_frame(), None)
    assert torch.equal(out, _frame())


def test_a_moving_hand_is_not_background():
    bg = SkinBackground()
    for i in range(200):
        col = 2 + (i % 8) * 6  # sweeps across a row band, any pixel is skin 1 frame in 8
        skin = torch.zeros(2, 1, 40, 60)
        skin[:, :, 32:38, col:col + 6] = 1.0
        out = bg.update(skin, torch.zeros_like(skin, dtype=torch.bool))
        assert torch.equal(out, skin)
