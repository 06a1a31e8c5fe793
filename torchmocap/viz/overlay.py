"""The model drawn over both views: silhouette edges, skeleton, skin blobs and their labels."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from torchmocap.viz.bones import UPPER_BODY_BONES, bones_for

__all__ = ["draw_overlay", "OverlayWriter"]

BLOB_LABELS = ("head", "L hand", "R hand")
LEFT_COLOUR, RIGHT_COLOUR, EDGE_COLOUR = (255, 80, 80), (80, 255, 80), (255, 255, 0)  # RGB


def draw_overlay(left: np.ndarray, right: np.ndarray, model, sampler, rig, q: torch.Tensor, blobs=None,
                 text: str = "", truth_mm: np.ndarray | None = None) -> np.ndarray:
    """Both views side by side (RGB uint8 ``[H, 2W, 3]``) with the configuration ``q [D]`` drawn.

    Edges are yellow dots, the subject's left side red, right side green; blobs are circles with
    their labels; truth key points (when given) are small white crosses.
    """
    device = model.lower.device
    with torch.no_grad():
        pose = model(q[None].to(device))
        edges = sampler(pose.link_poses)
        kp = pose.keypoints_mm[0].cpu().to(torch.float64)
    uv_kp = rig.project(kp).numpy()  # [K, 2, 2]
    uv_edges = edges.uv[0].cpu().numpy()
    valid = edges.valid[0].cpu().numpy()
    names = model.keypoint_names
    bones = bones_for(names, UPPER_BODY_BONES)
    views = []
    for c, img in enumerate((left, right)):
        canvas = np.ascontiguousarray(img.copy())
        for u, v in uv_edges[c][valid[c]]:
            cv2.circle(canvas, (int(round(u)), int(round(v))), 0, EDGE_COLOUR, -1)
        for ia, ib in bones:
            a, b = names[ia], names[ib]
            pa, pb = uv_kp[ia, c], uv_kp[ib, c]
            colour = LEFT_COLOUR if a.startswith("left") or b.startswith("left") else (
                RIGHT_COLOUR if a.startswith("right") or b.startswith("right") else (255, 255, 255))
            cv2.line(canvas, tuple(int(x) for x in np.round(pa)), tuple(int(x) for x in np.round(pb)), colour, 1,
                     cv2.LINE_AA)
        if truth_mm is not None:
            for p in rig.project(torch.as_tensor(truth_mm, dtype=torch.float64)).numpy()[:, c]:
                cv2.drawMarker(canvas, tuple(int(x) for x in np.round(p)), (255, 255, 255), cv2.MARKER_CROSS, 5, 1)
        if blobs is not None:
            for k in range(3):
                if bool(blobs.present[k]):
                    u, v = blobs.centroids_px[k, c].tolist()
                    r = max(3, int(np.sqrt(float(blobs.areas_px[k, c]) / np.pi)))
                    cv2.circle(canvas, (int(u), int(v)), r, (255, 0, 255), 1, cv2.LINE_AA)
                    cv2.putText(canvas, BLOB_LABELS[k], (int(u) + r, int(v)), cv2.FONT_HERSHEY_PLAIN, 0.7,
                                (255, 0, 255), 1, cv2.LINE_AA)
        views.append(canvas)
    out = np.concatenate(views, axis=1)
    if text:
        cv2.putText(out, text, (4, 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(out, text, (4, 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 255), 1, cv2.LINE_AA)
    return out


class OverlayWriter:
    """Writes overlay frames into an MP4 (OpenCV ``mp4v``) as they come."""

    def __init__(self, path, fps: float, scale: int = 2):
        self.path = Path(path)
        self.fps = fps
        self.scale = scale
        self._writer = None

    def write(self, rgb: np.ndarray) -> None:
        if self.scale != 1:
            rgb = cv2.resize(rgb, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_NEAREST)
        if self._writer is None:
            h, w = rgb.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise RuntimeError(f"{self.path}: OpenCV cannot write MP4 video here")
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
