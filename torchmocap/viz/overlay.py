"""The model drawn over both views: silhouette edges, skeleton, skin blobs and their labels."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from torchmocap.viz.bones import UPPER_BODY_BONES, bones_for
from torchmocap.viz.video import VideoWriter

__all__ = ["draw_overlay", "draw_label", "OverlayWriter"]

BLOB_LABELS = ("head", "L hand", "R hand")
LEFT_COLOUR, RIGHT_COLOUR, EDGE_COLOUR = (255, 80, 80), (80, 255, 80), (255, 255, 0)  # RGB
FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_label(canvas: np.ndarray, text: str, org: tuple[int, int], colour=(255, 255, 255), height_px: int = 240,
               box=(0, 0, 0)) -> None:
    """Draw ``text`` in place on ``canvas`` (RGB uint8) with its top-left corner at ``org``, on a
    filled ``box``-coloured rectangle (one font, one thickness: legible on any background).

    ``height_px``: the height of one camera view; the font grows with it (320 x 240: 9 px
    capitals, thickness 1; 640 x 480: 18 px, thickness 2).
    """
    scale = 0.38 * max(1.0, height_px / 240.0)
    thick = 1 if height_px < 400 else 2
    (tw, th), base = cv2.getTextSize(text, FONT, scale, thick)
    pad = max(2, int(round(th * 0.3)))
    x0, y0 = int(org[0]), int(org[1])
    x1, y1 = min(canvas.shape[1] - 1, x0 + tw + 2 * pad), min(canvas.shape[0] - 1, y0 + th + base + 2 * pad)
    if box is not None:
        cv2.rectangle(canvas, (x0, y0), (x1, y1), box, -1)
    cv2.putText(canvas, text, (x0 + pad, y0 + pad + th), FONT, scale, colour, thick, cv2.LINE_AA)


def draw_overlay(left: np.ndarray, right: np.ndarray, model, sampler, rig, q: torch.Tensor | None, blobs=None,
                 text: str = "", truth_mm: np.ndarray | None = None) -> np.ndarray:
    """Both views side by side (RGB uint8 ``[H, 2W, 3]``) with the configuration ``q [D]`` drawn
    (None, or NaN as on a frame without an estimate: the model is not drawn).

    Edges are yellow dots, the subject's left side red, right side green; blobs are circles with
    their labels; truth key points (when given) are small white crosses.
    """
    names = model.keypoint_names
    if q is not None and bool(torch.isfinite(q).all()):
        with torch.no_grad():
            pose = model(q[None].to(model.lower.device))
            edges = sampler(pose.link_poses)
            kp = pose.keypoints_mm[0].cpu().to(torch.float64)
        uv_kp = rig.project(kp).numpy()  # [K, 2, 2]
        uv_edges = edges.uv[0].cpu().numpy()
        valid = edges.valid[0].cpu().numpy()
        bones = bones_for(names, UPPER_BODY_BONES)
    else:
        uv_edges, valid, bones = np.zeros((2, 0, 2)), np.zeros((2, 0), bool), []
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
                if not np.isfinite(p).all():
                    continue
                cv2.drawMarker(canvas, tuple(int(x) for x in np.round(p)), (255, 255, 255), cv2.MARKER_CROSS, 5, 1)
        if blobs is not None:
            for k in range(3):
                if bool(blobs.present[k]):
                    u, v = blobs.centroids_px[k, c].tolist()
                    r = max(3, int(np.sqrt(float(blobs.areas_px[k, c]) / np.pi)))
                    cv2.circle(canvas, (int(u), int(v)), r, (255, 0, 255), 1, cv2.LINE_AA)
                    draw_label(canvas, BLOB_LABELS[k], (int(u) + r + 1, int(v) - r), (255, 0, 255), canvas.shape[0],
                               box=(40, 0, 40))
        views.append(canvas)
    out = np.concatenate(views, axis=1)
    if text:
        draw_label(out, text, (0, 0), (255, 255, 255), out.shape[0])
    return out


class OverlayWriter:
    """Writes overlay frames into an MP4 as they come: H.264 where ``imageio-ffmpeg`` provides it
    (browsers play it), else OpenCV's ``mp4v`` with a note; encoded in a background thread
    (:class:`torchmocap.viz.video.VideoWriter`).

    ``scale``: each frame is enlarged by this factor (nearest neighbour: thin lines keep their
    colour through the 4:2:0 chroma of H.264); None: 2 for views under 480 rows, else 1.
    ``progress``: show a progress bar (stderr) while :meth:`close` encodes what is still queued.
    """

    def __init__(self, path, fps: float, scale: int | None = None, codec: str = "auto", progress: bool = True):
        self.path = Path(path)
        self.fps = fps
        self.scale = scale
        self.progress = progress
        self._video = VideoWriter(self.path, fps, codec=codec)

    @property
    def codec(self) -> str:
        """``"h264"`` or ``"mp4v"``."""
        return self._video.codec

    def write(self, rgb: np.ndarray) -> None:
        """Queue one overlay frame (``[H, 2W, 3]`` uint8 RGB, as :func:`draw_overlay` returns)."""
        if self.scale is None:
            self.scale = 2 if rgb.shape[0] < 480 else 1
        if self.scale != 1:
            rgb = cv2.resize(rgb, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_NEAREST)
        self._video.write(rgb)

    def close(self) -> None:
        """Encode the queued frames and finish the file (with a bar once this has taken 2 s)."""
        t0, bar = time.perf_counter(), None

        def update(done, total):
            nonlocal bar
            if bar is None and self.progress and time.perf_counter() - t0 > 2.0:
                bar = tqdm(total=total, initial=done, unit="frame", desc=f"finishing {self.path.name}", file=sys.stderr)
            if bar is not None:
                bar.update(done - bar.n)

        try:
            self._video.close(progress=update)
        finally:
            if bar is not None:
                bar.close()
