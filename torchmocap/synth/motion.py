"""Motions for synthetic scenes: one entry point over procedural motions and BVH files.

>>> m = load_motion("procedural:wave", fps=30, seconds=2)
>>> m.q.shape, m.source
(torch.Size([60, 17]), 'procedural:wave')

A BVH spec (a path) goes: parse (:mod:`.bvh`) -> named family mapping onto our key points in
a stage frame (:func:`.retarget.map_bvh`) -> crop and resample the key point positions to
``fps`` by linear interpolation -> place the subject ``distance_mm`` in front of the left
camera, facing it (:func:`.retarget.stage_to_camera`) -> measure the subject unless one is
given (:func:`.measure.subject_from_keypoints`) -> batched IK of the BodyModel over all frames
(:func:`.ik.fit_body_model`), whose per-joint residual is reported in ``fit_residual_mm``.

The parts live in :mod:`.bvh`, :mod:`.families`, :mod:`.retarget`, :mod:`.measure`, :mod:`.ik`
and :mod:`.procedural`; this module re-exports their public names.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np
import torch

from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.synth.bvh import BvhError, BvhMotion, load_bvh, parse_bvh
from torchmocap.synth.families import FAMILIES, RetargetError, SkeletonFamily, detect_family
from torchmocap.synth.ik import FitResult, fit_body_model, initial_guess
from torchmocap.synth.keypoints import ALL_KEYPOINTS, JOINT_NAMES, LEG_KEYPOINTS
from torchmocap.synth.measure import subject_from_keypoints
from torchmocap.synth.procedural import list_procedural, procedural_motion
from torchmocap.synth.retarget import (StageKeypoints, camera_from_stage_transform, horizontal_travel_mm,
                                       load_bvh_keypoints, map_bvh, remove_travel, resample_keypoints,
                                       stage_to_camera)

__all__ = [
    "Motion", "load_motion", "motion_from_keypoints", "procedural_motion", "list_procedural",
    "BvhError", "BvhMotion", "load_bvh", "parse_bvh", "RetargetError", "SkeletonFamily", "FAMILIES",
    "StageKeypoints", "FitResult", "detect_family", "map_bvh", "load_bvh_keypoints",
    "resample_keypoints", "remove_travel", "horizontal_travel_mm", "stage_to_camera",
    "camera_from_stage_transform", "subject_from_keypoints",
    "fit_body_model", "initial_guess", "JOINT_NAMES", "LEG_KEYPOINTS", "ALL_KEYPOINTS",
]


@dataclass
class Motion:
    """A motion for the body model, with what the renderer and the ground truth need.

    q: [T, D] float32 (rad; root translation mm in the left camera frame), ``dof_names`` order.
    fps: frames per second of q.
    subject: the body measurements q is meant for.
    source: "procedural:NAME" or the BVH path.
    fit_residual_mm: mean IK residual per key point name (BVH), None for procedural motions.
    keypoints_mm: [T, K, 3] float32 the model's key points for q (left camera frame, mm).
    head_axes: [T, 3, 3] float32 head orientation, columns forward, left, up (camera frame).
    target_keypoints_mm: [T, K', 3] the mapped BVH key points the IK fitted (camera frame),
        names ``target_names``; None for procedural motions.
    T_cam_stage: [4, 4] stage -> camera transform used (BVH), else None.
    info: family, unit, stature, start frame, seed, ...
    """

    q: torch.Tensor
    fps: float
    subject: object
    source: str
    fit_residual_mm: dict[str, float] | None
    kind: str = "upper17"
    dof_names: list[str] = field(default_factory=list)
    keypoint_names: list[str] = field(default_factory=list)
    keypoints_mm: torch.Tensor | None = None
    head_axes: torch.Tensor | None = None
    target_keypoints_mm: np.ndarray | None = None
    target_names: tuple[str, ...] | None = None
    T_cam_stage: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.q.shape[0])

    @property
    def seconds(self) -> float:
        return self.n_frames / self.fps

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps


def _finish(q, fps, subject, source, residual, kind, model=None, **extra) -> Motion:
    model = model if model is not None else BodyModel(subject, kind=kind)
    with torch.no_grad():
        pose = model.forward(q)
    head = model.link_names.index("head")
    return Motion(q, float(fps), subject, source, residual, kind, list(model.dof_names),
                  list(model.keypoint_names), pose.keypoints_mm, pose.link_poses[:, head, :3, :3].clone(),
                  **extra)


def motion_from_keypoints(stage: StageKeypoints, fps: float = 30.0, seconds: float | None = None,
                          subject=None, *, kind: str = "upper17", start_s: float = 0.0,
                          distance_mm: float = 2500.0, facing_rad: float = 0.0,
                          camera_height_mm: float | None = None, min_depth_mm: float = 1500.0,
                          travel: str = "auto", max_travel_mm: float = 2500.0,
                          max_iter: int = 40,
                          smooth_weight: float = 1.0, face_weight: float = 0.3) -> Motion:
    """Retarget mapped BVH key points (stage frame) to a :class:`Motion` (see module doc).

    seconds: None for the whole clip from ``start_s``; longer than the clip: truncated.
    travel: "keep" the clip's horizontal travel, "remove" it (:func:`remove_travel`: walks on
        the spot), or "auto": remove it when the pelvis travels more than ``max_travel_mm``
        (a 5 m walk toward the camera leaves the model's root depth range, 0.8-6 m).
    """
    kp, face = stage.keypoints_mm, stage.face_forward
    i0 = int(round(start_s * stage.fps))
    if not 0 <= i0 < stage.n_frames:
        raise RetargetError(f"{stage.source}: start_s={start_s} is outside the clip "
                            f"({stage.n_frames / stage.fps:.2f} s)")
    kp, face = kp[i0:], face[i0:]
    dur = (kp.shape[0] - 1) / stage.fps
    n_max = int(math.floor(dur * fps + 1e-9)) + 1
    n = n_max if seconds is None else max(1, min(n_max, int(round(seconds * fps))))
    kp = resample_keypoints(kp, stage.fps, fps)[:n]
    face = resample_keypoints(face, stage.fps, fps)[:n]
    face = face / np.maximum(np.linalg.norm(face, axis=-1, keepdims=True), 1e-9)
    if travel not in ("auto", "keep", "remove"):
        raise ValueError(f"travel must be 'auto', 'keep' or 'remove', got {travel!r}")
    pel = stage.index("pelvis")
    removed = travel == "remove" or (travel == "auto" and horizontal_travel_mm(kp, pel) > max_travel_mm)
    if removed:
        kp = remove_travel(kp, fps, pelvis_index=pel)
    kc, T = stage_to_camera(kp, distance_mm, facing_rad, camera_height_mm,
                            pelvis_index=stage.index("pelvis"), head_index=stage.index("head"),
                            min_depth_mm=min_depth_mm)
    fc = face @ T[:3, :3].T
    if subject is None:
        subject = subject_from_keypoints(kc, stage.names)
    model = BodyModel(subject, kind=kind)
    fit = fit_body_model(kc, model, stage.names, fps=fps, face_forward_cam=fc, max_iter=max_iter,
                         smooth_weight=smooth_weight, face_weight=face_weight)
    info = dict(family=stage.family, mm_per_unit=stage.mm_per_unit, stature_mm=stage.stature_mm,
                start_frame=stage.start_frame + i0, source_fps=stage.fps, travel_removed=removed, ik_iterations=fit.iterations,
                ik_loss=fit.loss, ik_residual_mm=fit.residual_mm, face_forward_cam=fc)
    return _finish(fit.q, fps, subject, stage.source, fit.per_joint_mm, kind, model,
                   target_keypoints_mm=kc, target_names=stage.names, T_cam_stage=T, info=info)


def load_motion(spec: str, fps: float = 30.0, seconds: float | None = None, subject=None, *,
                kind: str = "upper17", seed: int | None = None, distance_mm: float = 2500.0,
                family: str | None = None, **bvh_options) -> Motion:
    """A :class:`Motion` from ``"procedural:NAME"`` or a path to a ``.bvh`` file.

    fps: output frame rate (BVH key points are resampled by linear interpolation).
    seconds: clip length; procedural default 4 s; BVH default the whole clip (never longer).
    subject: SubjectMeasurements; procedural default: the default subject; BVH default: measured
        from the mapped key points (:func:`subject_from_keypoints`).
    kind: "upper17" or "full25".
    seed: procedural variation (None: canonical motion).
    family: BVH skeleton family name (None: detected from the joint names).
    bvh_options: start_s, facing_rad, camera_height_mm, min_depth_mm, travel, max_travel_mm,
        max_iter, smooth_weight, face_weight
        (:func:`motion_from_keypoints`).
    """
    if spec.startswith("procedural:"):
        if bvh_options:
            raise TypeError(f"options {sorted(bvh_options)} apply to BVH motions only")
        name = spec.split(":", 1)[1]
        secs = 4.0 if seconds is None else float(seconds)
        q = procedural_motion(name, secs, fps, seed=seed, kind=kind, distance_mm=distance_mm)
        return _finish(q, fps, subject or SubjectMeasurements(), spec, None, kind,
                       info=dict(seed=seed))
    path = Path(spec)
    if path.suffix.lower() != ".bvh":
        raise ValueError(f"motion spec {spec!r}: expected 'procedural:NAME' "
                         f"(NAME in {', '.join(list_procedural())}) or a .bvh path")
    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {path}")
    stage = map_bvh(load_bvh(path), family, legs=True)
    return motion_from_keypoints(stage, fps, seconds, subject, kind=kind, distance_mm=distance_mm,
                                 **bvh_options)
