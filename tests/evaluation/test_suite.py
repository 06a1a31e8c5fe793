"""``python -m torchmocap.evaluate`` on a tiny suite of two scenes: files, tables, numbers."""

import csv
import json

import numpy as np
import pytest
from conftest import TINY_SCENES as SCENES, tiny_scene
import torch
import yaml

from torchmocap.evaluate import main
from torchmocap.evaluation.jobs import expand_sequences
from torchmocap.evaluation.report import load_estimates
from torchmocap.sources import open_sequence
from torchmocap.metrics import summarise

PARTICLES, RUNS, FRAMES = 120, 2, 24




@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """The two scenes as a suite folder (suite.yaml), plus a sequence without ground truth."""
    import shutil

    root = tmp_path_factory.mktemp("suite")
    for name in SCENES:
        shutil.copytree(tiny_scene(tmp_path_factory, name), root / name)
    shutil.copytree(root / "wave", root / "no_truth")
    shutil.rmtree(root / "no_truth" / "truth")
    entries = [dict(name=n, frames=30) for n in ("wave", "turn", "no_truth")]
    (root / "suite.yaml").write_text(yaml.safe_dump(dict(sequences=entries)))
    return root


@pytest.fixture(scope="module")
def runs(suite, tmp_path_factory):
    """The CLI in both modes on the suite: {mode: (out folder, stdout)}."""
    import contextlib
    import io

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    preset = tmp_path_factory.mktemp("preset") / "short_search.yaml"
    preset.write_text("tracker:\n  init_frames: 12\n")  # reach the tracking phase within the 24 frames
    out = {}
    try:
        for mode in ("--batched", "--serial"):
            folder = tmp_path_factory.mktemp("eval" + mode.strip("-"))
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                rc = main([str(suite), "--out", str(folder), "--runs", str(RUNS), "--particles", str(PARTICLES),
                           "--device", "cpu", mode, "--quiet", "--max-frames", str(FRAMES), "--config", str(preset)])
            assert rc == 0
            out[mode.strip("-")] = (folder, buf.getvalue())
    finally:
        torch.set_num_threads(n)
    return out


def test_expand_sequences(suite, tmp_path):
    assert [p.name for p in expand_sequences([suite])] == ["wave", "turn", "no_truth"]  # suite.yaml order
    (suite / "suite.yaml").rename(tmp_path / "suite.yaml")
    try:  # without suite.yaml: every sequence subfolder, sorted
        assert [p.name for p in expand_sequences([suite])] == ["no_truth", "turn", "wave"]
    finally:
        (tmp_path / "suite.yaml").rename(suite / "suite.yaml")
    assert [p.name for p in expand_sequences([suite / "turn", suite, suite / "turn"])] == ["turn", "wave", "no_truth"]


@pytest.mark.parametrize("mode", ["batched", "serial"])
def test_files_tables_and_numbers(runs, suite, mode):
    out, stdout = runs[mode]
    for name in ("results.json", "results.csv", "results.md", "per_joint.png", "error_over_time_wave.png",
                 "error_over_time_turn.png", "config.yaml"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    results = json.loads((out / "results.json").read_text())
    assert results["mode"] == mode and results["skipped"] == [str(suite / "no_truth")]
    assert results["config"]["tracker"]["init_frames"] == 12 and results["config"]["filter"]["particles"] == PARTICLES
    assert [(r["sequence"], r["run"], r["seed"]) for r in results["runs"]] == [
        ("wave", 0, 0), ("wave", 1, 1), ("turn", 0, 0), ("turn", 1, 1)]
    # the printed and written table: one row per sequence and the overall row
    md = (out / "results.md").read_text()
    table = md.split("## Accuracy per sequence")[1].split("\n\n")[1].splitlines()
    assert [row.split("|")[1].strip() for row in table[2:]] == ["wave", "turn", "**overall**"]
    assert table[2].split("|")[2].strip() == str(RUNS) and "±" in table[2]
    assert table[0] in stdout
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and rows[0]["sequence"] == "wave"
    # every number comes from metrics.summarise of the written joints.csv / poses.csv
    for rec, row in zip(results["runs"], rows):
        with open_sequence(suite / rec["sequence"]) as seq:
            names = list(seq.truth_joint_names)
            est, q, dofs = load_estimates(out / "runs" / rec["sequence"] / f"run{rec['run']}", names, FRAMES)
            assert np.isfinite(est).all() and est.shape == (FRAMES, 11, 3) and rec["frames"] == FRAMES
            want = summarise(est, seq.truth_joints_mm[:FRAMES], names, q, seq.truth_poses[1][:FRAMES], dofs)
        for key in ("mpjpe_mm", "pck100", "frames_to_init", "lost_frames_after_init"):
            assert rec["metrics"][key] == pytest.approx(want[key]), key
            assert float(row[key]) == pytest.approx(want[key], rel=1e-5), key
        assert rec["metrics"]["per_joint_mm"] == pytest.approx(want["per_joint_mm"])
        assert np.nanmean(np.array(rec["frame_error_mm"], dtype=float)) == pytest.approx(want["mpjpe_mm"], abs=0.01)
        assert rec["metrics"]["fps"] > 0
    # aggregates: mean and std over the runs of each sequence; overall mean over sequences
    agg = results["aggregate"]
    for name in ("wave", "turn"):
        vals = [r["metrics"]["mpjpe_mm"] for r in results["runs"] if r["sequence"] == name]
        assert agg["sequences"][name]["mpjpe_mm"]["mean"] == pytest.approx(np.mean(vals))
        assert agg["sequences"][name]["mpjpe_mm"]["std"] == pytest.approx(np.std(vals, ddof=1))
        assert f"{np.mean(vals):.1f} ± {np.std(vals, ddof=1):.1f}" in md
    assert agg["overall"]["mpjpe_mm"]["mean"] == pytest.approx(
        np.mean([agg["sequences"][n]["mpjpe_mm"]["mean"] for n in ("wave", "turn")]))
    per_run = [np.mean([r["metrics"]["mpjpe_mm"] for r in results["runs"] if r["run"] == k]) for k in range(RUNS)]
    assert agg["overall"]["mpjpe_mm"]["std"] == pytest.approx(np.std(per_run, ddof=1))


def test_batched_and_serial_agree_statistically(runs):
    """Same four runs (2 sequences x 2 seeds) in one batch (S = 4) and one by one.

    Threshold: at N = 120 one run's MPJPE over these 24 frames spreads by ~35 mm (std) from seed
    to seed (the search phase included), so a mean of 4 runs has a standard error of ~18 mm and
    the difference of the two modes' means ~25 mm; 75 mm is 3 of those.
    """
    res = {m: json.loads((runs[m][0] / "results.json").read_text()) for m in runs}
    mpjpe = {m: np.array([r["metrics"]["mpjpe_mm"] for r in res[m]["runs"]]) for m in res}
    assert abs(mpjpe["batched"].mean() - mpjpe["serial"].mean()) < 75.0, mpjpe
    assert mpjpe["batched"].max() < 400.0, mpjpe  # near the person (the filter ran)
    assert all(r["batch_size"] == 4 for r in res["batched"]["runs"])
    assert all(r["batch_size"] == 1 for r in res["serial"]["runs"])
    # the seeds of one sequence are different runs in both modes
    for m in res:
        assert res[m]["runs"][0]["frame_error_mm"] != res[m]["runs"][1]["frame_error_mm"]


def test_cli_errors(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "neither a sequence" in capsys.readouterr().err
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # an argparse usage error (positive_int)
        main([str(empty), "--out", str(tmp_path / "o"), "--runs", "0"])
    assert exc.value.code == 2 and "--runs" in capsys.readouterr().err
