"""The model drawn over both views: silhouette edges, skeleton, skin blobs and their labels."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from torchmocap.viz.bones import UPPER_BODY_BONES, bones_for
from torchmocap.viz.video import VideoWriter

__all__ = ["draw_overlay", "draw_label", "geometry_of_pose", "overlay_geometry", "overlay_pose", "render_overlay",
           "OverlayGeometry", "OverlayWriter"]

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


@dataclass(frozen=True)
class OverlayGeometry:
    """What an overlay frame shows, in pixels of each camera (numpy, CPU): computed on the
    tracking thread by :func:`overlay_geometry` (it runs the model), drawn anywhere by
    :func:`render_overlay` (numpy and OpenCV only). C = cameras, P = edge points per camera,
    K = key points.

    Attributes:
        edges_uv: ``[C, P, 2]`` float silhouette edge points (P = 0 without an estimate).
        edges_valid: ``[C, P]`` bool, the edge points to draw.
        keypoints_uv: ``[K, C, 2]`` float key points of the estimate (K = 0 without one).
        bones: ``(a, b)`` key point index pairs joined by a line, and each line's RGB colour.
        truth_uv: ``[K', C, 2]`` float truth key points (NaN where absent), or None.
        blobs: ``(present [3] bool, centroids_px [3, C, 2], areas_px [3, C])`` of the head and
            hand blobs, or None.
    """

    edges_uv: np.ndarray
    edges_valid: np.ndarray
    keypoints_uv: np.ndarray
    bones: tuple
    truth_uv: np.ndarray | None = None
    blobs: tuple | None = None


def overlay_pose(model, q: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(link_poses [1, L, 4, 4], keypoints_mm [K, 3] float64)`` of the configuration ``q [D]``
    (the model's forward kinematics, on the caller's thread), None for None or a NaN ``q`` (a
    frame without an estimate)."""
    if q is None or not bool(torch.isfinite(q).all()):
        return None
    with torch.no_grad():
        pose = model(q[None].to(model.lower.device))
        return pose.link_poses, pose.keypoints_mm[0].cpu().to(torch.float64)


def _blob_arrays(blobs) -> tuple | None:
    """A ``BlobObservation``'s ``(present, centroids_px, areas_px)`` as numpy arrays."""
    if blobs is None:
        return None
    return blobs.present.cpu().numpy().astype(bool), blobs.centroids_px.cpu().numpy(), blobs.areas_px.cpu().numpy()


def geometry_of_pose(pose: tuple | None, keypoint_names, sampler, rig, blobs: tuple | None = None,
                     truth_mm: np.ndarray | None = None) -> OverlayGeometry:
    """The :class:`OverlayGeometry` of an :func:`overlay_pose` (None: no model drawn): its
    silhouette edge points (``sampler``) and key points projected by ``rig``, with ``blobs``
    (``(present, centroids_px, areas_px)`` numpy arrays) and the truth key points ``truth_mm
    [K', 3]`` (left camera frame, mm). Small torch work without autograd and without changing
    ``sampler`` or ``rig``: it may run on a thread beside the tracker."""
    names = list(keypoint_names)
    C = len(rig.cameras)
    with torch.no_grad():
        if pose is not None:
            link_poses, kp = pose
            edges = sampler(link_poses)
            uv_kp = rig.project(kp).numpy()  # [K, C, 2]
            uv_edges = edges.uv[0].cpu().numpy()
            valid = edges.valid[0].cpu().numpy()
            bones = []
            for ia, ib in bones_for(names, UPPER_BODY_BONES):
                a, b = names[ia], names[ib]
                colour = LEFT_COLOUR if a.startswith("left") or b.startswith("left") else (
                    RIGHT_COLOUR if a.startswith("right") or b.startswith("right") else (255, 255, 255))
                bones.append((ia, ib, colour))
        else:
            uv_edges, valid, uv_kp, bones = np.zeros((C, 0, 2)), np.zeros((C, 0), bool), np.zeros((0, C, 2)), []
        truth_uv = None if truth_mm is None else rig.project(torch.as_tensor(truth_mm, dtype=torch.float64)).numpy()
    return OverlayGeometry(uv_edges, valid, uv_kp, tuple(bones), truth_uv, blobs)


def overlay_geometry(model, sampler, rig, q: torch.Tensor | None, blobs=None,
                     truth_mm: np.ndarray | None = None) -> OverlayGeometry:
    """The :class:`OverlayGeometry` of the configuration ``q [D]`` (None, or NaN as on a frame
    without an estimate: no model), the frame's ``blobs`` (a ``BlobObservation``) and the
    truth key points ``truth_mm [K', 3]`` (left camera frame, mm)."""
    return geometry_of_pose(overlay_pose(model, q), model.keypoint_names, sampler, rig, _blob_arrays(blobs), truth_mm)


def _dots(canvas: np.ndarray, uv: np.ndarray, colour) -> None:
    """Set the pixels nearest to the points ``uv [P, 2]`` (inside the image) to ``colour``, in
    place: what ``cv2.circle(canvas, (round(u), round(v)), 0, colour, -1)`` does for each point."""
    px = np.rint(uv[np.isfinite(uv).all(axis=1)]).astype(np.int64)
    h, w = canvas.shape[:2]
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    canvas[px[inside, 1], px[inside, 0]] = colour


def render_overlay(left: np.ndarray, right: np.ndarray, geometry: OverlayGeometry, text: str = "") -> np.ndarray:
    """Both views side by side (RGB uint8 ``[H, 2W, 3]``) with ``geometry`` drawn: edges as
    yellow dots, the subject's left side red, right side green, blobs as circles with their
    labels, truth key points as small white crosses, ``text`` in the top-left corner.
    Numpy and OpenCV only (no torch): safe on a background thread."""
    g = geometry
    views = []
    for c, img in enumerate((left, right)):
        canvas = np.ascontiguousarray(img.copy())
        if g.edges_uv.shape[1]:
            _dots(canvas, g.edges_uv[c][g.edges_valid[c]], EDGE_COLOUR)
        for ia, ib, colour in g.bones:
            pa, pb = g.keypoints_uv[ia, c], g.keypoints_uv[ib, c]
            cv2.line(canvas, tuple(int(x) for x in np.round(pa)), tuple(int(x) for x in np.round(pb)), colour, 1,
                     cv2.LINE_AA)
        if g.truth_uv is not None:
            for p in g.truth_uv[:, c]:
                if not np.isfinite(p).all():
                    continue
                cv2.drawMarker(canvas, tuple(int(x) for x in np.round(p)), (255, 255, 255), cv2.MARKER_CROSS, 5, 1)
        if g.blobs is not None:
            present, centroids, areas = g.blobs
            for k in range(3):
                if present[k]:
                    u, v = centroids[k, c].tolist()
                    r = max(3, int(np.sqrt(float(areas[k, c]) / np.pi)))
                    cv2.circle(canvas, (int(u), int(v)), r, (255, 0, 255), 1, cv2.LINE_AA)
                    draw_label(canvas, BLOB_LABELS[k], (int(u) + r + 1, int(v) - r), (255, 0, 255), canvas.shape[0],
                               box=(40, 0, 40))
        views.append(canvas)
    out = np.concatenate(views, axis=1)
    if text:
        draw_label(out, text, (0, 0), (255, 255, 255), out.shape[0])
    return out


def draw_overlay(left: np.ndarray, right: np.ndarray, model, sampler, rig, q: torch.Tensor | None, blobs=None,
                 text: str = "", truth_mm: np.ndarray | None = None) -> np.ndarray:
    """Both views side by side (RGB uint8 ``[H, 2W, 3]``) with the configuration ``q [D]`` drawn
    (None, or NaN as on a frame without an estimate: the model is not drawn): the
    :func:`overlay_geometry` of the frame through :func:`render_overlay`."""
    return render_overlay(left, right, overlay_geometry(model, sampler, rig, q, blobs, truth_mm), text)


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
        self._video.write(self._scaled(rgb))

    def write_frame(self, left: np.ndarray, right: np.ndarray, model, sampler, rig, q: torch.Tensor | None,
                    blobs=None, text: str = "", truth_mm: np.ndarray | None = None) -> None:
        """Queue the overlay of one frame, as :func:`draw_overlay` draws it (same arguments),
        with only the forward kinematics of ``q`` on the caller's thread (:func:`overlay_pose`):
        the edge points, projections, drawing and enlarging run on the encoder's thread. The
        views (``[H, W, 3]`` uint8 RGB each) and ``truth_mm`` must not change afterwards."""
        pose, blob_arrays = overlay_pose(model, q), _blob_arrays(blobs)
        names = list(model.keypoint_names)

        def make() -> np.ndarray:
            geometry = geometry_of_pose(pose, names, sampler, rig, blob_arrays, truth_mm)
            return self._scaled(render_overlay(left, right, geometry, text))

        h, w = left.shape[0], left.shape[1] + right.shape[1]
        scale = self._scale_for(h)
        self._video.write_later(make, h * scale, w * scale)

    def _scale_for(self, height: int) -> int:
        """The enlargement (fixed by the first frame when ``scale`` is None)."""
        if self.scale is None:
            self.scale = 2 if height < 480 else 1
        return self.scale

    def _scaled(self, rgb: np.ndarray) -> np.ndarray:
        scale = self._scale_for(rgb.shape[0])
        if scale != 1:
            rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        return rgb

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
