"""The stick figure's bones: the one list of key point pairs that the pictures draw."""

from __future__ import annotations

__all__ = ["BONES", "UPPER_BODY_BONES", "bones_for"]

BONES = (("pelvis", "neck"), ("neck", "head"), ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"),
         ("left_elbow", "left_wrist"), ("left_wrist", "left_hand"), ("neck", "right_shoulder"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"), ("right_wrist", "right_hand"),
         ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
         ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"))
"""Key point name pairs (``torchmocap.body.JOINT_NAMES``): the upper body, then the legs."""

UPPER_BODY_BONES = BONES[:10]
"""The upper body's bones (what the image overlay draws)."""


def bones_for(joint_names, bones=BONES) -> list[tuple[int, int]]:
    """Index pairs into ``joint_names`` of the ``bones`` whose both ends are among them."""
    idx = {n: i for i, n in enumerate(joint_names)}
    return [(idx[a], idx[b]) for a, b in bones if a in idx and b in idx]
