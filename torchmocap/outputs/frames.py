"""Coordinate frames and units of the exported files (docs/conventions.md §1-2, docs/formats.md §5).

* BVH and TRC use a Y-up frame (what Blender's BVH importer and OpenSim expect): the left camera
  frame turned 180 degrees about its x axis, ``(x, y, z)_out = (x, -y, -z)_camera``: x to the
  camera's right, y up, z from the scene toward the camera. A person facing the camera faces +z.
* CSV and JSON keep the left camera frame of ``joints.csv`` (x right, y down, z forward).
* Units: mm everywhere (BVH: ``--units cm`` or ``m`` to scale; import a mm BVH into Blender
  with Scale 0.001 to get metres).
"""

from __future__ import annotations

import numpy as np

__all__ = ["W_OUT_CAMERA", "UNIT_SCALE"]

W_OUT_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Rotation from the left camera frame (y down, z forward) to the Y-up export frame of BVH/TRC."""

UNIT_SCALE = {"mm": 1.0, "cm": 0.1, "m": 0.001}
"""BVH length units: the factor from mm."""
