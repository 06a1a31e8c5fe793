"""Plots of a run (matplotlib, Agg backend): each DOF over time, and a 3D stick-figure animation.

* :func:`plot_dofs`: a grid of small plots, one per DOF of ``poses.csv`` (angles in degrees,
  root translations in mm), the estimate solid, the truth (``SEQ/truth/poses.csv``) dashed
  when given, frames without a confident estimate shaded.
* :func:`animate_skeleton`: the 11 (or 17) key points of ``joints.csv`` as a stick figure in 3D,
  Y-up (the camera looks along -z; the subject's left side red, right side green), written as MP4
  (H.264 through ``imageio-ffmpeg``'s ffmpeg, else OpenCV's ``mp4v``: :mod:`torchmocap.viz.video`),
  or as GIF through Pillow when the name ends in ``.gif`` or no MP4 writer works here.
* :func:`write_plots`: both, plus a still PNG of the stick figure, into a folder.
"""

from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")  # noqa: E402  (no display; must precede pyplot)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from tqdm import tqdm  # noqa: E402

from torchmocap.outputs.errors import ExportError  # noqa: E402
from torchmocap.outputs.reader import Run  # noqa: E402
from torchmocap.viz.bones import bones_for  # noqa: E402
from torchmocap.viz.video import VideoWriter, h264_available  # noqa: E402

__all__ = ["plot_dofs", "animate_skeleton", "skeleton_still", "write_plots", "Mp4Writer"]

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


def _limits(P: np.ndarray, margin_mm: float = 60.0, min_span_mm: float = 400.0) -> tuple[np.ndarray, np.ndarray]:
    """``(lo [3], hi [3])``: per plot axis, the range of every finite point of ``P [..., 3]``
    (plot axes, mm) plus a margin, at least ``min_span_mm`` wide."""
    finite = P[np.isfinite(P).all(-1)]
    if not len(finite):
        return np.full(3, -1000.0), np.full(3, 1000.0)
    lo, hi = finite.min(0) - margin_mm, finite.max(0) + margin_mm
    grow = np.maximum(0.0, min_span_mm - (hi - lo)) / 2
    return lo - grow, hi + grow


_ELEV, _AZIM = 14.0, -62.0  # the 3D view (degrees)


def _screen_aspect(span: np.ndarray) -> float:
    """Width / height on screen of a box of ``span [3]`` (plot axes) in the orthographic view
    ``_ELEV, _AZIM`` (at azimuth -90 the x axis runs across the screen), axis labels included."""
    a, e = np.radians(_AZIM), np.radians(_ELEV)
    w = span[0] * abs(np.sin(a)) + span[1] * abs(np.cos(a))
    h = span[2] * np.cos(e) + (span[0] * abs(np.cos(a)) + span[1] * abs(np.sin(a))) * np.sin(e)
    return float(w / h) * 1.15


def _style_axes(ax, lo: np.ndarray, hi: np.ndarray, fontsize: float = 8) -> None:
    """Limits, equal aspect (one mm is as long on every axis: the box is shaped like the
    data), orthographic view, labelled axes in mm (left camera frame) and 3-4 ticks per axis."""
    for set_lim, a, b in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lo, hi):
        set_lim(a, b)
    ax.set_proj_type("ortho")
    ax.set_box_aspect(tuple(hi - lo), zoom=1.0)
    ax.view_init(elev=_ELEV, azim=_AZIM)
    span = hi - lo
    for axis, label, d in zip((ax.xaxis, ax.yaxis, ax.zaxis), ("x (mm)", "z depth (mm)", "-y up (mm)"), span):
        nbins = int(np.clip(round(4 * d / span.max()), 2, 4))  # a short axis gets fewer ticks
        axis.set_major_locator(MaxNLocator(nbins=nbins, steps=[1, 2, 2.5, 5, 10]))
        axis.set_label_text(label, fontsize=fontsize)
        axis.labelpad = 2
    ax.tick_params(labelsize=fontsize - 1, pad=0)


class _Figure:
    """A 3D axes with fixed limits around all frames and one line per bone."""

    def __init__(self, joints_mm: np.ndarray, joint_names, size_px: int = 480, title: str = ""):
        self.names = list(joint_names)
        self.P = _to_plot(np.asarray(joints_mm, dtype=np.float64))
        self.bones = bones_for(self.names)
        self.fig = plt.figure(figsize=(size_px / 80, size_px / 80), dpi=80)
        self.ax = self.fig.add_subplot(projection="3d")
        self.fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=1.0)
        _style_axes(self.ax, *_limits(self.P), fontsize=8)
        self.lines = [self.ax.plot([], [], [], color=_colour(self.names, a, b), linewidth=2.5)[0] for a, b in self.bones]
        self.dots = self.ax.plot([], [], [], "o", color="k", markersize=3)[0]
        self.text = self.ax.text2D(0.02, 0.95, "", transform=self.ax.transAxes, fontsize=8)
        self.title = title

    def draw(self, i: int, label: str = ""):
        P = self.P[i]
        if not np.isfinite(P).all():  # a frame without an estimate (searching, missing): nothing drawn
            P = np.zeros((0, 3))
            label = f"{label} (no estimate)" if label else "no estimate"
        for line, (a, b) in zip(self.lines, self.bones):
            ends = P[[a, b]] if len(P) else P
            line.set_data_3d(ends[:, 0], ends[:, 1], ends[:, 2])
        self.dots.set_data_3d(P[:, 0], P[:, 1], P[:, 2])
        self.text.set_text(" ".join(t for t in (self.title, label) if t))
        return [*self.lines, self.dots, self.text]


class Mp4Writer(animation.AbstractMovieWriter):
    """A matplotlib movie writer through :class:`torchmocap.viz.video.VideoWriter`: H.264 where
    ``imageio-ffmpeg`` provides it, else OpenCV's ``mp4v`` (with a note)."""

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi)
        self._video = VideoWriter(outfile, self.fps)

    def grab_frame(self, **savefig_kwargs):
        self.fig.canvas.draw()
        rgb = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        self._video.write(np.ascontiguousarray(rgb))

    def finish(self):
        self._video.close()

    @classmethod
    def isAvailable(cls) -> bool:
        """True where MP4 can be written (H.264 through ffmpeg, or OpenCV's mp4v)."""
        if h264_available():
            return True
        with tempfile.TemporaryDirectory() as tmp:
            w = cv2.VideoWriter(str(Path(tmp) / "probe.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (16, 16))
            ok = w.isOpened()
            w.release()
        return ok


def animate_skeleton(joints_mm: np.ndarray, joint_names, path, fps: float = 30.0, time_s=None,
                     size_px: int = 480, title: str = "", step: int = 1, progress=None) -> Path:
    """A 3D stick-figure animation of ``joints_mm [T, K, 3]`` (left camera frame, mm).

    Writes MP4 (H.264, else mp4v) unless ``path`` ends in ``.gif`` or MP4 cannot be written
    here, then GIF (Pillow); returns the path actually written. ``step`` keeps every step-th
    frame (the playback rate is divided accordingly, so the motion keeps its speed).
    ``progress``: optional callable ``(frame_number, total_frames)`` (matplotlib's
    ``progress_callback``).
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
    if path.suffix.lower() != ".gif" and Mp4Writer.isAvailable():
        anim.save(str(path.with_suffix(".mp4")), writer=Mp4Writer(fps=rate), progress_callback=progress)
        path = path.with_suffix(".mp4")
    else:
        path = path.with_suffix(".gif")
        anim.save(str(path), writer=animation.PillowWriter(fps=rate), progress_callback=progress)
    plt.close(f.fig)
    return path


def skeleton_still(joints_mm: np.ndarray, joint_names, path, frames=None, panel_px: int = 320,
                   title: str = "", time_s=None) -> Path:
    """A PNG strip of the stick figure at a few frames (default: 4 spread over the run), one 3D
    panel per frame with the same axes, so a single picture shows the motion.

    Axes: the left camera frame in mm (x right, z depth, -y up), the same limits in every
    panel (all frames' points plus a margin), equal aspect and an orthographic view.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    P = _to_plot(np.asarray(joints_mm, dtype=np.float64))
    T = P.shape[0]
    if frames is None:  # 4 spread over the frames with an estimate (over all frames when none has one)
        estimated = np.isfinite(P).all(axis=(1, 2))
        shown = np.flatnonzero(estimated) if estimated.any() else np.arange(T)
        frames = shown[np.unique(np.linspace(0, len(shown) - 1, min(4, len(shown))).round().astype(int))]
    frames = [int(i) for i in frames]
    names = list(joint_names)
    bones = bones_for(names)
    lo, hi = _limits(P)
    n = len(frames)
    head = 34 if title else 8
    width = panel_px * float(np.clip(_screen_aspect(hi - lo), 0.7, 1.5))  # a panel shaped like the view
    fig = plt.figure(figsize=(width * n / 80, (panel_px + head) / 80), dpi=80)
    ts = np.arange(T) / 30.0 if time_s is None else np.asarray(time_s)
    top = 1.0 - head / (panel_px + head)
    for k, i in enumerate(frames):
        ax = fig.add_axes((k / n, 0.05, 0.94 / n, top - 0.05), projection="3d")  # room for the labels
        for a, b in bones:
            ax.plot([P[i, a, 0], P[i, b, 0]], [P[i, a, 1], P[i, b, 1]], [P[i, a, 2], P[i, b, 2]],
                    color=_colour(names, a, b), linewidth=2.5)
        ax.plot(P[i, :, 0], P[i, :, 1], P[i, :, 2], "o", color="k", markersize=2.5)
        _style_axes(ax, lo, hi, fontsize=8)
        ax.set_title(f"frame {i}, t = {ts[i]:.2f} s", fontsize=9, pad=-12)
    if title:
        fig.suptitle(f"{title}: left camera frame, mm (x right, z depth, -y up); red: left side, green: right side",
                     fontsize=9, x=0.01, y=0.995, ha="left", va="top")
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


def write_plots(run: Run, folder, truth_seq=None, fps: float | None = None, step: int | None = None,
                progress: bool = True) -> list[Path]:
    """DOF plot, stick-figure animation and still of a :class:`torchmocap.outputs.reader.Run` into
    ``folder``: ``dofs.png``, ``skeleton.mp4`` (or ``.gif``), ``skeleton.png`` (the ``plots``
    export, docs/formats.md §5.5). ``truth_seq``: a sequence folder whose
    ``truth/poses.csv`` is drawn dashed. ``progress``: a progress bar (tqdm, stderr) over the
    pictures and the animation's frames.

    Raises:
        ExportError: ``truth_seq`` has no ``truth/poses.csv``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    truth = _truth_on_frames(truth_seq, run.frames, run.dof_names) if truth_seq else None
    confident = np.array([s == "tracking" for s in run.state])
    rate = float(fps) if fps else run.fps
    name = run.folder.name
    T = len(run.frames)
    step = step or max(1, int(np.ceil(T / 300)))  # at most ~300 frames in the animation
    n_anim = len(range(0, T, step))
    with tqdm(total=n_anim + 2, unit="picture", desc=f"plots of {name}", file=sys.stderr, disable=not progress) as bar:
        out = [plot_dofs(run.time_s, run.q, run.dof_names, folder / "dofs.png", truth, confident,
                         f"{name}: DOFs over time" + (" (dashed: truth)" if truth is not None else ""))]
        bar.update(1)
        out.append(animate_skeleton(run.joints_mm, run.joint_names, folder / "skeleton.mp4", rate, run.time_s,
                                    title=name, step=step, progress=lambda i, n: bar.update(1)))
        out.append(skeleton_still(run.joints_mm, run.joint_names, folder / "skeleton.png", title=name,
                                  time_s=run.time_s))
        bar.update(1)
    return out
