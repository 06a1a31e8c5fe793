"""Key point names of the synthetic scenes: the tracker's 11 joints plus six leg points.

The first 11 are :data:`torchmocap.body.JOINT_NAMES` (the key points of every output and of the
ground truth, ``docs/conventions.md`` section 6); retargeted BVH clips and the renderer's legs
add the hips, knees and ankles.
"""
from __future__ import annotations

from torchmocap.body import JOINT_NAMES

__all__ = ["JOINT_NAMES", "LEG_KEYPOINTS", "ALL_KEYPOINTS"]

LEG_KEYPOINTS = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
"""The leg key points, after the 11 joints in :data:`ALL_KEYPOINTS`."""
ALL_KEYPOINTS = tuple(JOINT_NAMES) + LEG_KEYPOINTS
"""All 17 key points: the 11 of :data:`JOINT_NAMES`, then :data:`LEG_KEYPOINTS`."""
