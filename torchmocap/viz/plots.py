"""Plots of a run (matplotlib, Agg backend): each DOF over time, and a 3D stick-figure animation.

* :func:`plot_dofs`: a grid of small plots, one per DOF of ``poses.csv`` (angles in degrees,
  root translations in mm), the estimate solid, the truth (``SEQ/truth/poses.csv``) dashed
  when given, frames without a confident estimate shaded.
* :func:`animate_skeleton`: the 11 (or 17) key points of ``joints.csv`` as a stick figure in 3D,
  Y-up (the camera looks along -z; the subject's left side red, right side green), written as MP4
  through OpenCV's ``mp4v`` writer (no ffmpeg needed), or as GIF through Pillow when the name
  ends in ``.gif`` or OpenCV cannot write MP4 here.
* :func:`write_plots`: both, plus a still PNG of the stick figure, into a folder.
"""

from __future__ import annotations

import csv
import tempfile
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")  # noqa: E402  (no display; must precede pyplot)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402

from torchmocap.outputs.errors import ExportError  # noqa: E402
from torchmocap.outputs.reader import Run  # noqa: E402
from torchmocap.viz.bones import bones_for  # noqa: E402

__all__ = ["plot_dofs", "animate_skeleton", "skeleton_still", "write_plots", "Cv2Writer"]

LEFT, RIGHT, MID, TRUTH = "#d62728", "#2ca02c", "#1f77b4", "#444444"


def _angle(name: str) -> bool:
    return not name.startswith("root_t")


def plot_dofs(time_s: np.ndarray, q: np.ndarray, dof_names, path, truth_q: np.ndarray | None = None,
              confident: np.ndarray | None = None, title: str = "") -> Path:
    """One panel per DOF over time.

    Args:
        time_s: ``[T]`` seconds.
        q: ``[T, D]`` estimate (rad; root translations mm).
        dof_names: D names (``root_tx``... are drawn in mm, the rest in degrees).
        path: PNG file to write.
        truth_q: ``[T, D]`` truth on the same frames (NaN where absent), dashed.
        confident: ``[T]`` bool; frames where it is False are shaded.
    """
    D = len(dof_names)
    cols = 4 if D <= 20 else 5
    rows = int(np.ceil(D / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 1.55 * rows + 0.5), sharex=True, squeeze=False)
    for d, ax in enumerate(axes.ravel()):
        if d >= D:
            ax.axis("off")
            continue
        name = dof_names[d]
        scale = 1.0 if not _angle(name) else 180.0 / np.pi
        if confident is not None and not np.all(confident):
            ax.fill_between(time_s, 0, 1, where=~np.asarray(confident, bool), color="#f2d0d0", step="mid",
                            transform=ax.get_xaxis_transform(), linewidth=0)
        if truth_q is not None:
            ax.plot(time_s, truth_q[:, d] * scale, "--", color=TRUTH, linewidth=1.0, label="truth")
        ax.plot(time_s, q[:, d] * scale, color=MID, linewidth=1.2, label="estimate")
        ax.set_title(f"{name} ({'mm' if not _angle(name) else 'deg'})", fontsize=8, pad=2)
        ax.tick_params(labelsize=7)
        ax.grid(True, linewidth=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=7)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if confident is not None and not np.all(confident):
        handles.append(plt.Rectangle((0, 0), 1, 1, color="#f2d0d0"))
        labels.append("not confident")
    fig.legend(handles, labels, loc="upper right", fontsize=8, ncol=len(labels), frameon=False)
    if title:
        fig.suptitle(title, fontsize=9, x=0.01, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _colour(names, a: int, b: int) -> str:
    n = names[a] + names[b]
    return LEFT if "left" in n else RIGHT if "right" in n else MID


def _to_plot(P_cam: np.ndarray) -> np.ndarray:
    """Camera (x right, y down, z forward) -> plot axes (x right, y depth away, z up)."""
    return np.stack((P_cam[..., 0], P_cam[..., 2], -P_cam[..., 1]), axis=-1)


class _Figure:
    """A 3D axes with fixed limits around all frames and one line per bone."""

    def __init__(self, joints_mm: np.ndarray, joint_names, size_px: int = 480, title: str = ""):
        self.names = list(joint_names)
        self.P = _to_plot(np.asarray(joints_mm, dtype=np.float64))
        self.bones = bones_for(self.names)
        self.fig = plt.figure(figsize=(size_px / 80, size_px / 80), dpi=80)
        self.ax = self.fig.add_subplot(projection="3d")
        self.fig.subplots_adjust(left=0.0, right=0.95, bottom=0.03, top=1.0)
        finite = self.P[np.isfinite(self.P).all(-1)]
        centre = np.median(finite, axis=0) if len(finite) else np.zeros(3)
        half = max(600.0, float(np.nanmax(np.abs(finite - centre))) * 1.05) if len(finite) else 1000.0
        for set_lim, c in zip((self.ax.set_xlim, self.ax.set_ylim, self.ax.set_zlim), centre):
            set_lim(c - half, c + half)
        self.ax.set_box_aspect((1, 1, 1))
        self.ax.set_xlabel("x (mm)", fontsize=7)
        self.ax.set_ylabel("depth z (mm)", fontsize=7)
        self.ax.set_zlabel("up -y (mm)", fontsize=7)
        self.ax.tick_params(labelsize=6)
        self.ax.view_init(elev=12, azim=-70)
        self.lines = [self.ax.plot([], [], [], color=_colour(self.names, a, b), linewidth=2.5)[0] for a, b in self.bones]
        self.dots = self.ax.plot([], [], [], "o", color="k", markersize=3)[0]
        self.text = self.ax.text2D(0.02, 0.95, "", transform=self.ax.transAxes, fontsize=8)
        self.title = title

    def draw(self, i: int, label: str = ""):
        P = self.P[i]
        for line, (a, b) in zip(self.lines, self.bones):
            line.set_data_3d([P[a, 0], P[b, 0]], [P[a, 1], P[b, 1]], [P[a, 2], P[b, 2]])
        self.dots.set_data_3d(P[:, 0], P[:, 1], P[:, 2])
        self.text.set_text(" ".join(t for t in (self.title, label) if t))
        return [*self.lines, self.dots, self.text]


class Cv2Writer(animation.AbstractMovieWriter):
    """A matplotlib movie writer that encodes MP4 with OpenCV (``mp4v``); no ffmpeg needed."""

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi)
        self._writer = None

    def grab_frame(self, **savefig_kwargs):
        self.fig.canvas.draw()
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        bgr = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR)
        h, w = bgr.shape[:2]
        h2, w2 = h - h % 2, w - w % 2
        if self._writer is None:
            self._writer = cv2.VideoWriter(str(self.outfile), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w2, h2))
            if not self._writer.isOpened():
                raise OSError(f"{self.outfile}: OpenCV cannot write MP4 here")
        self._writer.write(np.ascontiguousarray(bgr[:h2, :w2]))

    def finish(self):
        if self._writer is not None:
            self._writer.release()

    @classmethod
    def isAvailable(cls) -> bool:
        with tempfile.TemporaryDirectory() as tmp:
            w = cv2.VideoWriter(str(Path(tmp) / "probe.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (16, 16))
            ok = w.isOpened()
            w.release()
        return ok


def animate_skeleton(joints_mm: np.ndarray, joint_names, path, fps: float = 30.0, time_s=None,
                     size_px: int = 480, title: str = "", step: int = 1) -> Path:
    """A 3D stick-figure animation of ``joints_mm [T, K, 3]`` (left camera frame, mm).

    Writes MP4 (OpenCV) unless ``path`` ends in ``.gif`` or MP4 cannot be written here, then
    GIF (Pillow); returns the path actually written. ``step`` keeps every step-th frame (the
    playback rate is divided accordingly, so the motion keeps its speed).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = _Figure(joints_mm, joint_names, size_px, title)
    T = f.P.shape[0]
    idx = list(range(0, T, max(1, int(step))))
    ts = np.arange(T) / fps if time_s is None else np.asarray(time_s)

    def update(n):
        i = idx[n]
        return f.draw(i, f"t = {ts[i]:.2f} s")

    anim = animation.FuncAnimation(f.fig, update, frames=len(idx), blit=False)
    rate = fps / max(1, int(step))
    if path.suffix.lower() != ".gif" and Cv2Writer.isAvailable():
        anim.save(str(path.with_suffix(".mp4")), writer=Cv2Writer(fps=rate))
        path = path.with_suffix(".mp4")
    else:
        path = path.with_suffix(".gif")
        anim.save(str(path), writer=animation.PillowWriter(fps=rate))
    plt.close(f.fig)
    return path


def skeleton_still(joints_mm: np.ndarray, joint_names, path, frames=None, panel_px: int = 260,
                   title: str = "", time_s=None) -> Path:
    """A PNG strip of the stick figure at a few frames (default: 4 spread over the run), one 3D
    panel per frame with the same axes, so a single picture shows the motion."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    P = _to_plot(np.asarray(joints_mm, dtype=np.float64))
    T = P.shape[0]
    frames = list(np.unique(np.linspace(0, T - 1, min(4, T)).round().astype(int))) if frames is None else list(frames)
    names = list(joint_names)
    bones = bones_for(names)
    finite = P[np.isfinite(P).all(-1)]
    centre = np.median(finite, axis=0) if len(finite) else np.zeros(3)
    half = max(600.0, float(np.nanmax(np.abs(finite - centre))) * 1.05) if len(finite) else 1000.0
    n = len(frames)
    fig = plt.figure(figsize=(panel_px * n / 80, (panel_px + 30) / 80), dpi=80)
    ts = np.arange(T) / 30.0 if time_s is None else np.asarray(time_s)
    for k, i in enumerate(frames):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        for a, b in bones:
            ax.plot([P[i, a, 0], P[i, b, 0]], [P[i, a, 1], P[i, b, 1]], [P[i, a, 2], P[i, b, 2]],
                    color=_colour(names, a, b), linewidth=2.5)
        ax.plot(P[i, :, 0], P[i, :, 1], P[i, :, 2], "o", color="k", markersize=2.5)
        for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            set_lim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=12, azim=-70)
        ax.tick_params(labelsize=5, pad=0)
        ax.set_title(f"frame {i}, t = {ts[i]:.2f} s", fontsize=8, pad=0)
    if title:
        fig.suptitle(title + "  (x right, depth, up; red: left side, green: right side)", fontsize=8, x=0.01,
                     ha="left")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.88, wspace=0.0)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _truth_on_frames(seq, frames: np.ndarray, dof_names) -> np.ndarray:
    """``[T, D]`` truth poses of SEQ on the run's frames (NaN where absent).

    Raises:
        ExportError: SEQ has no ``truth/poses.csv``.
    """
    path = Path(seq) / "truth" / "poses.csv"
    if not path.is_file():
        raise ExportError(f"{path}: no truth poses (SEQ/truth/poses.csv)")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    cols = [header.index(n) if n in header else None for n in dof_names]
    by_frame = {int(r[0]): r for r in rows[1:] if r}
    out = np.full((len(frames), len(dof_names)), np.nan)
    for i, fr in enumerate(frames):
        r = by_frame.get(int(fr))
        if r is not None:
            out[i] = [float(r[c]) if c is not None else np.nan for c in cols]
    return out


def write_plots(run: Run, folder, truth_seq=None, fps: float | None = None, step: int | None = None) -> list[Path]:
    """DOF plot, stick-figure animation and still of a :class:`torchmocap.outputs.reader.Run` into
    ``folder``: ``dofs.png``, ``skeleton.mp4`` (or ``.gif``), ``skeleton.png`` (the ``plots``
    export, docs/formats.md §5.5). ``truth_seq``: a sequence folder whose
    ``truth/poses.csv`` is drawn dashed.

    Raises:
        ExportError: ``truth_seq`` has no ``truth/poses.csv``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    truth = _truth_on_frames(truth_seq, run.frames, run.dof_names) if truth_seq else None
    confident = np.array([s == "tracking" for s in run.state])
    rate = float(fps) if fps else run.fps
    name = run.folder.name
    out = [plot_dofs(run.time_s, run.q, run.dof_names, folder / "dofs.png", truth, confident,
                     f"{name}: DOFs over time" + (" (dashed: truth)" if truth is not None else ""))]
    T = len(run.frames)
    step = step or max(1, int(np.ceil(T / 300)))  # at most ~300 frames in the animation
    out.append(animate_skeleton(run.joints_mm, run.joint_names, folder / "skeleton.mp4", rate, run.time_s,
                                title=name, step=step))
    out.append(skeleton_still(run.joints_mm, run.joint_names, folder / "skeleton.png", title=name,
                              time_s=run.time_s))
    return out
