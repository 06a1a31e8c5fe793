"""Subject measurements (bone lengths and radii) from retargeted key points."""
from __future__ import annotations

import numpy as np

from torchmocap.body.subject import SubjectMeasurements
from torchmocap.synth.families import RetargetError
from torchmocap.synth.keypoints import ALL_KEYPOINTS, LEG_KEYPOINTS

__all__ = ["subject_from_keypoints"]


def subject_from_keypoints(kp_mm, names=None, stature_mm: float | None = None):
    """Subject measurements from key points ``[T, K, 3]`` (mm; any frame).

    Bone lengths are medians over frames (left and right averaged): shoulder_width,
    torso_length (pelvis to neck), neck_to_head, upper_arm_length, forearm_length, hand_length,
    and with leg key points hip_width, thigh_length, shin_length. Radii are the defaults scaled
    by body size: the torso's half width by shoulder_width / default, the rest by the ratio of
    torso_length + neck_to_head + upper arm + forearm to the defaults' (or by stature_mm / 1750
    when given).

    names: key point names of the K columns (default: the first K of ALL_KEYPOINTS).
    """
    kp = np.asarray(kp_mm.detach().cpu().numpy() if hasattr(kp_mm, "detach") else kp_mm, dtype=np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    names = tuple(names) if names is not None else ALL_KEYPOINTS[: kp.shape[1]]
    ix = {n: i for i, n in enumerate(names)}

    def L(a: str, b: str) -> float:
        return float(np.median(np.linalg.norm(kp[:, ix[a]] - kp[:, ix[b]], axis=-1)))

    def LR(a: str, b: str) -> float:
        return 0.5 * (L(f"left_{a}", f"left_{b}") + L(f"right_{a}", f"right_{b}"))

    d = SubjectMeasurements()
    m = dict(shoulder_width=L("left_shoulder", "right_shoulder"), torso_length=L("pelvis", "neck"),
             neck_to_head=L("neck", "head"), upper_arm_length=LR("shoulder", "elbow"),
             forearm_length=LR("elbow", "wrist"), hand_length=LR("wrist", "hand"))
    if all(n in ix for n in LEG_KEYPOINTS):
        m.update(hip_width=L("left_hip", "right_hip"), thigh_length=LR("hip", "knee"),
                 shin_length=LR("knee", "ankle"))
    if stature_mm is not None:
        s = stature_mm / 1750.0
    else:
        keys = ("torso_length", "neck_to_head", "upper_arm_length", "forearm_length")
        s = sum(m[k] for k in keys) / sum(getattr(d, k) for k in keys)
    sw = m["shoulder_width"] / d.shoulder_width
    m.update(head_radius=d.head_radius * s, torso_radius=d.torso_radius * sw,
             torso_depth_radius=d.torso_depth_radius * s, upper_arm_radius=d.upper_arm_radius * s,
             forearm_radius=d.forearm_radius * s, hand_radius=d.hand_radius * s,
             thigh_radius=d.thigh_radius * s, shin_radius=d.shin_radius * s)
    for k in ("hip_width", "thigh_length", "shin_length"):
        m.setdefault(k, getattr(d, k) * s)
    for k, v in m.items():
        if not (np.isfinite(v) and v > 0):
            raise RetargetError(f"subject_from_keypoints: measurement {k} = {v} (degenerate key points)")
    return SubjectMeasurements(**{k: float(v) for k, v in m.items()})
