"""Export a finished run: BVH (joint angles on our skeleton), TRC (OpenSim markers), wide CSV,
JSON, and pictures.

    python -m torchmocap.export OUT --format bvh|trc|csv|json|plots [--output FILE] [--truth SEQ]

OUT is the tracker's output folder: ``poses.csv`` (frame,time_s,<dof names>,confidence,state),
``joints.csv`` (frame,joint,x_mm,y_mm,z_mm; left camera frame) and ``config.yaml`` (the body
model). The subject's measurements come from ``--subject``, else ``OUT/subject.yaml``, else the
``subject.yaml`` of the sequence named in ``OUT/summary.json``, else they are measured from
``joints.csv`` (bone lengths are constant in a run); every export checks that the model
reproduces ``joints.csv`` and warns when it does not.

Coordinate frames:

* BVH and TRC use a Y-up frame (what Blender's BVH importer and OpenSim expect): the left camera
  frame turned 180 degrees about its x axis, ``(x, y, z)_out = (x, -y, -z)_camera``: x to the
  camera's right, y up, z from the scene toward the camera. A person facing the camera faces +z.
* CSV and JSON keep the left camera frame of ``joints.csv`` (x right, y down, z forward).
* Units: mm everywhere (BVH: ``--units cm`` or ``m`` to scale; import a mm BVH into Blender
  with Scale 0.001 to get metres).

BVH skeleton: root ``pelvis`` (6 channels), one joint per body segment named after the key point
at its origin, End Sites at the head, hands (and ankles); each joint's Euler channel order is
its DOF chain, so the channel values are the DOF angles themselves (degrees). The rest pose is
the model's zero configuration: upright, arms hanging. Every file format: docs/formats.md §5.

The work is done by ``torchmocap.outputs`` (reader and formats) and ``torchmocap.viz.plots``;
this module parses the arguments and reports errors.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchmocap.cli_common import report_error
from torchmocap.outputs import UNIT_SCALE, ExportError, load_run, write_bvh, write_json, write_trc, write_wide_csv

__all__ = ["build_parser", "main", "DEFAULT_NAMES"]

DEFAULT_NAMES = {"bvh": "motion.bvh", "trc": "joints.trc", "csv": "joints_wide.csv", "json": "joints.json",
                 "plots": "plots"}
"""Each format's file (plots: folder) in OUT when ``--output`` is not given."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", metavar="OUT", help="a finished run folder (python -m torchmocap.track --out OUT)")
    ap.add_argument("--format", required=True, choices=tuple(DEFAULT_NAMES))
    ap.add_argument("--output", default=None,
                    help="output file (plots: a folder); default OUT/" + ", OUT/".join(DEFAULT_NAMES.values()))
    ap.add_argument("--subject", default=None, help="subject.yaml of the run (default: see above)")
    ap.add_argument("--units", default="mm", choices=tuple(UNIT_SCALE), help="BVH units (default mm)")
    ap.add_argument("--fps", type=float, default=None, help="frame rate (default: from poses.csv's time_s)")
    ap.add_argument("--truth", default=None, metavar="SEQ", help="plots: dashed truth from SEQ/truth/poses.csv")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        run = load_run(args.out, args.subject)
        target = Path(args.output) if args.output else Path(args.out) / DEFAULT_NAMES[args.format]
        if args.format == "bvh":
            write_bvh(run, target, args.units, args.fps)
            print(f"wrote {target}: {len(run.frames)} frames at {args.fps or run.fps:.3g} fps, units {args.units}, "
                  f"Y up (Blender: File > Import > Motion Capture (.bvh)"
                  + (", Scale 0.001 for metres)" if args.units == "mm" else ")"))
        elif args.format == "trc":
            write_trc(run, target, args.fps)
            print(f"wrote {target}: {len(run.joint_names)} markers x {len(run.frames)} frames, mm, Y up")
        elif args.format == "csv":
            write_wide_csv(run, target)
            print(f"wrote {target}: one row per frame, left camera frame, mm")
        elif args.format == "json":
            write_json(run, target)
            print(f"wrote {target}: left camera frame, mm")
        else:
            # matplotlib (through viz.plots) takes ~1 s to import: only for --format plots
            from torchmocap.viz.plots import write_plots

            for p in write_plots(run, target, truth_seq=args.truth, fps=args.fps):
                print(f"wrote {p}")
        print(f"subject: {run.subject_source}")
    except (ExportError, OSError) as exc:
        return report_error(exc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
