"""Triangulated skin blobs of a rendered scene against its ground truth."""

import numpy as np
import torch

from torchmocap.body import BodyModel
from torchmocap.config import TrackConfig
from torchmocap.blobs import BlobDetector
from torchmocap.imaging import ImageLine
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene


def test_blobs_of_a_rendered_scene_match_the_truth(tmp_path):
    seq_dir = make_scene("procedural:wave", "clean", 0.4, 0, tmp_path / "s", width=320, height=240)
    seq = open_sequence(seq_dir)
    cfg = TrackConfig()
    line, detector = ImageLine(cfg.imaging), BlobDetector(cfg.blobs, seq.rig)
    names, poses = seq.truth_poses
    model = BodyModel(seq.subject)
    assert list(names) == model.dof_names
    truth_blob_points = model.blob_points_from_links(model.link_poses(torch.tensor(poses, dtype=torch.float32)))
    errors = []
    for frame in seq.frames():
        maps = line(np.stack((frame.left, frame.right)))
        obs = detector(maps.skin)
        assert obs.present.all(), frame.index
        errors.append(torch.linalg.norm(obs.positions_mm - truth_blob_points[frame.index], dim=-1))
    err = torch.stack(errors)  # [T, 3] face, left hand, right hand
    # lateral position is good to a few mm; depth from a 110 mm baseline at 2.5 m is ~150 mm per
    # pixel of disparity, so a blob centroid's sub-pixel disparity error dominates
    assert float(err.median()) < 60.0, err
    assert float(err.max()) < 150.0, err
