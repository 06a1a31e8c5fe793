"""Accuracy measures of a tracked sequence against ground truth (definitions: docs/formats.md §4.3).

All functions take numpy arrays: estimates and truth key points ``[T, K, 3]`` in mm (left
camera frame), NaN rows for frames without an estimate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["per_frame_error_mm", "mpjpe_mm", "per_joint_error_mm", "pck", "jitter_mm", "frames_to_initialise",
           "lost_frames", "angle_error_deg", "summarise"]


def per_frame_error_mm(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``[T]`` mean Euclidean joint error of each frame (MPJPE per frame)."""
    return np.linalg.norm(est - truth, axis=-1).mean(-1)


def _mean_over_frames(values: np.ndarray) -> np.ndarray:
    """Mean over the leading (frame) axis of the finite entries; NaN, without a warning, where
    no frame has one (a run without any estimate)."""
    finite = np.isfinite(values)
    count = finite.sum(axis=0)
    total = np.where(finite, values, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def mpjpe_mm(est: np.ndarray, truth: np.ndarray, start: int = 0) -> float:
    """Mean per-joint position error over frames ``start:`` (mm)."""
    return float(_mean_over_frames(per_frame_error_mm(est[start:], truth[start:])))


def per_joint_error_mm(est: np.ndarray, truth: np.ndarray, start: int = 0) -> np.ndarray:
    """``[K]`` mean error of each joint over frames ``start:``."""
    return _mean_over_frames(np.linalg.norm(est[start:] - truth[start:], axis=-1))


def pck(est: np.ndarray, truth: np.ndarray, threshold_mm: float = 100.0, start: int = 0) -> float:
    """Fraction of joints (over all frames ``start:``) within ``threshold_mm`` of the truth."""
    d = np.linalg.norm(est[start:] - truth[start:], axis=-1)
    d = d[np.isfinite(d)]
    return float((d < threshold_mm).mean()) if d.size else float("nan")


def jitter_mm(est: np.ndarray, truth: np.ndarray, start: int = 0) -> float:
    """Mean norm of the second difference of joint positions, minus the truth's (mm/frame^2)."""
    def acc(x):
        x = x[start:]
        return float(_mean_over_frames(np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).ravel())) \
            if len(x) > 2 else float("nan")
    return float(acc(est) - acc(truth))


def frames_to_initialise(frame_error_mm: np.ndarray, threshold_mm: float = 80.0, run: int = 10) -> int:
    """First frame of the first run of ``run`` frames in a row under ``threshold_mm``; T if never."""
    ok = np.asarray(frame_error_mm) < threshold_mm
    count = 0
    for t, good in enumerate(ok):  # a loop over frames
        count = count + 1 if good else 0
        if count == run:
            return t - run + 1
    return len(ok)


def lost_frames(frame_error_mm: np.ndarray, threshold_mm: float = 150.0, start: int = 0) -> int:
    """Frames from ``start`` on whose MPJPE exceeds ``threshold_mm`` (or that have no estimate)."""
    e = np.asarray(frame_error_mm)[start:]
    return int((~(e <= threshold_mm)).sum())


def angle_error_deg(est_q: np.ndarray, truth_q: np.ndarray, columns: list[int]) -> float:
    """Mean absolute error (deg) of the DOF ``columns`` of ``[T, D]`` configurations."""
    if not columns or len(est_q) == 0:
        return float("nan")
    d = est_q[:, columns] - truth_q[:, columns]
    d = (d + np.pi) % (2 * np.pi) - np.pi
    return float(np.degrees(np.nanmean(np.abs(d))))


def summarise(est: np.ndarray, truth: np.ndarray, joint_names, est_q: np.ndarray | None = None,
              truth_q: np.ndarray | None = None, dof_names=None) -> dict:
    """All measures of one run; errors after initialisation are reported beside the totals."""
    frame_err = per_frame_error_mm(est, truth)
    t0 = frames_to_initialise(frame_err)
    start = min(t0, len(frame_err))
    out = {
        "frames": int(len(frame_err)),
        # MPJPE, per joint and PCK are over the frames with an estimate; this says how many
        # had one (searching and missing frames have none)
        "frames_with_estimate": int(np.isfinite(np.asarray(est, dtype=float)).all(axis=(-2, -1)).sum()),
        "mpjpe_mm": mpjpe_mm(est, truth),
        "mpjpe_after_init_mm": mpjpe_mm(est, truth, start) if start < len(frame_err) else float("nan"),
        "per_joint_mm": dict(zip(joint_names, map(float, per_joint_error_mm(est, truth)))),
        "pck100": pck(est, truth),
        "jitter_mm": jitter_mm(est, truth, start),
        "frames_to_init": int(t0),
        "lost_frames_after_init": lost_frames(frame_err, 150.0, start),
        "max_error_after_init_mm": float(np.nanmax(frame_err[start:])) if start < len(frame_err) else float("nan"),
    }
    if est_q is not None and truth_q is not None and dof_names is not None:
        elbows = [i for i, n in enumerate(dof_names) if n.endswith("_elbow")]
        shoulders = [i for i, n in enumerate(dof_names) if "_shoulder_" in n]
        out["elbow_angle_error_deg"] = angle_error_deg(est_q[start:], truth_q[start:], elbows)
        out["shoulder_angle_error_deg"] = angle_error_deg(est_q[start:], truth_q[start:], shoulders)
    return out
