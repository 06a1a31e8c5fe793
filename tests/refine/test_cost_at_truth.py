"""scripts/cost_at_truth.py: the cost of the estimate and of the true pose, term by term."""

import csv
import importlib.util

import numpy as np
import torch

from conftest import REPO, tiny_scene


def _script():
    spec = importlib.util.spec_from_file_location("cost_at_truth", REPO / "scripts" / "cost_at_truth.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_terms_add_up_to_the_cost_and_the_csv_has_a_row_a_frame(tmp_path_factory, tmp_path):
    """The edge, distance and prior parts, each from a tracker configured with that cue alone,
    sum to the configured likelihood's cost (Eq. 10 is their product); the command writes one
    row per frame with an estimate, with finite costs for the estimate and the truth."""
    from torchmocap.config import TrackConfig, replace_path
    from torchmocap.refine import FrameEvidence
    from torchmocap.sources import open_sequence
    from torchmocap.tracking import Tracker

    script = _script()
    seq_dir = tiny_scene(tmp_path_factory, "wave")
    seq = open_sequence(seq_dir)
    tracker = Tracker(replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "filter.particles", 100),
                      seq.rig, seq.subject, seq.fps)
    found = []
    for k in (4, 9):
        frame = seq[k]
        maps = tracker.image_line(torch.from_numpy(np.stack((frame.left, frame.right))).permute(0, 3, 1, 2))
        found.append((maps, tracker.blob_search.detector(maps.skin)))
    truth = torch.as_tensor(seq.truth_poses[1][[4, 9]], dtype=torch.float32)
    q = torch.stack((truth, truth + 0.05), 1)  # [2 frames, 2 poses, D]
    costs = script.term_costs(tracker, q, FrameEvidence.stack(found))
    torch.testing.assert_close(costs["edges"] + costs["blobs"] + costs["prior"], costs["total"], rtol=1e-5, atol=1e-4)
    assert float(costs["edges"].abs().min()) > 0 and bool((costs["prior"] >= 0).all())

    out = tmp_path / "costs.csv"
    script.main([str(seq_dir), "--particles", "100", "--out", str(out)])
    rows = list(csv.DictReader(out.open()))
    assert 20 <= len(rows) <= 30 and rows[0]["frame"] == "0"
    for r in rows:
        assert np.isfinite([float(r["total_estimate"]), float(r["total_truth"]), float(r["error_mm"])]).all()
        parts = sum(float(r[f"{k}_truth"]) for k in ("edges", "blobs", "prior"))
        assert abs(parts - float(r["total_truth"])) < 1e-2
