"""What makes a sequence hard, measured from its ground truth, and the tables per failure mode.

:func:`sequence_tags` reads a synthetic sequence's truth (``truth/joints.csv``), calibration
and ``meta.yaml`` and measures what the tracker has to cope with, independently of the body
model: how far the pelvis travels, how the shoulders turn (front, side and back views), how
often key points leave the image, the level and the shirt. :func:`failure_modes` turns those
into the named families of the development suite's report: ``walking``, ``turning/back``,
``out of frame``, ``dense clutter``, ``dark shirt``.

:func:`mode_tables` groups an evaluation's per-sequence results (``results.json``) by level and
by failure mode: median and worst MPJPE, frames to initialise, lost frames, the fraction of
frames with an estimate.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from torchmocap.sources import open_sequence

__all__ = ["MODES", "WALKING_TRAVEL_MM", "BACK_YAW_DEG", "SIDE_YAW_DEG", "sequence_tags", "failure_modes",
           "shoulder_yaw_deg", "mode_tables", "format_mode_tables"]

MODES = ("walking", "turning/back", "out of frame", "dense clutter", "dark shirt")
WALKING_TRAVEL_MM = 600.0
"""A sequence is ``walking`` when its pelvis gets this far (mm, 3D) from where it started."""
SIDE_YAW_DEG = 60.0
BACK_YAW_DEG = 120.0
"""Shoulder yaw (0: facing the cameras) beyond which a frame is a side / a back view."""
TURNING_FRACTION = 0.25
"""A sequence is ``turning/back`` when over this fraction of its frames are side or back views."""
OUT_OF_FRAME_FRACTION = 0.1
"""A sequence is ``out of frame`` when over this fraction of its frames have a key point
outside the left image."""
_DARK_VALUE = 0.35
"""A shirt whose brightest sRGB channel is below this (0..1), or of the ``navy`` family, counts
as a ``dark shirt``."""


def shoulder_yaw_deg(left_shoulder_mm: np.ndarray, right_shoulder_mm: np.ndarray) -> np.ndarray:
    """``[F]`` body yaw about the camera's vertical from the shoulder line (degrees, -180..180;
    0 faces the cameras: the subject's left shoulder at larger camera x, both at one depth;
    +-180 the back to the cameras). Inputs ``[F, 3]`` in a camera frame (x right, z forward)."""
    d = np.asarray(left_shoulder_mm, float) - np.asarray(right_shoulder_mm, float)
    return np.degrees(np.arctan2(d[:, 2], d[:, 0]))


def sequence_tags(folder) -> dict:
    """Measures of one synthetic sequence folder (with ``truth/joints.csv``).

    Returns a dict: ``level``, ``shirt_rgb`` and ``shirt_family`` (the drawn shirt of a randomised
    person, else the scene's; family "" when not drawn), ``travel_mm`` (the pelvis' largest 3D distance from
    its first position), ``depth_range_mm`` (pelvis depth, max - min), ``side_fraction`` and
    ``back_fraction`` (frames whose shoulder yaw exceeds SIDE_YAW_DEG / BACK_YAW_DEG), ``turn_deg``
    (range of the unwrapped yaw), ``out_of_frame_fraction`` and ``modes`` (:func:`failure_modes`).
    """
    with open_sequence(folder) as seq:
        truth = seq.truth_joints_mm
        names = list(seq.truth_joint_names or [])
        if truth is None:
            raise ValueError(f"{folder}: no truth/joints.csv (only synthetic sequences are tagged)")
        rig, meta = seq.rig, dict(seq.meta)
        width, height = rig.width, rig.height
    idx = {n: i for i, n in enumerate(names)}
    pelvis = truth[:, idx["pelvis"]]
    travel = float(np.nanmax(np.linalg.norm(pelvis - pelvis[:1], axis=-1)))
    yaw = shoulder_yaw_deg(truth[:, idx["left_shoulder"]], truth[:, idx["right_shoulder"]])
    ok = np.isfinite(yaw)
    unwrapped = np.degrees(np.unwrap(np.radians(yaw[ok]))) if ok.any() else np.zeros(1)
    key = [i for n, i in idx.items() if n in ("head", "neck", "pelvis") or n.split("_", 1)[-1]
           in ("shoulder", "elbow", "wrist", "hand")]
    uv, z = rig.left.project_with_depth(torch.as_tensor(truth[:, key], dtype=torch.float64))
    uv, z = uv.numpy(), z.numpy()
    inside = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= width - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= height - 1)
    scene = meta.get("scene", {}) or {}
    body = meta.get("body", {}) or {}  # a randomised person (SceneConfig.randomise_body): the drawn shirt
    tags = {
        "level": str(meta.get("level", scene.get("level", "?"))),
        "shirt_rgb": [int(c) for c in body.get("shirt_rgb", scene.get("shirt_rgb", (30, 70, 200)))],
        "shirt_family": str(body.get("shirt_family", "")),
        "travel_mm": round(travel, 1),
        "depth_range_mm": round(float(np.nanmax(pelvis[:, 2]) - np.nanmin(pelvis[:, 2])), 1),
        "side_fraction": round(float(np.mean((np.abs(yaw[ok]) > SIDE_YAW_DEG) & (np.abs(yaw[ok]) <= BACK_YAW_DEG))), 3),
        "back_fraction": round(float(np.mean(np.abs(yaw[ok]) > BACK_YAW_DEG)), 3),
        "turn_deg": round(float(np.ptp(unwrapped)), 1),
        "out_of_frame_fraction": round(float(np.mean(~inside.all(axis=-1))), 3),
    }
    tags["modes"] = failure_modes(tags)
    return tags


def failure_modes(tags: dict) -> list[str]:
    """The :data:`MODES` a sequence's :func:`sequence_tags` put it in (possibly none)."""
    out = []
    if tags["travel_mm"] > WALKING_TRAVEL_MM:
        out.append("walking")
    if tags["side_fraction"] + tags["back_fraction"] > TURNING_FRACTION:
        out.append("turning/back")
    if tags["out_of_frame_fraction"] > OUT_OF_FRAME_FRACTION:
        out.append("out of frame")
    if tags["level"] == "dense":
        out.append("dense clutter")
    if tags.get("shirt_family") == "navy" or max(tags["shirt_rgb"]) / 255.0 < _DARK_VALUE:
        out.append("dark shirt")
    return out


def _row(label: str, entries: list[dict]) -> dict:
    mp = np.array([e["mpjpe_mm"] for e in entries], float)
    fin = mp[np.isfinite(mp)]
    init = np.array([e["frames_to_init"] for e in entries], float)
    frames = np.array([e["frames"] for e in entries], float)
    return {
        "group": label, "sequences": len(entries),
        "median_mpjpe_mm": float(np.median(fin)) if fin.size else math.nan,
        "mean_mpjpe_mm": float(np.mean(fin)) if fin.size else math.nan,
        "worst_mpjpe_mm": float(np.max(fin)) if fin.size else math.nan,
        "over_250mm": int(np.sum(fin > 250.0)) + int(np.sum(~np.isfinite(mp))),
        "initialised": int(np.sum(init < frames)),
        "median_frames_to_init": float(np.median(init)),
        "lost_frames": float(np.sum([e["lost_frames_after_init"] for e in entries])),
        "estimate_fraction": float(np.sum([e["frames_with_estimate"] for e in entries]) / max(1.0, frames.sum())),
    }


def mode_tables(per_sequence: dict[str, dict], tags: dict[str, dict]) -> dict[str, list[dict]]:
    """Rows per level and per failure mode.

    per_sequence: sequence name -> its run's metrics (``metrics.summarise`` keys: ``mpjpe_mm``,
        ``frames_to_init``, ``lost_frames_after_init``, ``frames``, ``frames_with_estimate``);
        several runs of a sequence should be averaged by the caller.
    tags: sequence name -> :func:`sequence_tags`.
    Returns ``{"levels": rows, "modes": rows, "groups": rows}``: one row per level, per failure
    mode (and ``none`` for sequences in no mode), and the acceptance groups ``clean +
    cluttered`` and ``dense + hard`` and ``all``.
    """
    names = [n for n in per_sequence if n in tags]
    by_level: dict[str, list] = {}
    by_mode: dict[str, list] = {m: [] for m in MODES + ("none",)}
    for n in names:
        by_level.setdefault(tags[n]["level"], []).append(per_sequence[n])
        for m in tags[n]["modes"] or ["none"]:
            by_mode[m].append(per_sequence[n])
    groups = [("clean + cluttered", ("clean", "cluttered")), ("dense + hard", ("dense", "hard")),
              ("all", tuple(by_level))]
    return {
        "levels": [_row(lv, es) for lv, es in by_level.items()],
        "modes": [_row(m, es) for m, es in by_mode.items() if es],
        "groups": [_row(label, [per_sequence[n] for n in names if tags[n]["level"] in lvs])
                   for label, lvs in groups if any(tags[n]["level"] in lvs for n in names)],
    }


def format_mode_tables(tables: dict[str, list[dict]]) -> str:
    """The markdown of :func:`mode_tables`' rows (three tables)."""
    head = ("| {title} | sequences | median MPJPE mm | mean | worst | over 250 mm | initialised | "
            "median init frame | lost frames | frames with estimate |")
    out = []
    for key, title in (("groups", "group"), ("levels", "level"), ("modes", "failure mode")):
        out += [head.format(title=title), "|---|" + "---:|" * 9]
        for r in tables[key]:
            out.append(f"| {r['group']} | {r['sequences']} | {r['median_mpjpe_mm']:.1f} | {r['mean_mpjpe_mm']:.1f} | "
                       f"{r['worst_mpjpe_mm']:.1f} | {r['over_250mm']} | {r['initialised']}/{r['sequences']} | "
                       f"{r['median_frames_to_init']:.0f} | {r['lost_frames']:.0f} | {100 * r['estimate_fraction']:.0f} % |")
        out.append("")
    return "\n".join(out)
