"""``python -m torchmocap.refine RUN --seq SEQ --out OUT [--mode frame|trajectory|smooth]``:
refine a run's estimates on its sequence into a new run folder (docs/refinement.md).

The new run has the files ``track`` writes (poses.csv, joints.csv with the run's states,
summary.json, config.yaml, subject.yaml), so ``export``, ``evaluate`` and the plots work on it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from torchmocap.cli_common import USER_ERRORS, positive_float, positive_int, run_command
from torchmocap.outputs import ExportError
from torchmocap.refine.offline import MODES, refine_run

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.refine", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="the run folder to refine (what `python -m torchmocap.track --out` wrote)")
    ap.add_argument("--seq", required=True, help="the run's sequence folder (docs/formats.md §1)")
    ap.add_argument("--out", required=True, help="the new run folder; one that holds another run is refused "
                    "unless --overwrite")
    ap.add_argument("--mode", choices=MODES, default="trajectory",
                    help="frame: each frame alone; trajectory (default): all frames jointly with a smoothness "
                    "term; smooth: the smoother alone, no images")
    ap.add_argument("--steps", type=positive_int, default=None,
                    help="optimiser steps (default: 6 for frame, 150 for trajectory)")
    ap.add_argument("--accel-sigma-rad", type=positive_float, default=None,
                    help="smoothness: sigma of an angle's second difference per frame at 30 fps (default 0.02)")
    ap.add_argument("--accel-sigma-mm", type=positive_float, default=None,
                    help="smoothness: sigma of the root translation's second difference (default 6 mm)")
    ap.add_argument("--overwrite", action="store_true", help="replace the run in OUT (its files only)")
    ap.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: all cores)")
    return ap


def _settings(args) -> dict:
    """The command line's changes to the run's ``refine`` settings (field -> value)."""
    changes = {}
    if args.steps is not None:
        changes["trajectory_steps" if args.mode == "trajectory" else "steps"] = args.steps
    if args.accel_sigma_rad is not None:
        changes["accel_sigma_rad"] = args.accel_sigma_rad
    if args.accel_sigma_mm is not None:
        changes["accel_sigma_mm"] = args.accel_sigma_mm
    return changes


def main(argv=None) -> int:
    """The command; exit status 0 done, 2 a usage or input error (one ``error:`` line), 1 a bug."""
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    args = build_parser().parse_args(argv)
    return run_command(lambda: _run(args, argv), USER_ERRORS + (ExportError,))


def _run(args, argv) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    summary = refine_run(args.run, args.seq, out, args.mode, overrides=_settings(args), overwrite=args.overwrite,
                         command=["python", "-m", "torchmocap.refine", *argv])
    r = summary["refine"]
    print(f"refined {summary['frames']} frames ({args.mode}): {r['ms_per_frame']:.1f} ms a frame "
          f"(+ {r['evidence_ms_per_frame']:.1f} ms a frame for the image evidence)")
    m = summary.get("metrics")
    if m:
        print(f"MPJPE {m['mpjpe_mm']:.1f} mm, PCK@100 {100 * m['pck100']:.1f}%, jitter {m['jitter_mm']:.1f} mm")
    print(f"outputs in {out}/ (poses.csv, joints.csv, summary.json, config.yaml, subject.yaml)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
