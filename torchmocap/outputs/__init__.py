"""Run outputs: the run writer, the one run reader, and the export formats (BVH, TRC, C3D, wide
CSV, JSON). The ``plots`` export is :func:`torchmocap.viz.plots.write_plots` (pictures live in
``viz``, above this package). Smoothing before export is :mod:`torchmocap.outputs.smoothing`
(not imported here: it loads scipy.signal, a few seconds on a cold start)."""

from torchmocap.outputs.bvh import bvh_joint_map, check_model, filled_dofs, write_bvh
from torchmocap.outputs.c3d import write_c3d
from torchmocap.outputs.errors import ExportError
from torchmocap.outputs.frames import UNIT_SCALE, W_OUT_CAMERA
from torchmocap.outputs.reader import (Poses, Run, load_run, measured_subject, read_joints, read_poses,
                                       read_truth_poses, subject_candidates)
from torchmocap.outputs.tables import json_safe, write_json, write_wide_csv
from torchmocap.outputs.trc import read_trc, write_trc
from torchmocap.outputs.writer import RunWriter

__all__ = ["ExportError", "Poses", "Run", "RunWriter", "UNIT_SCALE", "W_OUT_CAMERA", "bvh_joint_map", "check_model",
           "filled_dofs",
           "json_safe", "load_run", "measured_subject", "read_joints", "read_poses", "read_trc", "read_truth_poses",
           "subject_candidates", "write_bvh", "write_c3d", "write_json", "write_trc", "write_wide_csv"]
