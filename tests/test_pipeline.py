"""track_sequence end to end on a rendered scene: the accuracy measures of a body family whose
model has more key points than the ground truth (full25: 17, truth: 11)."""

import csv

import numpy as np
import pytest

from conftest import tiny_scene
from torchmocap.config import TrackConfig, replace_path
from torchmocap.pipeline import track_sequence


def _joints(path, frames):
    """``{(frame, joint): xyz}`` of a joints.csv, for the frames given."""
    with open(path, newline="") as fh:
        return {(int(r["frame"]), r["joint"]): np.array([float(r["x_mm"] or "nan"), float(r["y_mm"] or "nan"),
                                                         float(r["z_mm"] or "nan")])
                for r in csv.DictReader(fh) if int(r["frame"]) in frames}


def test_full25_run_with_truth_is_measured_on_the_truth_key_points(tmp_path_factory, tmp_path):
    seq = tiny_scene(tmp_path_factory, "wave")
    cfg = replace_path(replace_path(TrackConfig(), "body.kind", "full25"), "filter.particles", 64)
    summary = track_sequence(seq, tmp_path / "out", cfg, max_frames=6, quiet=True)
    est = _joints(tmp_path / "out" / "joints.csv", range(6))
    truth = _joints(seq / "truth" / "joints.csv", range(6))
    # the model's extra key points are in joints.csv, and only the truth's are measured
    assert len({j for _, j in est}) > len({j for _, j in truth}) == 11
    errors = [np.linalg.norm(est[key] - truth[key]) for key in truth]
    assert abs(summary["metrics"]["mpjpe_mm"] - np.nanmean(errors)) < 1e-2  # joints.csv keeps 0.001 mm


def _noise_sequence(tmp_path_factory, tmp_path, keep_truth=False):
    """The tiny wave scene's folder (calibration, meta) with every frame replaced by noise."""
    import shutil

    import cv2

    seq = tmp_path / "noise"
    shutil.copytree(tiny_scene(tmp_path_factory, "wave"), seq)
    if not keep_truth:
        shutil.rmtree(seq / "truth")
    rng = np.random.default_rng(0)
    for png in sorted(seq.glob("*/0*.png")):
        cv2.imwrite(str(png), rng.integers(0, 256, cv2.imread(str(png)).shape, dtype=np.uint8))
    return seq


def test_a_person_free_sequence_stops_naming_the_colours_tool_and_keeps_its_frames(tmp_path_factory, tmp_path,
                                                                                    capsys):
    import json

    from torchmocap.track import main

    seq = _noise_sequence(tmp_path_factory, tmp_path)
    out = tmp_path / "out"
    assert main([str(seq), "--out", str(out), "--particles", "40", "--overlay", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no shirt colour shows a person in any of the 30 frames")
    assert "python -m torchmocap.colors" in err[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_done"] == 30 and "python -m torchmocap.colors" in summary["error"]
    with open(out / "joints.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 30 * 11 and {r["state"] for r in rows} == {"searching"} and not any(r["x_mm"] for r in rows)
    assert (out / "overlay.mp4").stat().st_size > 0  # the frames drawn without a model


def test_a_person_free_sequence_with_fixed_colours_says_nothing_was_tracked(tmp_path_factory, tmp_path, capsys):
    from torchmocap.config import save_config
    from torchmocap.track import main

    seq = _noise_sequence(tmp_path_factory, tmp_path)
    save_config(replace_path(TrackConfig(), "tracker.learn_colors", False), tmp_path / "fixed.yaml")
    assert main([str(seq), "--out", str(tmp_path / "out"), "--particles", "40", "--quiet",
                 "--config", str(tmp_path / "fixed.yaml")]) == 0
    assert "no frame was tracked (searching 30)" in capsys.readouterr().out


@pytest.mark.parametrize("mode", ["--serial", "--batched"])
def test_evaluate_records_a_person_free_sequence_and_goes_on(tmp_path_factory, tmp_path, mode, capsys):
    """Both modes keep the run's files and manifest, record the run as failed (no estimate on
    any of its frames) with the one-line reason, and evaluate the other sequences."""
    import json
    import shutil

    from torchmocap.evaluate import main

    seq = _noise_sequence(tmp_path_factory, tmp_path, keep_truth=True)
    good = tmp_path / "wave"
    shutil.copytree(tiny_scene(tmp_path_factory, "wave"), good)
    out = tmp_path / "eval"
    assert main([str(seq), str(good), "--out", str(out), "--runs", "1", "--particles", "40", "--quiet", mode]) == 0
    printed = capsys.readouterr()
    failed = [line for line in (printed.out + printed.err).splitlines() if "failed" in line]
    assert len(failed) == 1 and "no shirt colour shows a person in any of the 30 frames" in failed[0], failed
    run = out / "runs" / seq.name / "run0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["frames_done"] == 30 and summary["states"] == {"searching": 30} and "error" in summary
    assert summary["inputs"]["calib.yaml"]["sha256"] and (run / "subject.yaml").is_file()
    results = json.loads((out / "results.json").read_text())
    records = {r["sequence"]: r for r in results["runs"]}
    bad, ok = records[seq.name], records["wave"]
    assert bad["error"].startswith("no shirt colour shows a person") and bad["metrics"]["frames_with_estimate"] == 0
    assert bad["frames"] == 30 and bad["metrics"]["mpjpe_mm"] is None  # NaN in the JSON: no estimate at all
    assert ok["error"] is None and ok["metrics"]["frames_with_estimate"] > 0

def test_debug_maps_show_the_colours_the_tracker_learned(tmp_path_factory, tmp_path):
    """``--debug-maps`` saves the maps the tracker computed: with a configured shirt colour that
    is not the person's (red; the scene's shirt is blue), the tracker learns blue from the images,
    and the saved shirt map shows the shirt that the configured colour does not."""
    import cv2

    from torchmocap.imaging import ImageLine
    from torchmocap.sources import DebugMaps, open_sequence

    seq_dir = tiny_scene(tmp_path_factory, "wave")
    cfg = replace_path(replace_path(TrackConfig(), "imaging.shirt_hsi", (330.0, 20.0, 0.35, 1.0, 0.08, 0.95)),
                       "filter.particles", 64)
    source = DebugMaps(open_sequence(seq_dir), tmp_path / "maps", every=2, imaging=cfg.imaging)
    track_sequence(source, tmp_path / "out", cfg, max_frames=4, quiet=True, log=lambda *a: None)
    names = sorted(p.name for p in (tmp_path / "maps").iterdir())
    assert names == [f"{i:06d}_{m}.png" for i in (0, 2) for m in ("gradient", "shirt", "skin")]
    saved = cv2.imread(str(tmp_path / "maps" / "000002_shirt.png"), cv2.IMREAD_GRAYSCALE) > 127
    frame = next(iter(open_sequence(seq_dir).frames(2, 3)))
    configured = ImageLine(cfg.imaging, backend="opencv")([frame.left, frame.right]).shirt
    assert int(configured.sum()) == 0  # the configured red finds nothing
    W = frame.left.shape[1]
    assert saved[:, :W].sum() > 200 and saved[:, W + 2:].sum() > 200
