"""``python -m torchmocap.refine`` and ``track --refine``: run folders that the reader takes."""

import json

import numpy as np
import pytest

from tests.conftest import tiny_scene
from torchmocap.outputs import load_run
from torchmocap.refine.__main__ import main as refine_main
from torchmocap.track import main as track_main


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return tiny_scene(tmp_path_factory, "wave")


@pytest.fixture(scope="module")
def run(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("refine_cli") / "run"
    assert track_main([scene, "--out", out, "--particles", "100", "--max-frames", "14", "--quiet",
                       "--device", "cpu"]) == 0
    return out


@pytest.mark.parametrize("mode", ["smooth", "trajectory", "frame"])
def test_refine_command_writes_a_run(scene, run, tmp_path, mode):
    out = tmp_path / mode
    assert refine_main([run, "--seq", scene, "--out", out, "--mode", mode, "--steps", "3"]) == 0
    before, after = load_run(run), load_run(out)
    assert after.state == before.state and np.array_equal(after.frames, before.frames)
    has = np.isfinite(before.q).all(1)
    assert has.any() and np.array_equal(np.isfinite(after.q).all(1), has)  # no estimate stays none
    assert not np.allclose(after.q[has], before.q[has])  # refined
    summary = json.loads((out / "summary.json").read_text())
    assert summary["refine"]["mode"] == mode and summary["finished"]
    assert "metrics" in summary and np.isfinite(summary["metrics"]["mpjpe_mm"])
    assert (out / "config.yaml").is_file() and (out / "subject.yaml").is_file()


def test_refine_command_refuses_the_run_itself_and_a_missing_run(scene, run, tmp_path, capsys):
    assert refine_main([run, "--seq", scene, "--out", run]) == 2
    assert "is the run to refine" in capsys.readouterr().err
    assert refine_main([tmp_path / "nothing", "--seq", scene, "--out", tmp_path / "o"]) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_track_refine_frame_times_the_refinement(scene, tmp_path):
    out = tmp_path / "run"
    assert track_main([scene, "--out", out, "--particles", "100", "--max-frames", "10", "--quiet", "--device", "cpu",
                       "--refine", "frame"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["per_stage_ms"]["refine"] > 0 and "refine_imaging" in summary["per_stage_ms"]
    assert load_run(out).q.shape[0] == 10
