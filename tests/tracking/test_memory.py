"""The memory estimate before particles are allocated (``tracking.memory``): against the peak
resident memory measured in a fresh process (/proc/self/status VmHWM), and the error it gives."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, tiny_scene
from torchmocap.config import ConfigError, load_config, replace_path
from torchmocap.sources import open_sequence
from torchmocap.tracking import Tracker
from torchmocap.tracking.memory import MEMORY_SHARE, check_particles_fit, step_bytes

MEASURE = r"""
import json, sys
import torch
torch.set_num_threads(1)
from torchmocap.config import load_config, replace_path
from torchmocap.sources import open_sequence
from torchmocap.tracking import Tracker
from torchmocap.tracking.memory import step_bytes

def peak():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024

seq_dir, preset, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
cfg = load_config(None if preset == "default" else preset)
seq = open_sequence(seq_dir)
frames = list(seq.frames(0, 3))
small = Tracker(replace_path(cfg, "filter.particles", 100), seq.rig, seq.subject, fps=seq.fps)
for f in frames:  # warm-up with 100 particles: imports, caches, the allocator's first arenas
    small.step(f.left, f.right, f.index)
before = peak()
tracker = Tracker(replace_path(cfg, "filter.particles", n), seq.rig, seq.subject, fps=seq.fps)
for f in frames:
    tracker.step(f.left, f.right, f.index)
print(json.dumps({"measured": peak() - before, "estimate": step_bytes(tracker)}))
"""


def _tracker(seq, n, preset=None):
    s = open_sequence(seq)
    return Tracker(replace_path(load_config(preset), "filter.particles", n), s.rig, s.subject, fps=s.fps)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
@pytest.mark.parametrize("preset", ["default", str(REPO / "configs" / "paper_exact.yaml")], ids=["default", "exact"])
def test_estimate_covers_the_measured_peak(preset, tmp_path_factory):
    seq = tiny_scene(tmp_path_factory, "wave")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    for var in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"):
        env.pop(var, None)
    # glibc's defaults, then every block on the heap: the allocator's worst fragmentation, which
    # a machine reaches once glibc's dynamic mmap threshold has risen (CI once measured 245 MB
    # where this machine's defaults gave 185 MB)
    all_heap = {**env, "MALLOC_MMAP_THRESHOLD_": str(2**30), "MALLOC_TRIM_THRESHOLD_": str(2**30)}
    measured = []
    for run_env in (env, all_heap):
        # the growth of the peak over a warm-up with 100 particles: what N particles add
        res = subprocess.run([sys.executable, "-c", MEASURE, str(seq), preset, "40000"], env=run_env,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        r = json.loads(res.stdout.strip().splitlines()[-1])
        assert r["measured"] > 5e6, r  # the measurement sees the particles (40000 x >= 240 B)
        measured.append(r["measured"])
    # covers the worst and is not far above it (the defaults' peak varies 1.5x from run to run)
    assert max(measured) <= r["estimate"] < 2.5 * max(measured), (measured, r["estimate"])


def test_error_names_the_largest_count_that_fits(tmp_path_factory):
    seq = tiny_scene(tmp_path_factory, "wave")
    tracker = _tracker(seq, 50000)
    need = step_bytes(tracker)
    assert check_particles_fit(tracker, available=int(need / MEMORY_SHARE) + 10) == need
    with pytest.raises(ConfigError, match="at most") as exc:
        check_particles_fit(tracker, available=need // 2)
    largest = int(str(exc.value).split("at most ")[1].split()[0])
    budget = int(MEMORY_SHARE * (need // 2))
    assert step_bytes(tracker, largest) <= budget < step_bytes(tracker, largest + 1)
    # linear in N beyond one likelihood chunk: twice the particles, about twice the bytes
    assert 1.6 < step_bytes(tracker, 200000) / step_bytes(tracker, 100000) < 2.0
    assert step_bytes(tracker, 1000, sequences=4) == step_bytes(tracker, 4000)
