"""Ctrl-C and SIGTERM: ``python -m torchmocap.track`` (and ``evaluate``) in a subprocess, stopped
once the first frames are written, end after the current frame with every output flushed,
``summary.json`` saying ``"interrupted": true`` and the frames done, one line on stderr, exit
code 130 / 143 and no traceback."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import REPO, tiny_scene

EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _rows(path) -> int:
    """Complete data rows of a CSV written by another process (a partial last line is not one)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    return max(0, text.count("\n") - 1)


def _start(args, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    env.pop("TORCHMOCAP_TRACEBACK", None)
    return subprocess.Popen([sys.executable, "-m", *args], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _signal_after(proc, poses_csv, sig, frames=2, timeout=240.0):
    t0 = time.monotonic()
    while _rows(poses_csv) < frames:
        assert proc.poll() is None, f"ended before the signal: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout, "no frames written"
        time.sleep(0.1)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_track_stops_after_the_current_frame(sig, tmp_path_factory, tmp_path):
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "run"
    proc = _start(["torchmocap.track", str(seq), "--out", str(out), "--particles", "2000", "--quiet"], tmp_path)
    rc, _, err = _signal_after(proc, out / "poses.csv", sig)
    assert rc == EXIT[sig], err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("interrupted after ") and f"outputs in {out}/" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "poses.csv", newline="") as fh:
        poses = list(csv.DictReader(fh))
    with open(out / "joints.csv", newline="") as fh:
        joint_frames = {r["frame"] for r in csv.DictReader(fh)}
    assert summary["interrupted"] is True and summary["finished"] is False
    assert summary["frames_done"] == summary["frames"] == len(poses) == len(joint_frames) >= 2
    assert summary["frames_planned"] == 30 > len(poses)
    assert f"interrupted after {len(poses)} of 30 frames" in lines[0]
    assert summary["ended_utc"] is not None


def test_evaluate_stops_on_sigterm(tmp_path_factory, tmp_path):
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "eval"
    proc = _start(["torchmocap.evaluate", str(seq), "--out", str(out), "--runs", "2", "--serial", "--particles",
                   "2000", "--quiet", "--no-plots"], tmp_path)
    rc, _, err = _signal_after(proc, out / "runs" / seq.name / "run0" / "poses.csv", signal.SIGTERM)
    assert rc == 143 and "Traceback" not in err, err
    assert err.strip().splitlines() == [f"interrupted after 0 of 2 runs; the runs' outputs in {out}/runs/ (no results)"]
    summary = json.loads((out / "runs" / seq.name / "run0" / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["frames_done"] == _rows(out / "runs" / seq.name / "run0" /
                                                                             "poses.csv")
    assert not (out / "results.json").exists() and not (out / "runs" / seq.name / "run1").exists()


def test_a_killed_run_leaves_its_starting_summary(tmp_path_factory, tmp_path):
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "run"
    proc = _start(["torchmocap.track", str(seq), "--out", str(out), "--particles", "2000", "--quiet"], tmp_path)
    _signal_after(proc, out / "poses.csv", signal.SIGKILL, frames=1)
    summary = json.loads((out / "summary.json").read_text())  # whole: written before the first frame
    assert summary["finished"] is False and summary["interrupted"] is False and summary["ended_utc"] is None
    assert summary["frames_planned"] == 30 and summary["inputs"]["calib.yaml"]["sha256"]
    assert _rows(out / "poses.csv") >= 1
