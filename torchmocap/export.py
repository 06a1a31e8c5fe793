"""Export a finished run: BVH (joint angles on our skeleton), TRC (OpenSim / Pose2Sim markers),
C3D (biomechanics tools), wide CSV, JSON, and pictures; optionally smoothed first.

    python -m torchmocap.export OUT --format bvh|trc|c3d|csv|json|plots [--output FILE]
        [--units mm|cm|m] [--smooth butterworth --cutoff HZ [--order 4]] [--truth SEQ]

OUT is the tracker's output folder: ``poses.csv`` (frame,time_s,<dof names>,confidence,state),
``joints.csv`` (frame,joint,x_mm,y_mm,z_mm,state; left camera frame) and ``config.yaml`` (the body
model). The subject's measurements come from ``--subject``, else ``OUT/subject.yaml``, else the
``subject.yaml`` of the sequence named in ``OUT/summary.json``, else the bone lengths are
measured from ``joints.csv`` (constant in a run); the command prints which one it used. The BVH
export checks that the model reproduces ``joints.csv`` and warns when it does not.

Coordinate frames and units:

* BVH, TRC and C3D use a Y-up frame (what Blender's BVH importer and OpenSim expect): the left
  camera frame turned 180 degrees about its x axis, ``(x, y, z)_out = (x, -y, -z)_camera``: x
  to the camera's right, y up, z from the scene toward the camera. A person facing the camera
  faces +z.
* CSV and JSON keep the left camera frame of ``joints.csv`` (x right, y down, z forward), mm.
* ``--units``: BVH mm (import into Blender with Scale 0.001 for metres), TRC m (what OpenSim
  and Pose2Sim expect), C3D mm, unless given.

Smoothing (``--smooth butterworth --cutoff HZ``): a zero-phase low-pass Butterworth (half the
order forward, then backward, as Pose2Sim's filter) of the key points, and for BVH and the DOF
plot of the joint angles (unwrapped) and root translation, each run of frames with an estimate
on its own (frames in state ``missing`` / ``searching`` or without values are left as they
are). A cutoff of 6-10 Hz is usual for human movement at 25-60 fps.

BVH skeleton: root ``pelvis`` (6 channels), one joint per body segment named after the key point
at its origin, End Sites at the head, hands (and ankles); each joint's Euler channel order is
its DOF chain, so the channel values are the DOF angles themselves (degrees). The rest pose is
the model's zero configuration: upright, arms hanging. Every file format: docs/formats.md §5.

The work is done by ``torchmocap.outputs`` (reader, formats, smoothing) and
``torchmocap.viz.plots``; this module parses the arguments and reports errors.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchmocap.cli_common import USER_ERRORS, positive_float, positive_int, run_command
from torchmocap.outputs import (UNIT_SCALE, ExportError, check_model, filled_dofs, load_run, read_truth_poses,
                                write_bvh, write_c3d, write_json, write_trc, write_wide_csv)
from torchmocap.outputs.reader import run_sequence
from torchmocap.outputs.run_folder import guard_export_target

__all__ = ["build_parser", "main", "DEFAULT_NAMES", "DEFAULT_UNITS"]

DEFAULT_NAMES = {"bvh": "motion.bvh", "trc": "joints.trc", "c3d": "joints.c3d", "csv": "joints_wide.csv",
                 "json": "joints.json", "plots": "plots"}
"""Each format's file (plots: folder) in OUT when ``--output`` is not given."""

DEFAULT_UNITS = {"bvh": "mm", "trc": "m", "c3d": "mm"}
"""The formats that take ``--units``, and their default."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m torchmocap.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", metavar="OUT", help="a finished run folder (python -m torchmocap.track --out OUT)")
    ap.add_argument("--format", required=True, choices=tuple(DEFAULT_NAMES))
    ap.add_argument("--output", default=None,
                    help="output file (plots: a folder); default OUT/" + ", OUT/".join(DEFAULT_NAMES.values()))
    ap.add_argument("--subject", default=None, help="subject.yaml of the run (default: see above)")
    ap.add_argument("--units", default=None, choices=tuple(UNIT_SCALE),
                    help="length units of bvh (default mm), trc (default m) and c3d (default mm)")
    ap.add_argument("--fps", type=positive_float, default=None,
                    help="frame rate (default: from poses.csv's time_s)")
    ap.add_argument("--smooth", default="none", choices=("none", "butterworth"),
                    help="smooth before export: zero-phase Butterworth low-pass (needs --cutoff)")
    ap.add_argument("--cutoff", type=positive_float, default=None, metavar="HZ",
                    help="cutoff frequency of --smooth butterworth (below half the frame rate)")
    ap.add_argument("--order", type=positive_int, default=4,
                    help="order of the zero-phase filter, even (default 4: a 2nd-order Butterworth run "
                         "forward and backward, as Pose2Sim)")
    ap.add_argument("--truth", default=None, metavar="SEQ", help="plots: dashed truth from SEQ/truth/poses.csv")
    ap.add_argument("--quiet", action="store_true", help="plots: no progress bar")
    return ap


def _check_options(args) -> None:
    """Raises ExportError for options that do not go together."""
    if args.units is not None and args.format not in DEFAULT_UNITS:
        raise ExportError(f"--units applies to {', '.join(DEFAULT_UNITS)}; {args.format} is always mm")
    if args.smooth == "butterworth" and args.cutoff is None:
        raise ExportError("--smooth butterworth needs --cutoff HZ (e.g. --cutoff 6)")
    if args.smooth == "none" and args.cutoff is not None:
        raise ExportError("--cutoff needs --smooth butterworth")
    if args.truth is not None and args.format != "plots":
        raise ExportError("--truth applies to --format plots only")


def _export(args) -> int:
    _check_options(args)
    if args.truth is not None:
        read_truth_poses(args.truth)  # a clear error before any work
    raw = load_run(args.out, args.subject)
    run = raw
    if args.smooth == "butterworth":
        from torchmocap.outputs.smoothing import smooth_run  # scipy.signal: only when smoothing

        run, report = smooth_run(raw, args.cutoff, args.order, args.fps)
        print(report.describe())
    target = Path(args.output) if args.output else Path(args.out) / DEFAULT_NAMES[args.format]
    guard_export_target(target, args.out, [args.truth, run_sequence(args.out)])
    units = args.units or DEFAULT_UNITS.get(args.format, "mm")
    rate = args.fps or run.fps
    if args.format == "bvh":
        if run is not raw:
            check_model(raw)  # the subject check on what the tracker wrote
        write_bvh(run, target, units, args.fps, check=run is raw)
        blender = "Blender: File > Import > Motion Capture (.bvh)"
        blender += ", Scale 0.001 for metres" if units == "mm" else ""
        print(f"wrote {target}: {len(run.frames)} frames at {rate:.6g} fps, units {units}, Y up ({blender})")
        if filled := filled_dofs(run.q)[1]:
            print(f"{filled} frames without an estimate (searching, missing) take the poses interpolated between "
                  f"their neighbours (held at the ends): BVH has no missing frames")
    elif args.format == "trc":
        write_trc(run, target, args.fps, units)
        print(f"wrote {target}: {len(run.joint_names)} markers x {len(run.frames)} frames at {rate:.6g} fps, "
              f"{units}, Y up")
    elif args.format == "c3d":
        write_c3d(run, target, units, args.fps)
        print(f"wrote {target}: {len(run.joint_names)} points x {int(run.frames[-1] - run.frames[0] + 1)} frames "
              f"at {rate:.6g} fps, {units}, Y up, float32")
    elif args.format == "csv":
        write_wide_csv(run, target)
        print(f"wrote {target}: one row per frame, left camera frame, mm")
    elif args.format == "json":
        write_json(run, target)
        print(f"wrote {target}: left camera frame, mm")
    else:
        # matplotlib (through viz.plots) takes ~1 s to import: only for --format plots
        from torchmocap.viz.plots import write_plots

        for p in write_plots(run, target, truth_seq=args.truth, fps=args.fps, progress=not args.quiet):
            print(f"wrote {p}")
    print(f"subject: {raw.subject_source}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(lambda: _export(args), USER_ERRORS + (ExportError,))


if __name__ == "__main__":
    sys.exit(main())
