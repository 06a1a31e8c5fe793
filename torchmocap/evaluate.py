"""``python -m torchmocap.evaluate SEQ_OR_SUITE... --out OUT``: accuracy and speed against ground truth.

Expands every suite folder (one with ``suite.yaml``, or with sequence subfolders) into its
sequences, tracks every sequence that has ``truth/joints.csv`` R times with seeds 0..R-1, and
writes to OUT:

```
OUT/results.json    configuration, one record per run (metrics, per-frame error), per sequence
                    and overall aggregates (mean and std over runs)
OUT/results.csv     one row per run
OUT/results.md      the tables: per sequence and overall, and the error per joint
OUT/error_over_time_<sequence>.png   frame error of every run, with the 80 / 150 mm lines
OUT/per_joint.png   mean error per joint (bars: all sequences; dots: each sequence)
OUT/runs/<sequence>/run<r>/   the tracker's outputs of each run (poses.csv, joints.csv,
                    summary.json, config.yaml; docs/formats.md §4)
```

``--ray [ADDRESS]`` runs every run (a sequence with one seed) as a Ray task, on this machine or a
cluster, with the results of ``--serial`` at the same ``--threads`` (torchmocap.evaluation.cluster).
``--batched`` runs several sequences and seeds as one batched particle filter (``BatchTracker``,
state ``[S, N, D]``), as many at a time as share subject, calibration and fps (at most
``--max-batch``); ``--serial`` runs them one by one through ``pipeline.track_sequence``. The
default is batched on CUDA and serial on the CPU: on the 2-core CPU machine batching measured
0.9-1.2x (the particle work grows with S x N and the per-sequence image line and blob search
cannot be shared), and a serial run's result depends only on its own seed, while a batched
run's particles also depend on which runs share its batch (one generator per batch).
Every number in the tables is computed from the written ``joints.csv`` / ``poses.csv`` by
``metrics.summarise``, so both modes are measured alike. fps is sequence frames per second of
wall time, end to end (reading images and writing outputs included); for a batch it is the
batch's throughput (all its frames over its wall time), so serial and batched compare directly.
Every file: docs/formats.md §6.
"""

from __future__ import annotations

import argparse
import sys

import torch

from torchmocap.cli_common import (USER_ERRORS, StopSignals, add_config_options, positive_int, resolve_config,
                                   run_command)
from torchmocap.evaluation.cluster import ClusterError
from torchmocap.evaluation.jobs import EvaluationInterrupted
from torchmocap.evaluation.report import format_tables
from torchmocap.evaluation.suite import evaluate
from torchmocap.outputs import ExportError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="+", metavar="SEQ_OR_SUITE", help="sequence folders and/or suite folders")
    ap.add_argument("--out", required=True, help="output folder (one that holds another evaluation is refused "
                    "unless --overwrite)")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the evaluation in OUT: its files (and only those) are removed first")
    add_config_options(ap, seed=False)
    ap.add_argument("--runs", type=positive_int, default=3, help="runs per sequence, seeds 0..R-1 (default 3)")
    ap.add_argument("--max-frames", type=positive_int, default=None,
                    help="track only the first K frames of each sequence")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--batched", dest="batched", action="store_true", default=None,
                      help="several sequences and seeds in one batched filter (default on CUDA)")
    mode.add_argument("--serial", dest="batched", action="store_false",
                      help="one run at a time with track_sequence (default on the CPU)")
    mode.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                      help="every run a Ray task (pip install -e \".[cluster]\"): no ADDRESS starts Ray on this "
                      "machine; auto, HOST:6379 or ray://HOST:10001 use a running cluster (docs/formats.md §6.4); "
                      "each task has --threads threads (default 1)")
    ap.add_argument("--max-batch", type=positive_int, default=8, help="most runs per batch (memory: S x N particles)")
    ap.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def main(argv=None) -> int:
    """The command; exit status 0 done, 2 a usage or input error, 130 / 143 stopped by Ctrl-C /
    SIGTERM (after the current frame of the current run), 1 a bug."""
    args = build_parser().parse_args(argv)
    # ExportError: a run folder that cannot be read back; ClusterError: no Ray, or no cluster
    return run_command(lambda: _run(args), user_errors=(*USER_ERRORS, ExportError, ClusterError))


def _run(args) -> int:
    if args.threads and args.ray is None:  # with --ray: each task's threads
        torch.set_num_threads(args.threads)
    cfg = resolve_config(args)
    with StopSignals() as stop:
        try:
            results = evaluate(args.inputs, args.out, cfg, args.runs, args.batched, args.max_frames, args.max_batch,
                               plots=not args.no_plots, quiet=args.quiet, overwrite=args.overwrite, stop=stop,
                               ray=args.ray, ray_threads=args.threads or 1)
        except EvaluationInterrupted as exc:
            print(f"{exc}; the runs' outputs in {args.out}/runs/ (no results)", file=sys.stderr)
            return stop.exit_code or 130
    print(format_tables(results))
    print(f"{len(results['runs'])} runs in {results['wall_s']:.1f} s ({results['mode']}); "
          f"results in {args.out}/ (results.md, results.json, results.csv, *.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
