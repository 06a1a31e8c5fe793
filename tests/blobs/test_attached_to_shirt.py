"""Blobs away from the shirt (a skin-coloured ball) are dropped; a hand at a sleeve is kept."""

import torch

from torchmocap.blobs import BlobObservation, attached_to_shirt


def test_a_blob_far_from_the_shirt_is_dropped_and_one_at_the_sleeve_kept():
    shirt = torch.zeros(2, 1, 120, 160)
    shirt[:, :, 40:100, 60:100] = 1.0  # torso and sleeves, both images
    # rows: face just above the collar, left hand at the sleeve's end, "right hand" = a ball
    centroids = torch.tensor([[[80.0, 30.0], [76.0, 30.0]],
                              [[104.0, 90.0], [100.0, 90.0]],
                              [[150.0, 10.0], [146.0, 10.0]]])
    positions = torch.tensor([[0.0, -400.0, 2500.0], [200.0, 100.0, 2500.0], [600.0, -500.0, 2500.0]])
    blobs = BlobObservation(positions, torch.tensor([True, True, True]), centroids, torch.full((3, 2), 50.0))
    # radii 80 / 40 / 40 mm at 2.5 m with f = 400 px: 12.8 / 6.4 px; limits 34 / 18 px
    out = attached_to_shirt(blobs, shirt, (80.0, 40.0, 40.0), 400.0)
    assert out.present.tolist() == [True, True, False]
    assert torch.equal(out.positions_mm[2], torch.zeros(3)) and torch.equal(out.positions_mm[:2], positions[:2])
    # the distance must hold in both images: the face off the shirt in the right image only goes
    centroids[0, 1] = torch.tensor([10.0, 110.0])
    out = attached_to_shirt(BlobObservation(positions, torch.tensor([True, True, True]), centroids,
                                            torch.full((3, 2), 50.0)), shirt, (80.0, 40.0, 40.0), 400.0)
    assert out.present.tolist() == [False, True, False]


def test_missing_blobs_stay_missing_and_no_shirt_drops_everything():
    blobs = BlobObservation.missing()
    assert attached_to_shirt(blobs, torch.zeros(2, 1, 20, 20), (80.0, 40.0, 40.0), 400.0) is blobs
    present = BlobObservation(torch.tensor([[0.0, 0, 2500]] * 3), torch.tensor([True, False, True]),
                              torch.full((3, 2, 2), 10.0), torch.ones(3, 2))
    out = attached_to_shirt(present, torch.zeros(2, 1, 20, 20), (80.0, 40.0, 40.0), 400.0)
    assert not bool(out.present.any())
