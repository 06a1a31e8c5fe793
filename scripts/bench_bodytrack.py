#!/usr/bin/env python
"""Per particle evaluation: PARSEC bodytrack and our tracker, side by side in one run.

    python scripts/bench_bodytrack.py --parsec PARSEC [--scene SEQ] [--out table.md]

PARSEC (``--parsec``): a git mirror of the PARSEC suite (bare or not) or an unpacked PARSEC
tree, e.g. ``git clone https://github.com/bamos/parsec-benchmark`` (or ``git clone --mirror``).
bodytrack (``pkgs/apps/bodytrack``: Deutscher's
annealed particle filter, Intel 2006, Apache 2.0) is extracted into ``--work`` (default a
temporary folder) and built there with g++: its pthreads version, the .cpp files compiled
directly (no configure / automake) with PARSEC's gcc flags (``config/gcc.bldconf`` +
``pkgs/apps/bodytrack/parsec/gcc-pthreads.bldconf``: -O3 -funroll-loops -fprefetch-loop-arrays
-fpermissive -fexceptions) and the defines configure would write to config.h (``USE_THREADS``,
``HAVE_LIBPTHREAD``, ``HAVE_STDINT_H``; without the last, FlexIO reads the BMP headers with a
64-bit ``DWORD`` and loads no image), in C++98 (``-std=gnu++98``: the sources use dynamic
exception specifications, which g++'s default C++17 rejects). Nothing of bodytrack is kept in
this repository.

Method (both sides timed the same way, in one process, alternating: bodytrack, our presets,
bodytrack, ...; the machine's speed drifts, so only figures of one run compare):

- bodytrack: ``bodytrack sequenceB_1 CAMERAS 1 N LAYERS 2 THREADS 0`` (PARSEC's test input:
  one frame of 4 cameras, 640 x 480; thread model 2 = pthreads, no BMP output) at two particle
  counts N1 < N2. One run evaluates N particles once at the start (``InitializeParticles``)
  and N per annealing layer per frame, so per evaluation =
  (t(N2) - t(N1)) / ((N2 - N1) x (1 + LAYERS x FRAMES)); the difference removes start-up, image
  loading and the image line. (Counting only the layers, 5 x 7000 = 35000, as issue 17 did,
  gives a figure 6/5 larger than this one.)
- ours: ``Tracker.step`` on consecutive frames of a real scene (the whole step: image line,
  blobs, resample, propagate, the hand proposal, FK, projection, likelihood, estimate), with
  ``filter.annealing_layers`` = LAYERS, at N1 < N2 particles, each preset given (default
  ``configs/paper_plus.yaml`` and ``configs/fast.yaml``). Every tracker first runs
  ``tracker.init_frames`` + 2 frames (the start-up search, and torch.compile's first calls), so
  that the timed steps are tracking steps; ``--init-frames`` (default 3, instead of the presets'
  20) keeps that warm-up short at N = 10000: it changes how the track starts, not what a
  tracking step computes. The N1 and N2 trackers step in turns (N1, N2, N1, ...), and the
  likelihood's rows are counted as the filter calls it; per evaluation =
  (t(N2) - t(N1)) / (rows(N2) - rows(N1)).
- wall time (``time.perf_counter``) and CPU time (bodytrack: the child's user + system time;
  ours: ``time.process_time``, all threads) are both printed, each repetition's wall figure and
  the medians over the repetitions, and the ratios bodytrack / ours of both medians. Threads:
  bodytrack ``--threads`` pthreads, torch and OpenCV ``--threads`` threads. On a machine whose
  cores are oversubscribed, 2 torch threads lose far more than bodytrack's 2 pthreads (every
  torch op ends at a barrier that waits for a descheduled thread; bodytrack's threads take
  particles from a ticket dispenser): there ``--threads 1`` (and the CPU column) is the
  comparison to trust, and the load average printed says which case a run was.

``--profile`` adds, for each preset at N2: the time of the fast path's stages on the timed
frame's maps (FK + edge points, map reads, cue maths, per evaluation) and torch.profiler's top
operators over one ``Tracker.step``.
"""
from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchmocap.config import load_config, replace_path  # noqa: E402
from torchmocap.sources import open_sequence  # noqa: E402
from torchmocap.tracking.likelihood import split_particles  # noqa: E402
from torchmocap.tracking.tracker import Tracker  # noqa: E402

BODYTRACK = "pkgs/apps/bodytrack"
SOURCES = (["FlexImageLib/FlexImage.cpp", "FlexImageLib/FlexIO.cpp"]
           + [f"TrackingBenchmark/{n}.cpp" for n in (
               "AnnealingFactor", "BodyGeometry", "BodyPose", "CameraModel", "CovarianceMatrix", "ImageMeasurements",
               "ImageProjection", "RandomGenerator", "TrackingModel", "main", "TrackingModelPthread", "AsyncIO")]
           + [f"TrackingBenchmark/threads/{n}.cpp" for n in (
               "Thread", "ThreadGroup", "WorkerGroup", "Mutex", "Condition", "Barrier", "RWLock")])
"""bodytrack's pthreads build (src/TrackingBenchmark/Makefile.am with ENABLE_THREADS, FlexImageLib, threads/)."""
CXXFLAGS = ["-std=gnu++98", "-O3", "-funroll-loops", "-fprefetch-loop-arrays", "-fpermissive", "-fexceptions",
            "-pthread", "-DHAVE_CONFIG_H"]
CONFIG_H = "#define USE_THREADS 1\n#define HAVE_LIBPTHREAD 1\n#define HAVE_STDINT_H 1\n"


class BenchError(Exception):
    """A problem with the PARSEC tree, the compiler or a bodytrack run (one ``error:`` line)."""


# ---------------------------------------------------------------------------------- bodytrack
def extract_bodytrack(parsec: Path, work: Path) -> Path:
    """Copy ``pkgs/apps/bodytrack`` of a git mirror or an unpacked PARSEC tree to ``work/bodytrack``."""
    dest = work / "bodytrack"
    if (dest / "src/TrackingBenchmark/main.cpp").is_file():
        return dest
    if not parsec.exists():
        raise BenchError(f"--parsec {parsec}: no such file or folder")
    tree = next((p for p in (parsec / BODYTRACK, parsec) if (p / "src/TrackingBenchmark/main.cpp").is_file()), None)
    if tree is not None:
        shutil.copytree(tree, dest)
        return dest
    git = shutil.which("git")
    is_git = git is not None and subprocess.run([git, "--git-dir", str(parsec), "rev-parse", "HEAD"],
                                                capture_output=True).returncode == 0
    if not is_git and git is not None and (parsec / ".git").exists():
        parsec, is_git = parsec / ".git", True
    if not is_git:
        raise BenchError(f"--parsec {parsec}: neither a PARSEC tree ({BODYTRACK}/src/TrackingBenchmark/main.cpp "
                         f"missing) nor a git repository{' (git not found)' if git is None else ''}")
    listing = subprocess.run([git, "--git-dir", str(parsec), "ls-tree", "--name-only", f"HEAD:{BODYTRACK}"],
                             capture_output=True, text=True)
    if listing.returncode != 0 or "src" not in listing.stdout.split():
        raise BenchError(f"--parsec {parsec}: the repository's HEAD has no {BODYTRACK}/src (is it PARSEC?)")
    dest.mkdir(parents=True)
    archive = subprocess.run([git, "--git-dir", str(parsec), "archive", "--format=tar", f"HEAD:{BODYTRACK}"],
                             capture_output=True)
    if archive.returncode != 0:
        raise BenchError(f"--parsec {parsec}: git archive of {BODYTRACK} failed: "
                         f"{archive.stderr.decode(errors='replace').strip()}")
    subprocess.run(["tar", "x", "-C", str(dest)], input=archive.stdout, check=True)
    if not (dest / "src/TrackingBenchmark/main.cpp").is_file():
        raise BenchError(f"--parsec {parsec}: {BODYTRACK}/src/TrackingBenchmark/main.cpp missing")
    return dest


def build_bodytrack(tree: Path, work: Path) -> Path:
    """Compile bodytrack's pthreads version into ``work/build/bodytrack`` (kept between runs of one --work)."""
    cxx = os.environ.get("CXX") or shutil.which("g++")
    if cxx is None or shutil.which(cxx) is None:
        raise BenchError("g++ not found (set CXX to a C++ compiler, or install g++)")
    build = work / "build"
    build.mkdir(exist_ok=True)
    binary, stamp = build / "bodytrack", build / "flags.txt"
    flags = " ".join([cxx, *CXXFLAGS])
    if binary.is_file() and stamp.is_file() and stamp.read_text() == flags:
        return binary
    src = tree / "src"
    missing = [s for s in SOURCES if not (src / s).is_file()]
    if missing:
        raise BenchError(f"{src}: bodytrack sources missing: {', '.join(missing)}")
    (build / "config.h").write_text(CONFIG_H)
    cmd = [cxx, *CXXFLAGS, f"-I{build}", f"-I{src / 'FlexImageLib'}", f"-I{src / 'TrackingBenchmark'}",
           *[str(src / s) for s in SOURCES], "-o", str(binary), "-lm"]
    print(f"building bodytrack: {' '.join(cmd[:len(CXXFLAGS) + 1])} ... ({len(SOURCES)} files)", flush=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        errors = [line for line in done.stderr.splitlines() if "error" in line][:5]
        raise BenchError(f"building bodytrack failed ({cxx}):\n" + "\n".join(errors or done.stderr.splitlines()[-5:]))
    stamp.write_text(flags)
    return binary


def unpack_input(tree: Path, work: Path) -> Path:
    """``inputs/input_test.tar`` (sequenceB_1) unpacked into ``work/run``; returns ``work/run``."""
    run = work / "run"
    if (run / "sequenceB_1/CAM1/image0000.bmp").is_file():
        return run
    tar = tree / "inputs/input_test.tar"
    if not tar.is_file() or tar.stat().st_size < 10000:
        raise BenchError(f"{tar}: missing or not the input archive (a Git LFS pointer?)")
    run.mkdir(exist_ok=True)
    with tarfile.open(tar) as t:
        t.extractall(run)
    return run


def run_bodytrack(binary: Path, run: Path, cameras: int, particles: int, layers: int, threads: int) -> tuple[float, float]:
    """(wall s, CPU s) of one bodytrack run on sequenceB_1, one frame."""
    cmd = [str(binary), "sequenceB_1", str(cameras), "1", str(particles), str(layers), "2", str(threads), "0"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=run, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = done.stdout + done.stderr
    poses = (run / "sequenceB_1/poses.txt").read_text().split() if (run / "sequenceB_1/poses.txt").is_file() else []
    bad = done.returncode != 0 or "Processing frame 0" not in out or re.search(r"Unable|Error|Resampling", out)
    if bad or not poses or not np.isfinite(np.array(poses, dtype=float)).all():
        raise BenchError(f"bodytrack run failed or degenerate ({' '.join(cmd)} in {run}): "
                         f"{out.strip().splitlines()[-3:]} poses {poses[:3]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


# ---------------------------------------------------------------------------------- ours
class Ours:
    """One preset at one N: a tracker warmed up on the scene, stepping on from there."""

    def __init__(self, config_path: str, n: int, layers: int, seq, warmup_frames: int | None, init_frames: int | None):
        cfg = load_config(config_path)
        cfg = replace_path(replace_path(cfg, "filter.particles", n), "filter.annealing_layers", layers)
        if init_frames is not None:
            cfg = replace_path(cfg, "tracker.init_frames", init_frames)
        cfg = replace_path(cfg, "compute.device", "cpu")
        self.name, self.n, self.seq = Path(config_path).stem, n, seq
        self.tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
        self.rows = 0
        make = self.tracker.likelihood.make

        def counting_make(*args, **kwargs):  # counts the rows the filter evaluates (no change to the tracker)
            fn = make(*args, **kwargs)

            def counted(q):
                self.rows += q.shape[:-1].numel()
                return fn(q)
            return counted
        self.tracker.likelihood.make = counting_make
        self.next = 0
        warm = cfg.tracker.init_frames + 2 if warmup_frames is None else warmup_frames
        with torch.inference_mode():
            for _ in range(warm):
                self.step()

    def step(self):
        f = self.seq[self.next % self.seq.num_frames]
        self.next += 1
        return self.tracker.step(f.left, f.right, f.index, f.time_s)

    def time_steps(self, frames: int) -> tuple[float, float, int, list[str]]:
        """(wall s, CPU s, rows evaluated, states) of ``frames`` consecutive steps."""
        frames_data = [self.seq[(self.next + k) % self.seq.num_frames] for k in range(frames)]  # read outside the clock
        self.next += frames
        rows0, states = self.rows, []
        with torch.inference_mode():
            c0, t0 = time.process_time(), time.perf_counter()
            for f in frames_data:
                states.append(self.tracker.step(f.left, f.right, f.index, f.time_s).state)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return wall, cpu, self.rows - rows0, states


def interleaved(a: Ours, b: Ours, frames: int):
    """``Ours.time_steps`` of ``a`` and ``b`` summed over ``frames`` steps taken in turns (a, b,
    a, b, ...: the machine's drift falls on both)."""
    sums = [[0.0, 0.0, 0, []], [0.0, 0.0, 0, []]]
    for _ in range(frames):
        for total, ours in zip(sums, (a, b)):
            for i, v in enumerate(ours.time_steps(1)):
                total[i] += v
    return sums


def profile_preset(ours: Ours, repeats: int) -> list[str]:
    """The fast path's stages on the next frame (ms per call over the N2 cloud, us per
    evaluation) and torch.profiler's top operators of one step."""
    tr = ours.tracker
    f = ours.seq[ours.next % ours.seq.num_frames]
    lines = [f"### {ours.name}, N = {ours.n}, {tr.config.filter.annealing_layers} layers: where the step's time goes", ""]
    with torch.inference_mode():
        maps = tr.image_maps(np.stack((f.left, f.right)))
        blobs, _ = tr.perceive(maps)
        torso = tr.measure_torso(maps)
        q = tr.state.q
        if tr.likelihood.use_fast_path:
            chunks = split_particles(q, tr.likelihood.fast_chunk())
            project, read, score = tr.likelihood.fast_stages(
                maps.gradient, blobs.positions_mm.to(tr.device), blobs.present.to(tr.device), torso)
            projected = [project(c) for c in chunks]
            sums = [read(p) for p, _ in projected]
            stages = {"FK (frames_fn)": lambda: [tr.likelihood.frames_fn(c) for c in chunks],
                      "FK + edge points (project)": lambda: [project(c) for c in chunks],
                      "map reads (read: grid_sample + sums)": lambda: [read(p) for p, _ in projected],
                      "cue maths + prior (score)": lambda: [score(c, s, m) for c, s, (_, m) in zip(chunks, sums, projected)],
                      "whole likelihood (make(...)(q))": lambda: tr.likelihood.make(maps, blobs, torso=torso)(q)}
            lines += [f"{len(chunks)} chunks of {chunks[0].shape[0]} particles; {len(tr.rig.cameras)} cameras x "
                      f"{tr.sampler.num_points} edge points", "", "| stage | ms per call (wall) | us per evaluation |",
                      "|---|---:|---:|"]
            for name, fn in stages.items():
                fn()
                samples = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    fn()
                    samples.append(time.perf_counter() - t0)
                ms = 1e3 * float(np.median(samples))
                lines.append(f"| {name} | {ms:.1f} | {ms * 1e3 / q.shape[0]:.2f} |")
            lines.append("")
        from torch.profiler import ProfilerActivity, profile
        ours.step()
        f = ours.seq[ours.next % ours.seq.num_frames]
        ours.next += 1
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            tr.step(f.left, f.right, f.index, f.time_s)
    lines += ["torch.profiler, one Tracker.step (self CPU time, top 15):", "", "```",
              prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=50),
              "```", ""]
    return lines


# ---------------------------------------------------------------------------------- report
def per_eval_us(t1: float, t2: float, evals: float) -> float:
    return 1e6 * (t2 - t1) / evals


def load_scene(scene: str | None, frames_needed: int):
    """The sequence to track (``--scene``, or a rendered procedural:wave cluttered scene) and its temp dir."""
    if scene:
        return open_sequence(scene), None
    from torchmocap.synth.scene import make_scene

    tmp = tempfile.TemporaryDirectory(prefix="torchmocap-bt-")
    path = Path(tmp.name) / "wave"
    make_scene("procedural:wave", "cluttered", frames_needed / 30.0 + 0.1, 0, path, width=320, height=240)
    return open_sequence(path), tmp


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parsec", required=True, help="PARSEC git mirror or unpacked tree")
    ap.add_argument("--work", default=None, help="scratch folder for bodytrack (default: a temporary one)")
    ap.add_argument("--scene", default=None, help="sequence folder for our tracker (default: render procedural:wave)")
    ap.add_argument("--configs", nargs="+", default=["configs/paper_plus.yaml", "configs/fast.yaml"])
    ap.add_argument("--bodytrack-particles", type=int, nargs=2, default=[1000, 8000])
    ap.add_argument("--particles", type=int, nargs=2, default=[1000, 10000], help="our N1 N2")
    ap.add_argument("--layers", type=int, default=5, help="annealing layers, both sides")
    ap.add_argument("--cameras", type=int, default=2, help="bodytrack's cameras (1-4; ours: the rig's 2)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="alternating repetitions")
    ap.add_argument("--frames", type=int, default=2, help="our timed steps per repetition and tracker")
    ap.add_argument("--warmup-frames", type=int, default=None, help="default: tracker.init_frames + 2")
    ap.add_argument("--init-frames", type=int, default=3,
                    help="tracker.init_frames for the benchmark (the start-up search's frames; -1: the preset's)")
    ap.add_argument("--profile", action="store_true", help="profile our step at N2 (each preset)")
    ap.add_argument("--out", default=None, help="write the table (markdown) here")
    args = ap.parse_args(argv)
    if args.init_frames is not None and args.init_frames < 0:
        args.init_frames = None
    import cv2

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    scratch = tempfile.TemporaryDirectory(prefix="bodytrack-") if args.work is None else None
    work = Path(args.work if args.work else scratch.name).resolve()
    work.mkdir(parents=True, exist_ok=True)
    try:
        tree = extract_bodytrack(Path(args.parsec).resolve(), work)
        binary = build_bodytrack(tree, work)
        run = unpack_input(tree, work)
        seq, tmp = load_scene(args.scene, 40 + args.repeats * args.frames)
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    b1, b2 = args.bodytrack_particles
    n1, n2 = args.particles
    bt_evals = (b2 - b1) * (1 + args.layers * 1)
    load0 = os.getloadavg()
    print(f"bodytrack {binary}; ours on {seq.path} ({seq.rig.width}x{seq.rig.height}, {seq.num_frames} frames); "
          f"load average {load0[0]:.1f}; {os.cpu_count()} cores; torch {torch.__version__}, {args.threads} threads",
          flush=True)
    trackers = {}
    for c in args.configs:
        for n in (n1, n2):
            t0 = time.perf_counter()
            trackers[c, n] = Ours(c, n, args.layers, seq, args.warmup_frames, args.init_frames)
            print(f"  warmed up {Path(c).stem} N={n} ({time.perf_counter() - t0:.0f} s)", flush=True)
    reps: list[dict] = []
    try:
        for r in range(args.repeats):
            rep = {}
            (w1, c1), (w2, c2) = (run_bodytrack(binary, run, args.cameras, b, args.layers, args.threads) for b in (b1, b2))
            rep["bodytrack"] = (per_eval_us(w1, w2, bt_evals), per_eval_us(c1, c2, bt_evals), "")
            for c in args.configs:
                s1, s2 = interleaved(trackers[c, n1], trackers[c, n2], args.frames)
                evals = s2[2] - s1[2]
                odd = sorted({s for s in s1[3] + s2[3] if s != "tracking"})
                notes = [f"states {','.join(odd)}"] if odd else []
                if (s1[2], s2[2]) != (args.frames * n1 * args.layers, args.frames * n2 * args.layers):
                    notes.append("not all steps ran the configured filter (start-up search or re-initialisation)")
                rep[c] = (per_eval_us(s1[0], s2[0], evals), per_eval_us(s1[1], s2[1], evals), "; ".join(notes))
            reps.append(rep)
            print(f"  repetition {r + 1}: " + "; ".join(f"{Path(k).stem} {v[0]:.2f} us" for k, v in rep.items()),
                  flush=True)
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    load1 = os.getloadavg()
    names = ["bodytrack"] + list(args.configs)
    med = {k: float(np.median([rep[k][0] for rep in reps])) for k in names}
    med_cpu = {k: float(np.median([rep[k][1] for rep in reps])) for k in names}
    lines = [
        f"Per particle evaluation, one run ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} "
        f"cores, load average {load0[0]:.1f} before, {load1[0]:.1f} after); {args.layers} annealing layers; "
        f"{args.threads} threads each; repetitions alternate bodytrack and ours.", "",
        f"- bodytrack (PARSEC, pthreads, g++ -O3): sequenceB_1, {args.cameras} cameras, 640x480, 1 frame, "
        f"N = {b2} minus N = {b1}, over {bt_evals} evaluations ((N2 - N1) x (1 + {args.layers} layers)).",
        f"- ours: Tracker.step on {args.frames} consecutive frames of {seq.path.name} ({seq.rig.width}x{seq.rig.height},"
        f" 2 cameras) per repetition, N = {n2} minus N = {n1}, over the likelihood rows counted; after "
        f"{trackers[args.configs[0], n1].next - args.frames * len(reps)} warm-up frames (tracker.init_frames "
        f"{'as preset' if args.init_frames is None else args.init_frames}).", "",
        "| | " + " | ".join(f"rep {i + 1} us" for i in range(len(reps))) + " | median us (wall) | median us (CPU) |"
        " bodytrack / ours (wall) | (CPU) |", "|---|" + "---:|" * (len(reps) + 4)]
    for k in names:
        label = "bodytrack" if k == "bodytrack" else f"ours, {Path(k).name}"
        notes = "; ".join(sorted({rep[k][2] for rep in reps if rep[k][2]}))
        ratio = "1 | 1" if k == "bodytrack" else \
            f"{med['bodytrack'] / med[k]:.2f}x | {med_cpu['bodytrack'] / med_cpu[k]:.2f}x"
        lines.append(f"| {label}{f' ({notes})' if notes else ''} | " + " | ".join(f"{rep[k][0]:.2f}" for rep in reps)
                     + f" | {med[k]:.2f} | {med_cpu[k]:.2f} | {ratio} |")
    lines.append("")
    if args.profile:
        for c in args.configs:
            lines += profile_preset(trackers[c, n2], repeats=3)
    text = "\n".join(lines)
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
        print(f"wrote {args.out}")
    if tmp is not None:
        tmp.cleanup()
    if scratch is not None:
        scratch.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
