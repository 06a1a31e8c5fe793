"""Evaluate a configuration on sequences with ground truth: :func:`evaluate` tracks every
sequence R times (seeds 0..R-1; :mod:`~torchmocap.evaluation.jobs`), measures each run from its
written outputs and writes the results (:mod:`~torchmocap.evaluation.report`; docs/formats.md §6).
``python -m torchmocap.evaluate`` is its command line.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Callable, Sequence

import torch

from torchmocap.config import config_to_dict, save_config
from torchmocap.evaluation.cluster import check_address, ray_session, require_ray, run_ray
from torchmocap.evaluation.jobs import expand_sequences, make_jobs, run_batched, run_serial
from torchmocap.evaluation.report import aggregate, measure_run, plot_results, write_results
from torchmocap.outputs.run_folder import prepare_output_folder
from torchmocap.pipeline import software_versions
from torchmocap.sources import SequenceError
from torchmocap.tracking import resolve_device

__all__ = ["evaluate"]


def evaluate(paths: Sequence, out, cfg, runs: int = 3, batched: bool | None = None, max_frames: int | None = None,
             max_batch: int = 8, plots: bool = True, quiet: bool = True, log: Callable = print,
             overwrite: bool = False, stop: Callable[[], bool] | None = None, ray: str | None = None,
             ray_threads: int = 1) -> dict:
    """Evaluate ``cfg`` on the sequences of ``paths`` (sequence or suite folders); writes OUT:
    ``config.yaml``, ``results.json``, ``results.csv``, ``results.md``, the plots (unless
    ``plots`` is False) and ``runs/<sequence>/run<r>/``.

    OUT is refused when it holds another evaluation (unless ``overwrite``: its files are
    removed first) or lies inside one of ``paths`` (``outputs.prepare_output_folder``).
    ``stop()`` true: the runs end after the current frame (``jobs.EvaluationInterrupted``).

    ``batched``: True (``run_batched``), False (``run_serial``), None: batched on CUDA only
    (where it pays; see :mod:`torchmocap.evaluation.jobs`). Partitioned sampling always runs
    serially. ``ray``: an address (``local``, ``auto``, ``HOST:PORT``, ``ray://HOST:PORT``):
    every run is a Ray task with ``ray_threads`` threads (``cluster.run_ray``; ``batched`` is
    then ignored).

    Returns:
        the results dict (as in results.json): ``config``, ``runs`` (one record per run, see
        ``measure_run``), ``aggregate`` (``aggregate``), ``wall_s`` and the settings.

    Raises:
        SequenceError: no sequence with ground truth (or a path that is no sequence or suite).
        OutputFolderError: an OUT that would mix or destroy data.
        EvaluationInterrupted: ``stop()`` turned true.
        ClusterError: ``ray`` given, and Ray is not installed or cannot be reached.
    """
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    if ray is not None:
        check_address(ray)
        require_ray()
        batched = False
    out = Path(out)
    seqs = expand_sequences(paths)
    jobs, skipped = make_jobs(seqs, runs, out)
    for s in skipped:
        log(f"skipping {s}: no truth/joints.csv")
    if not jobs:
        raise SequenceError("no sequence with ground truth (truth/joints.csv) to evaluate")
    if batched is None:  # the default: batched where it pays (see the module docstring)
        batched = resolve_device(cfg.compute.device).type == "cuda"
    if batched and cfg.tracker.partitioned:
        log("note: partitioned sampling is not batched; running serially")
        batched = False
    with ray_session(ray) if ray is not None else contextlib.nullcontext():  # Ray reached before OUT is touched
        prepare_output_folder(out, [*paths, *seqs], overwrite=overwrite, kind="evaluation", log=log)
        save_config(cfg, out / "config.yaml")
        t0 = time.perf_counter()
        if ray is not None:
            summaries = run_ray(jobs, cfg, max_frames, ray, ray_threads, quiet=quiet, log=log, stop=stop)
        elif batched:
            summaries = run_batched(jobs, cfg, max_frames, max_batch, quiet=quiet, log=log, stop=stop)
        else:
            summaries = run_serial(jobs, cfg, max_frames, quiet=quiet, log=log, stop=stop)
        wall = time.perf_counter() - t0
    records = [measure_run(job, summaries[job]) for job in jobs]
    results = {
        "config": config_to_dict(cfg), "mode": "ray" if ray is not None else "batched" if batched else "serial",
        "runs_per_sequence": runs, "max_frames": max_frames, "max_batch": max_batch if batched else 1,
        "device": str(resolve_device(cfg.compute.device)) if ray is None  # the tasks': the workers' devices
        else ", ".join(sorted({s["device"] for s in summaries.values()})),
        "threads": torch.get_num_threads() if ray is None else ray_threads, "wall_s": wall,
        "versions": software_versions(), **({"ray": ray} if ray is not None else {}),
        "skipped": [str(s) for s in skipped], "runs": records, "aggregate": aggregate(records),
    }
    write_results(results, out)
    if plots:
        results["plots"] = [str(p) for p in plot_results(results, out)]
    return results
