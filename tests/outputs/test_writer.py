"""The run writer's batched flushes (torchmocap.outputs.writer.RunWriter): rows reach the files
every ``flush_frames`` frames or ``flush_s`` seconds, before every summary and at the close
(also on an exception), always as whole frames; a ``track`` run killed outright (SIGKILL)
keeps complete rows of every frame up to its last flush."""

import csv
import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conftest import REPO, tiny_scene
from torchmocap.outputs import RunWriter

DOFS, JOINTS = ["a", "b", "c"], ["head", "left_hand", "right_hand"]


def _result(i):
    return SimpleNamespace(index=i, time_s=i / 30.0, q=torch.tensor([i, 0.5, float("nan")]),
                           keypoints_mm=torch.full((3, 3), float(i)), confidence=0.25, state="tracking")


def _on_disk(path) -> list[list[str]]:
    """The rows another reader sees in ``path`` now (header excluded)."""
    with open(path, newline="") as fh:
        return list(csv.reader(fh))[1:]


def test_rows_reach_the_files_in_batches_of_whole_frames(tmp_path):
    w = RunWriter(tmp_path, DOFS, JOINTS, flush_frames=4, flush_s=3600.0)
    assert _on_disk(tmp_path / "poses.csv") == [] and _on_disk(tmp_path / "joints.csv") == []  # the headers are out
    counts = []
    for i in range(10):
        w.write(_result(i))
        counts.append((len(_on_disk(tmp_path / "poses.csv")), len(_on_disk(tmp_path / "joints.csv"))))
    assert counts == [(0, 0)] * 3 + [(4, 12)] * 4 + [(8, 24)] * 3  # after frames 4 and 8
    assert w.flushed_frames == 8 and w.pending == 2
    w.write_summary({"frames": 10})  # the summary never counts rows that are not on disk
    assert len(_on_disk(tmp_path / "poses.csv")) == 10
    w.write(_result(10))
    w.close()
    w.close()  # twice: nothing happens
    poses = _on_disk(tmp_path / "poses.csv")
    assert [r[0] for r in poses] == [str(i) for i in range(11)]
    assert poses[3] == ["3", "0.100000", "3", "0.5", "", "0.2500", "tracking"]
    joints = _on_disk(tmp_path / "joints.csv")
    assert len(joints) == 33 and joints[-1] == ["10", "right_hand", "10.000", "10.000", "10.000", "tracking"]


def test_a_batch_also_goes_out_after_flush_s(tmp_path):
    w = RunWriter(tmp_path, DOFS, JOINTS, flush_frames=1000, flush_s=0.2)
    w.write(_result(0))
    assert _on_disk(tmp_path / "poses.csv") == []
    time.sleep(0.25)
    w.write(_result(1))  # the first frame after flush_s flushes
    assert len(_on_disk(tmp_path / "poses.csv")) == 2
    w.close()
    with pytest.raises(ValueError, match="flush_frames"):
        RunWriter(tmp_path / "x", DOFS, JOINTS, flush_frames=0)


def test_an_exception_inside_the_run_keeps_the_rows(tmp_path):
    with pytest.raises(RuntimeError, match="boom"):
        with RunWriter(tmp_path, DOFS, JOINTS, flush_frames=100, flush_s=3600.0) as w:
            for i in range(5):
                w.write(_result(i))
            raise RuntimeError("boom")
    assert len(_on_disk(tmp_path / "poses.csv")) == 5 and len(_on_disk(tmp_path / "joints.csv")) == 15


def test_a_killed_track_run_keeps_whole_frames_up_to_its_last_flush(tmp_path_factory, tmp_path):
    """SIGKILL (no handler runs) once rows are on disk: both files end in whole lines, poses.csv
    holds frames 0..m-1 with m at least what was seen before the kill, and every one of them has
    all its key point rows in joints.csv (joints.csv is flushed first)."""
    seq = tiny_scene(tmp_path_factory, "wave")
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "torchmocap.track", str(seq), "--out", str(out), "--particles",
                             "2000", "--quiet"], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0, seen = time.monotonic(), 0
    try:
        while seen < 2:
            assert proc.poll() is None, "the run ended before the kill"
            assert time.monotonic() - t0 < 240, "no rows written"
            time.sleep(0.05)
            seen = max(0, (out / "poses.csv").read_text().count("\n") - 1) if (out / "poses.csv").exists() else 0
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    poses_text, joints_text = (out / "poses.csv").read_text(), (out / "joints.csv").read_text()
    assert poses_text.endswith("\n") and joints_text.endswith("\n")
    poses, joints = _on_disk(out / "poses.csv"), _on_disk(out / "joints.csv")
    frames = [int(r[0]) for r in poses]
    assert len(frames) >= seen and frames == list(range(len(frames))) and len(frames) < 30
    width = len(poses[0])
    assert all(len(r) == width for r in poses) and all(len(r) == 6 for r in joints)
    per_frame = np.bincount([int(r[0]) for r in joints])
    assert (per_frame[:len(frames)] == 11).all()  # every pose row's frame has its 11 key points
