"""The runs of an evaluation as Ray tasks (``python -m torchmocap.evaluate SUITE --ray [ADDRESS]``).

Ray is an optional extra (``pip install -e ".[cluster]"``); nothing here imports it until
:func:`run_ray` is called. Each job (one sequence with one seed) is one task that runs
:func:`torchmocap.pipeline.track_sequence` exactly as :func:`~torchmocap.evaluation.jobs.run_serial`
does (the same configuration, seed, ``max_frames``), with ``threads`` torch threads on
``threads`` reserved CPUs, so a run's outputs equal the local serial run's with the same
``--threads``. ``compute.device: cuda`` reserves one GPU per task; ``auto`` runs on the CPU
(the task sees no GPU: one it has not reserved could be another task's).

Where the files are: the driver (the machine that runs the command) reads the suite (sequence
list and ground truth) and writes OUT; every worker reads the sequence frames at the driver's
path (a shared file system, or the same copy at the same path on every node). A task tracks into
a temporary folder on its worker and returns that run folder's files (a few hundred KB), which
the driver writes to ``OUT/runs/<sequence>/run<r>/`` as each task completes; so OUT need not be
reachable from the workers. Ctrl-C / SIGTERM (``stop()``) cancels the outstanding tasks: the
completed runs stay written, the cancelled ones leave nothing.
"""

from __future__ import annotations

import contextlib
import re
import signal
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

from tqdm import tqdm

from torchmocap.evaluation.jobs import RUN_FAILURES, EvaluationInterrupted, RunJob, _job_config, failed_summary
from torchmocap.outputs.run_folder import prepare_output_folder
from torchmocap.pipeline import track_sequence
from torchmocap.sources import SequenceError

__all__ = ["ClusterError", "INSTALL_HINT", "check_address", "ray_session", "require_ray", "run_ray"]

INSTALL_HINT = 'pip install -e ".[cluster]" (or: pip install "ray>=2.10")'
"""The command that installs the optional Ray dependency."""

_ADDRESS = re.compile(r"^(local|auto|ray://[^\s/:]+(:\d+)?|[^\s/:]+:\d+)$")


class ClusterError(RuntimeError):
    """Ray is not installed, the cluster cannot be reached, or a task died (a user's setup
    problem: one ``error:`` line, exit status 2)."""


def check_address(address: str) -> str:
    """``address`` if it is ``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST[:PORT]``.

    Raises:
        ClusterError: anything else (e.g. a sequence folder taken for the address).
    """
    if not _ADDRESS.match(address):
        raise ClusterError(f"--ray: expected local, auto, HOST:PORT or ray://HOST:PORT, got {address!r} "
                           "(give the sequence folders before --ray)")
    return address


def require_ray():
    """The ``ray`` module.

    Raises:
        ClusterError: Ray is not installed (the message says which pip command installs it).
    """
    try:
        import ray
    except ImportError:
        raise ClusterError(f"--ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A TCP connection to a ``HOST:PORT`` / ``ray://HOST:PORT`` address (``ray.init`` itself
    retries an unreachable head for minutes)."""
    if address in ("local", "auto"):
        return
    host, _, port = address.removeprefix("ray://").partition(":")
    try:
        socket.create_connection((host, int(port or 10001)), timeout=timeout_s).close()
    except OSError as exc:
        raise ClusterError(f"--ray {address}: cannot reach {host}:{port or 10001} ({exc}); is a Ray head running "
                           "there (`ray start --head`)?") from None


@contextlib.contextmanager
def ray_session(address: str):
    """Ray connected for the ``with`` block: ``ray.init`` of ``address`` (``local``: a new Ray
    on this machine, all its CPUs), shut down at the end; a Ray already initialised in this
    process is used as it is and left running. The caller's SIGTERM handler is kept
    (``ray.init`` replaces it with one that exits).

    Raises:
        ClusterError: no Ray installed, a bad address, or a cluster that cannot be reached.
    """
    ray = require_ray()
    check_address(address)
    if ray.is_initialized():
        yield ray
        return
    _check_reachable(address)
    old = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    try:
        ray.init(address=address, include_dashboard=False, logging_level="WARNING")
    except Exception as exc:  # ConnectionError, a missing ray[client], a version mismatch, ...
        hint = ("; `ray start --head` starts one here" if address == "auto"
                else ' (ray:// needs pip install "ray[client]")' if address.startswith("ray://")
                and "ray[client]" not in str(exc) else "")
        raise ClusterError(f"--ray {address}: could not start or reach Ray: {type(exc).__name__}: "
                           f"{str(exc).strip().splitlines()[0].rstrip('.') if str(exc).strip() else ''}{hint}") from None
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    try:
        yield ray
    finally:
        ray.shutdown()


def _track_job(job: RunJob, cfg, max_frames: int | None, threads: int) -> dict:
    """The task: ``job`` tracked into a temporary folder on this worker.

    Returns:
        ``summary`` (track_sequence's, plus ``wall_s``; None when it raised), ``files``
        (``{relative path: bytes}`` of the run folder), ``log`` (the lines track_sequence
        logged), ``error`` (the exception it raised, or None) and ``node`` (the host name).
    """
    import torch

    torch.set_num_threads(threads)
    node, lines, summary, error = socket.gethostname(), [], None, None
    with tempfile.TemporaryDirectory(prefix="torchmocap_ray_") as tmp:
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        try:
            if not (job.sequence / "calib.yaml").is_file():
                raise SequenceError(f"{job.sequence}: no sequence there on the Ray worker {node} (the workers read "
                                    "the sequences at the driver's paths: a shared file system or the same copy)")
            summary = track_sequence(job.sequence, run_dir, _job_config(cfg, job), max_frames=max_frames, quiet=True,
                                     log=lines.append)
            summary["wall_s"] = time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 -- sent back with the files done so far, raised by the driver
            error = exc
        files = {p.relative_to(run_dir).as_posix(): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}
    return {"summary": summary, "files": files, "log": lines, "error": error, "node": node}


def _write_run(job: RunJob, files: dict[str, bytes]) -> None:
    """A task's run folder written to ``job.out_dir`` (refused as track_sequence refuses one);
    nothing when the task wrote nothing."""
    if not files:
        return
    prepare_output_folder(job.out_dir, [job.sequence])
    for name, data in files.items():
        path = job.out_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def run_ray(jobs: Sequence[RunJob], cfg, max_frames: int | None = None, address: str = "local", threads: int = 1,
            quiet: bool = True, log: Callable = print,
            stop: Callable[[], bool] | None = None) -> dict[RunJob, dict]:
    """Track every job as a Ray task (module docstring); ``{job: summary}`` in ``jobs`` order,
    each summary as :func:`~torchmocap.evaluation.jobs.run_serial` returns it (``wall_s``,
    ``batch_size`` 1), each run folder written as its task completes.

    Args:
        address: ``local`` (a new Ray on this machine), ``auto`` (the cluster ``ray start``
            made here, or ``RAY_ADDRESS``), ``HOST:PORT`` (a head's GCS) or ``ray://HOST:PORT``
            (Ray Client); see :func:`ray_session` (a Ray already initialised is used).
        threads: torch threads of each task, and the CPUs it reserves.
        quiet: no progress bar (on stderr).
        stop: polled every 0.2 s; True cancels the outstanding tasks.

    Raises:
        ClusterError: no Ray, no cluster, or a task lost (its worker died).
        EvaluationInterrupted: ``stop()`` turned true (the completed runs are written).
        SequenceError (and the other errors of ``track_sequence``): raised by a task, after its
            run folder (the frames done, ``error`` in its summary) was written.
    """
    with ray_session(address) as ray:
        options = {"num_cpus": threads, "num_gpus": int(cfg.compute.device == "cuda")}
        if cfg.compute.device == "auto":  # Ray shows a task without a GPU every GPU: hidden, auto is the CPU
            options["runtime_env"] = {"env_vars": {"CUDA_VISIBLE_DEVICES": ""}}
        task = ray.remote(_track_job).options(**options)
        pending = {task.remote(job, cfg, max_frames, threads): job for job in jobs}
        out: dict[RunJob, dict] = {}
        bar = tqdm(total=len(jobs), unit="run", desc="ray", file=sys.stderr, disable=quiet, smoothing=0)
        try:
            while pending:
                if stop is not None and stop():
                    raise EvaluationInterrupted(len(out), len(jobs))
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
                bar.update(0)  # the elapsed time shown moves on
                for ref in ready:
                    job = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        if stop is not None and stop():  # a worker that got the Ctrl-C too
                            raise EvaluationInterrupted(len(out), len(jobs)) from None
                        raise ClusterError(f"{job.name} run {job.run}: the Ray task failed: {type(exc).__name__}: "
                                           f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}") from None
                    _write_run(job, result["files"])
                    with tqdm.external_write_mode(file=sys.stderr):  # the bar cleared, then redrawn
                        for line in result["log"]:
                            log(line)
                    if isinstance(result["error"], RUN_FAILURES):  # recorded, as the serial run does
                        summary = failed_summary(job, result["error"], max_frames, log)
                    elif result["error"] is not None:
                        raise result["error"]
                    else:
                        summary = result["summary"]
                    summary["batch_size"] = 1
                    out[job] = summary
                    bar.set_postfix_str(f"{job.name} run {job.run}: {summary['fps']:.1f} fps", refresh=False)
                    bar.update(1)
        finally:
            for ref in pending:
                ray.cancel(ref)
            bar.close()
        return {job: out[job] for job in jobs}
