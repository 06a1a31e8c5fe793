"""An estimate of the tracker's memory before any particle is allocated, so that a particle
count that cannot fit is a clear error with the largest count that does, rather than the
allocator's "can't allocate N bytes" in the middle of the first frame.

Where memory grows with the number of particles N (float32, 4 bytes a number):

- the particles ``q [N, D]`` and their copies in a filter step (propagated, noise, proposal,
  resampled, clamped): about ``Q_COPIES`` x N x D numbers;
- the hand proposal's forward kinematics of every particle at once (``HandProposal``; the FK
  frames ``[F, 4, 4, N]`` and the products that build them): about ``FK_COPIES`` x N x F x 16;
- the likelihood, evaluated in chunks of n = min(N, chunk) particles
  (``compute.fast_chunk_points`` / ``compute.chunk_particles``): per particle of a chunk its FK
  frames (as above) and its edge points of every camera ``[n, C, P, 2]`` with their values,
  masks and intermediates, about ``POINT_NUMBERS`` numbers per point (the reference path keeps
  more per point than the fast path).

The coefficients were measured (growth of the peak resident memory over 4 frames of a
160 x 120 scene between N = 20000 and 100000: 3.9 kB per particle with the default preset's
hand proposal, 0.24 kB without (``paper_exact``); the reference path, chunks of all N: 42 kB)
and rounded up; ``tests/tracking/test_memory.py`` checks the estimate against a measured peak.

The peak also depends on the C allocator. glibc serves large blocks by ``mmap`` and returns them
on free, until its dynamic mmap threshold has risen (it rises with every large block freed); from
then on they come from the heap, which fragments. The same 4 frames of 40000 particles (the
default preset) measured 179-258 MB with the allocator's defaults, from run to run, and up to
302 MB with every block on the heap (``MALLOC_MMAP_THRESHOLD_`` and ``MALLOC_TRIM_THRESHOLD_`` at
1 GB): :data:`HEAP_SLACK` covers the last.
"""

from __future__ import annotations

import os

import torch

from torchmocap.schema import ConfigError

__all__ = ["Q_COPIES", "FK_COPIES", "POINT_NUMBERS", "HEAP_SLACK", "MEMORY_SHARE", "available_bytes", "step_bytes",
           "check_particles_fit"]

Q_COPIES = 4
"""Copies of ``q [N, D]`` alive at the peak of a filter step."""
FK_COPIES = 4
"""Copies of the FK frames ``[F, 4, 4, N]`` alive at the peak of one FK (measured 3.4)."""
POINT_NUMBERS = {"fast": 10, "reference": 12}
"""Numbers (float32) held per edge point of a likelihood chunk, by path (measured about 9 and 8)."""
HEAP_SLACK = 1.45
"""Factor on the per-particle term above (the particles' copies and the hand proposal's FK, the
large blocks) for the heap's fragmentation: the all-heap peak over the estimate's sum was
302 / 244 MB = 1.24 on the default preset, with a margin (the peak varies 1.5x from run to run);
the ``paper_exact`` preset, without the hand proposal, measured 33-43 MB whatever the allocator
did."""
MEMORY_SHARE = 0.8
"""The share of the available memory a run may plan to use (the rest: the system, the images,
the other processes)."""
BYTES = 4


def available_bytes(device: torch.device) -> int:
    """Memory a run can still allocate on ``device``: CUDA's free memory, else the system's
    available memory (``MemAvailable`` of /proc/meminfo; else free pages x page size)."""
    if device.type == "cuda":
        free, _total = torch.cuda.mem_get_info(device)
        return int(free)
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 62  # unknown: do not refuse


def _shape(tracker) -> dict:
    lik = tracker.likelihood
    fast = bool(lik.use_fast_path)
    chunk = lik.fast_chunk() if fast else tracker.config.compute.chunk_particles
    return dict(D=tracker.model.D, F=int(len(tracker.model.fused_fk.parent)), C=len(tracker.rig.cameras),
                P=int(tracker.sampler.num_points), fast=fast, chunk=int(chunk),
                hand=tracker.hand_proposal is not None)


def step_bytes(tracker, n: int | None = None, sequences: int = 1) -> int:
    """Estimated peak bytes of one tracker step with ``n`` particles (default: the tracker's),
    for ``sequences`` sequences batched together (``BatchTracker``: S x n particles).

    Args:
        tracker: a constructed :class:`~torchmocap.tracking.Tracker` (construction allocates no
            particles).
    """
    s = _shape(tracker)
    n_all = (tracker.N if n is None else int(n)) * int(sequences)
    fk = FK_COPIES * s["F"] * 16
    per_particle = Q_COPIES * s["D"] + (fk if s["hand"] else 0)
    n_chunk = n_all if s["chunk"] <= 0 else min(n_all, s["chunk"])
    per_chunk_particle = fk + s["C"] * s["P"] * POINT_NUMBERS["fast" if s["fast"] else "reference"]
    return int(BYTES * (HEAP_SLACK * n_all * per_particle + n_chunk * per_chunk_particle))


def check_particles_fit(tracker, available: int | None = None, sequences: int = 1) -> int:
    """Raise a ConfigError when :func:`step_bytes` exceeds :data:`MEMORY_SHARE` of the memory
    ``available`` (default :func:`available_bytes` of the tracker's device); returns the estimate.

    The message names the estimate, the memory available and the largest particle count whose
    estimate fits.
    """
    need = step_bytes(tracker, sequences=sequences)
    total = available_bytes(tracker.device) if available is None else int(available)
    have = int(MEMORY_SHARE * total)
    if need <= have:
        return need
    lo, hi = 0, tracker.N  # the largest n with step_bytes(n) <= have (monotone in n)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if step_bytes(tracker, mid, sequences) <= have:
            lo = mid
        else:
            hi = mid - 1
    where = "GPU memory free" if tracker.device.type == "cuda" else "memory available"
    batch = f" x {sequences} sequences" if sequences > 1 else ""
    raise ConfigError(f"filter.particles = {tracker.N}{batch} needs about {need / 2**30:.1f} GiB, more than "
                      f"{MEMORY_SHARE:.0%} of the {total / 2**30:.1f} GiB of {where}; at most {lo} particles fit "
                      f"(--particles {lo} or fewer)")
