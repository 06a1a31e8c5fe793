"""``python -m torchmocap.evaluate SUITE --ray``: every run a Ray task on a local ``ray.init(num_cpus=2)``,
with the outputs and numbers of the local serial evaluation (the reference: the same runs in this
process, one by one); Ctrl-C keeps the completed runs; without Ray one error line."""

import contextlib
import io
import json
import os
import shutil
import sys
from pathlib import Path

import pytest
import ray  # a dev dependency (pyproject.toml), so CI runs these tests
import yaml
from conftest import TINY_SCENES, tiny_scene

from torchmocap.evaluate import main
from torchmocap.evaluation.jobs import EvaluationInterrupted
from torchmocap.evaluation.report import METRICS
from torchmocap.evaluation.suite import evaluate
from torchmocap.config import load_config, replace_path

PARTICLES, RUNS, FRAMES = 80, 1, 16
TIMING_KEYS = {"started_utc", "ended_utc", "fps", "tracking_fps", "per_stage_ms", "wall_s"}
"""summary.json keys that differ between any two runs (wall clock)."""


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("ray_suite")
    for name in TINY_SCENES:
        shutil.copytree(tiny_scene(tmp_path_factory, name), root / name)
    (root / "suite.yaml").write_text(yaml.safe_dump(dict(sequences=[dict(name=n) for n in TINY_SCENES])))
    preset = root.parent / "ray_preset.yaml"
    preset.write_text("tracker:\n  init_frames: 8\n")  # reach the tracking phase within the frames
    return root, preset


def _argv(suite, out, *extra):
    root, preset = suite
    return [str(root), "--out", str(out), "--runs", str(RUNS), "--particles", str(PARTICLES), "--device", "cpu",
            "--max-frames", str(FRAMES), "--config", str(preset), "--threads", "1", "--no-plots", "--quiet", *extra]


def _children() -> set[int]:
    """Process ids whose parent is this process (Linux /proc)."""
    me, out = os.getpid(), set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == me:
                out.add(int(stat.parent.name))
    return out


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray of 2 CPUs for the module; after it, no process of it is left."""
    before = _children()
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        yield
    finally:
        ray.shutdown()
    left = _children() - before
    assert not left, f"processes left by ray: {left}"


@pytest.fixture(scope="module")
def both(suite, ray_local, tmp_path_factory):
    """The serial evaluation in this process and the --ray one: {mode: OUT}."""
    import torch

    n = torch.get_num_threads()
    outs = {m: tmp_path_factory.mktemp(m) for m in ("serial", "ray")}
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(_argv(suite, outs["serial"], "--serial")) == 0
            assert main(_argv(suite, outs["ray"], "--ray")) == 0
    finally:
        torch.set_num_threads(n)
    return outs


def test_ray_equals_serial(both):
    res = {m: json.loads((out / "results.json").read_text()) for m, out in both.items()}
    assert res["ray"]["mode"] == "ray" and res["serial"]["mode"] == "serial"
    assert res["ray"]["threads"] == res["serial"]["threads"] == 1
    runs = [(r["sequence"], r["run"]) for r in res["serial"]["runs"]]
    assert runs == [(r["sequence"], r["run"]) for r in res["ray"]["runs"]] == [(n, 0) for n in TINY_SCENES]
    for name, run in runs:
        folders = {m: out / "runs" / name / f"run{run}" for m, out in both.items()}
        files = {m: sorted(p.name for p in f.iterdir()) for m, f in folders.items()}
        assert files["ray"] == files["serial"] and "joints.csv" in files["ray"]
        for f in ("joints.csv", "poses.csv", "config.yaml", "subject.yaml"):  # byte for byte
            assert (folders["ray"] / f).read_bytes() == (folders["serial"] / f).read_bytes(), (name, f)
        lines = (folders["ray"] / "joints.csv").read_text().splitlines()
        assert len(lines) == 1 + FRAMES * 11  # header + a row per frame and key point: the runs did track
        summary = {m: json.loads((f / "summary.json").read_text()) for m, f in folders.items()}
        assert summary["ray"]["finished"] and summary["ray"]["frames"] == FRAMES
        assert {k: v for k, v in summary["ray"].items() if k not in TIMING_KEYS} == \
            {k: v for k, v in summary["serial"].items() if k not in TIMING_KEYS}
    for rs, rr in zip(res["serial"]["runs"], res["ray"]["runs"]):
        assert rr["frame_error_mm"] == rs["frame_error_mm"]
        assert {k: v for k, v in rr["metrics"].items() if k != "fps"} == \
            {k: v for k, v in rs["metrics"].items() if k != "fps"}
    for scope in ("sequences", "overall"):
        agg = {m: res[m]["aggregate"][scope] for m in res}
        if scope == "sequences":
            agg = {m: {(n, k): v for n, e in a.items() for k, v in e.items() if k != "fps"} for m, a in agg.items()}
        else:
            agg = {m: {k: v for k, v in a.items() if k != "fps"} for m, a in agg.items()}
        assert agg["ray"] == agg["serial"]
    assert set(METRICS) - {"fps"} <= set(res["ray"]["aggregate"]["overall"])
    # the report: the same tables but for the fps column (the 12th cell) and the note's mode
    md = {m: (out / "results.md").read_text().replace(f"{m}, device", "MODE, device").split("## Error per joint")
          for m, out in both.items()}
    accuracy = {m: [[c for i, c in enumerate(row.split("|")) if i != 12] for row in text[0].splitlines()]
                for m, text in md.items()}
    assert accuracy["ray"] == accuracy["serial"] and md["ray"][1] == md["serial"][1]


def test_ctrl_c_keeps_completed_runs(suite, ray_local, tmp_path):
    """stop() after the first completed run: the other tasks are cancelled, the completed run
    folder is whole, no results are written."""
    root, preset = suite
    out = tmp_path / "eval"
    cfg = replace_path(replace_path(load_config(str(preset)), "filter.particles", PARTICLES), "compute.device", "cpu")

    def stop() -> bool:  # true once a run folder has its final summary
        return any(json.loads(p.read_text()).get("finished") for p in out.glob("runs/*/run*/summary.json"))

    with pytest.raises(EvaluationInterrupted) as exc:
        evaluate([root], out, cfg, runs=3, max_frames=FRAMES, plots=False, stop=stop, ray="local", ray_threads=1)
    assert 1 <= exc.value.runs_done < exc.value.runs == 6
    written = sorted(out.glob("runs/*/run*/summary.json"))
    assert len(written) == exc.value.runs_done and not (out / "results.json").exists()
    for p in written:
        assert json.loads(p.read_text())["frames"] == FRAMES
        assert len((p.parent / "joints.csv").read_text().splitlines()) == 1 + FRAMES * 11


def test_a_sequence_without_a_person_is_recorded_as_serial_does(suite, ray_local, tmp_path, capsys):
    """A sequence without a person (one noise image in every frame): the run's files are written, the run is
    recorded as failed with the serial run's reason, and the other sequences are evaluated."""
    import cv2
    import numpy as np

    seq = tmp_path / "noise"
    shutil.copytree(suite[0] / "wave", seq)
    frames = sorted(seq.glob("*/0*.png"))
    shape = cv2.imread(str(frames[0])).shape
    noise = cv2.imencode(".png", np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8))[1].tobytes()
    for png in frames:
        png.write_bytes(noise)
    results, folders = {}, {}
    for mode in ("--serial", "--ray"):
        out = tmp_path / mode.strip("-")
        argv = [str(seq), *_argv(suite, out, mode)]
        assert main(argv) == 0
        capsys.readouterr()
        results[mode] = json.loads((out / "results.json").read_text())
        folders[mode] = out / "runs" / "noise" / "run0"
    failed = {mode: [r for r in res["runs"] if r["error"]] for mode, res in results.items()}
    assert [r["sequence"] for r in failed["--ray"]] == ["noise"] == [r["sequence"] for r in failed["--serial"]]
    assert failed["--ray"][0]["error"] == failed["--serial"][0]["error"]
    assert failed["--ray"][0]["error"].startswith("no shirt colour shows a person")
    assert failed["--ray"][0]["metrics"]["frames_with_estimate"] == 0
    summary = json.loads((folders["--ray"] / "summary.json").read_text())
    assert summary["frames_done"] == FRAMES and "error" in summary
    assert (folders["--ray"] / "joints.csv").read_bytes() == (folders["--serial"] / "joints.csv").read_bytes()


def test_a_worker_without_the_sequence_says_so(suite, tmp_path):
    """The task on a node where the sequence folder is missing (called here, without Ray)."""
    from torchmocap.evaluation.cluster import _track_job
    from torchmocap.evaluation.jobs import RunJob
    from torchmocap.sources import SequenceError

    job = RunJob(tmp_path / "elsewhere" / "wave", "wave", 0, 0, tmp_path / "out")
    result = _track_job(job, load_config(str(suite[1])), FRAMES, 1)
    assert isinstance(result["error"], SequenceError) and result["summary"] is None and result["files"] == {}
    assert f"{job.sequence}: no sequence there on the Ray worker {result['node']}" in str(result["error"])


def test_without_ray_one_error_line(suite, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    assert main(_argv(suite, tmp_path / "o", "--ray")) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and 'pip install -e ".[cluster]"' in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # refused before OUT is made


@pytest.mark.parametrize("address", ["some/folder", "host", "ray:/x"])
def test_bad_address(suite, tmp_path, capsys, address):
    assert main(_argv(suite, tmp_path / "o", "--ray", address)) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "--ray: expected local, auto" in err
