"""Synthetic stereo scenes with ground truth, written as recorded-sequence folders.

:func:`make_scene` is the entry point: it loads the motion, builds the scene
(:func:`torchmocap.synth.scene_build.build_scene`; settings and levels:
:class:`torchmocap.synth.scene_config.SceneConfig`), renders every frame and writes the folder
(``docs/formats.md`` sections 1 and 9): calibration, images, subject, ground truth and a
``meta.yaml`` that regenerates it. The same seed writes byte-identical files.

Ground truth: ``truth/joints.csv`` is in the left camera frame *at each frame*; with a moving
rig ``truth/rig.csv`` gives that frame's ``T_cam_world`` (row-major R, then t in mm), and
``truth/poses.csv`` holds the body-model DOFs expressed in the same per-frame camera frame.
"""
from __future__ import annotations

import csv
from dataclasses import asdict
import io
from pathlib import Path
import sys

import cv2
import numpy as np
from tqdm import tqdm
import yaml

from torchmocap.body import save_subject
from torchmocap.geometry.calib_io import save_calib
from torchmocap.synth.keypoints import JOINT_NAMES
from torchmocap.synth.scene_build import Scene, build_scene, load_scene_motion
from torchmocap.synth.scene_config import SCENE_LEVELS, SceneConfig, make_rig

__all__ = ["SCENE_LEVELS", "SceneConfig", "Scene", "make_scene", "build_scene", "make_rig", "load_scene_motion",
           "contact_sheet", "scene_is_current", "RENDERER_VERSION"]

RENDERER_VERSION = "raycast-1"
"""Written to ``meta.yaml``; changes when the renderer's images change."""


# ---------------------------------------------------------------------------------------------
# Writing a sequence folder

def contact_sheet(frames: list[tuple[int, np.ndarray, np.ndarray]], path, title: str = "") -> None:
    """Write a PNG grid of (index, left, right) stereo pairs, two pairs per row."""
    tiles = []
    for i, left, right in frames:
        pair = np.concatenate((left, np.full((left.shape[0], 4, 3), 255, np.uint8), right), 1)[..., ::-1].copy()
        cv2.putText(pair, f"{i}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(pair, f"{i}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(pair)
    if len(tiles) % 2:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate((a, np.full((a.shape[0], 8, 3), 255, np.uint8), b), 1) for a, b in zip(tiles[::2], tiles[1::2])]
    sheet = np.concatenate([np.concatenate((r, np.full((6, r.shape[1], 3), 255, np.uint8)), 0) for r in rows], 0)
    if title:
        bar = np.full((22, sheet.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        sheet = np.concatenate((bar, sheet), 0)
    cv2.imwrite(str(path), sheet)


def _plain(x):
    """numpy scalars / arrays / tuples -> plain Python for yaml.safe_dump."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x)
    return x


def _fmt(v: float) -> str:
    return f"{v:.4f}"


def make_scene(motion_spec, level: str = "clean", seconds: float = 10.0, seed: int = 0, out_dir="scene",
               width: int = 320, height: int = 240, fps: float = 30.0, *, motion=None,
               contact_sheet_frames: int = 0, progress=None, config: SceneConfig | None = None,
               **overrides) -> Path:
    """Render a synthetic stereo sequence folder (``docs/formats.md`` sections 1 and 9) with
    ground truth.

    Args:
        motion_spec: ``"procedural:NAME"`` or a ``.bvh`` path (see ``synth.motion.load_motion``).
        level: ``clean``, ``cluttered``, ``hard`` or ``dense``.
        seconds, seed, width, height, fps: scene settings (``SceneConfig`` fields).
        out_dir: the sequence folder (created; existing frame files are replaced).
        motion: a preloaded Motion for ``motion_spec`` (skips loading; must match fps).
        contact_sheet_frames: when > 0, also write ``contact_sheet.png`` with that many frames.
        progress: optional callable ``(frame_index, num_frames)``, or True for a progress bar
            (tqdm, on stderr) over the frames.
        config: a complete :class:`SceneConfig` (e.g. ``SceneConfig.from_dict(meta["scene"])``
            to regenerate a folder); then level, seconds, seed, width, height, fps and
            overrides are ignored.
        overrides: other :class:`SceneConfig` fields.
    Returns:
        the folder's path. Files: calib.yaml, left/NNNNNN.png, right/NNNNNN.png, subject.yaml,
        meta.yaml, truth/joints.csv, truth/poses.csv, truth/rig.csv (and contact_sheet.png).
    """
    if config is not None:
        cfg = config
    else:
        cfg = SceneConfig.for_level(level, width=int(width), height=int(height), fps=float(fps),
                                    seconds=float(seconds), seed=int(seed), **overrides)
    if motion is None:
        motion = load_scene_motion(motion_spec, cfg)
    elif abs(motion.fps - cfg.fps) > 1e-9:
        raise ValueError(f"motion fps {motion.fps} != scene fps {cfg.fps}")
    scene = build_scene(cfg, motion)
    out = Path(out_dir)
    for sub in ("left", "right", "truth"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for sub in ("left", "right"):
        for old in (out / sub).glob("*.png"):
            old.unlink()
    save_calib(scene.rig, out / "calib.yaml")
    save_subject(motion.subject if scene.body is None else scene.body.subject_given, out / "subject.yaml")
    n = scene.num_frames
    sheet_idx = set()
    if contact_sheet_frames > 0:
        sheet_idx = {int(round(v)) for v in np.linspace(0, n - 1, min(contact_sheet_frames, n))}
    sheet = []
    bar = tqdm(total=n, unit="frame", desc=f"rendering {out.name}", file=sys.stderr) if progress is True else None
    try:
        for i in range(n):
            left, right = scene.render_frame(i)
            cv2.imwrite(str(out / "left" / f"{i:06d}.png"), left[..., ::-1])
            cv2.imwrite(str(out / "right" / f"{i:06d}.png"), right[..., ::-1])
            if i in sheet_idx:
                sheet.append((i, left, right))
            if bar is not None:
                bar.update(1)
            elif progress is not None:
                progress(i, n)
    finally:
        if bar is not None:
            bar.close()
    # ground truth
    names = list(JOINT_NAMES)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "joint", "x_mm", "y_mm", "z_mm"])
    rig_rows = []
    for i in range(n):
        J = scene.truth_joints(i)
        for j, name in enumerate(names):
            w.writerow([i, name, *(_fmt(v) for v in J[j])])
        T = scene.T_rig_world(i / cfg.fps)
        rig_rows.append([i, *(f"{v:.9f}" for v in T[:3, :3].ravel()), *(_fmt(v) for v in T[:3, 3])])
    (out / "truth" / "joints.csv").write_text(buf.getvalue())
    q = scene.truth_poses()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", *motion.dof_names])
    for i in range(n):
        w.writerow([i, *(f"{v:.6f}" for v in q[i])])
    (out / "truth" / "poses.csv").write_text(buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", *[f"r{a}{b}" for a in range(3) for b in range(3)], "tx_mm", "ty_mm", "tz_mm"])
    w.writerows(rig_rows)
    (out / "truth" / "rig.csv").write_text(buf.getvalue())
    # meta: everything needed to regenerate the folder
    info = {}
    for k, v in (motion.info or {}).items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            info[k] = v
    meta = dict(
        fps=cfg.fps, num_frames=n, generator="torchmocap.synth.scene", renderer=RENDERER_VERSION,
        source_motion=dict(spec=str(motion_spec), source=str(motion.source), kind=motion.kind,
                           motion_seed=cfg.motion_seed, info=info,
                           fit_residual_mm=None if motion.fit_residual_mm is None else
                           {k: round(float(v), 3) for k, v in motion.fit_residual_mm.items()}),
        seed=cfg.seed, level=cfg.level, scene=cfg.to_dict(), layout=scene.layout,
        distractors=[d.describe() for d in scene.distractors],
        camera_gains=[[round(float(g), 6) for g in row] for row in scene.gains],
        rig_moving=bool(cfg.rig_motion_mm > 0 or cfg.rig_motion_deg > 0),
        truth=dict(joints="truth/joints.csv: left camera frame at each frame (mm)",
                   poses="truth/poses.csv: body-model DOFs, root in the left camera frame at each frame",
                   rig="truth/rig.csv: T_cam_world of the left camera per frame (world = rig at frame 0)",
                   joint_names=names, dof_names=list(motion.dof_names)),
        body_shape={k: (list(v) if isinstance(v, tuple) else round(float(v), 4)) for k, v in asdict(scene.shape).items()},
    )
    if scene.body is not None:  # the drawn person: true and given measurements, their errors
        meta["body"] = scene.body.describe()
    (out / "meta.yaml").write_text(yaml.safe_dump(_plain(meta), sort_keys=False))
    if sheet:
        contact_sheet(sheet, out / "contact_sheet.png",
                      f"{Path(str(motion_spec)).name} | {cfg.level} | seed {cfg.seed} | {cfg.width}x{cfg.height} @ {cfg.fps:g} Hz")
    return out


def scene_is_current(folder, motion_spec, level: str = "clean", seconds: float = 10.0, seed: int = 0,
                     width: int = 320, height: int = 240, fps: float = 30.0) -> bool:
    """True when ``folder`` holds a complete scene that :func:`make_scene` would write with these
    arguments now: ``meta.yaml`` (written last) of this renderer version, motion spec and scene
    settings, and every frame of both views. (A folder from an aborted run has no ``meta.yaml``.)"""
    folder = Path(folder)
    try:
        meta = yaml.safe_load((folder / "meta.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return False
    if not isinstance(meta, dict) or meta.get("renderer") != RENDERER_VERSION:
        return False
    cfg = SceneConfig.for_level(level, width=int(width), height=int(height), fps=float(fps), seconds=float(seconds),
                                seed=int(seed))
    want = yaml.safe_load(yaml.safe_dump(_plain(cfg.to_dict()), sort_keys=False))
    n = meta.get("num_frames")
    return ((meta.get("source_motion") or {}).get("spec") == str(motion_spec) and meta.get("scene") == want
            and isinstance(n, int) and all(len(list((folder / side).glob("*.png"))) == n for side in ("left", "right")))
