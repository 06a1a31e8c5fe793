"""Pictures of a run: the DOF plot (with truth), the stick-figure animation (MP4 and GIF)."""
import csv
import sys
from pathlib import Path

import cv2
import imageio_ffmpeg
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from torchmocap.export import main
from torchmocap.outputs import load_run
from torchmocap.viz.bones import bones_for
from torchmocap.viz.plots import _limits, _style_axes, _to_plot, animate_skeleton, plot_dofs, skeleton_still

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "outputs"))
from test_export import T, make_run  # noqa: E402


def test_dof_plot_with_truth(tmp_path):
    t = np.linspace(0, 1, 20)
    q = np.stack([np.sin(t), 100 * t], 1)
    path = plot_dofs(t, q, ["left_elbow", "root_tx"], tmp_path / "d.png", truth_q=q + 0.1,
                     confident=t > 0.2, title="x")
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 400
    assert path.stat().st_size < 300_000


def test_skeleton_animation_mp4_and_gif(tmp_path):
    names = ["pelvis", "neck", "head", "left_shoulder", "left_elbow"]
    assert bones_for(names) == [(0, 1), (1, 2), (1, 3), (3, 4)]
    P = np.zeros((6, 5, 3))
    P[:, :, 2] = 2500.0
    P[:, 1, 1] = -480.0
    P[:, 2, 1] = -700.0
    P[:, 3] = [180.0, -480.0, 2500.0]
    P[:, 4] = np.stack([180 + 100 * np.sin(np.arange(6)), -180 + 0 * np.arange(6), 2500 + 0 * np.arange(6)], 1)
    calls = []
    mp4 = animate_skeleton(P, names, tmp_path / "s.mp4", fps=10, size_px=160, progress=lambda i, n: calls.append(n))
    assert mp4.suffix == ".mp4" and calls == [6] * 6
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    cap.release()
    meta = next(imageio_ffmpeg.read_frames(str(mp4)))
    assert meta["codec"].startswith("h264") and meta["pix_fmt"].startswith("yuv420p")  # browsers play it
    gif = animate_skeleton(P, names, tmp_path / "s.gif", fps=10, size_px=160, step=2)
    with Image.open(gif) as im:
        assert im.n_frames == 3


def test_export_plots_cli(tmp_path):
    out = tmp_path / "run"
    q, _, model = make_run(out)
    seq = tmp_path / "seq"
    (seq / "truth").mkdir(parents=True)
    with open(seq / "truth" / "poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", *model.dof_names])
        for i in range(T):
            w.writerow([i, *(q[i] + 0.05)])
    assert main([str(out), "--format", "plots", "--truth", str(seq)]) == 0
    names = sorted(p.name for p in (out / "plots").iterdir())
    assert names == ["dofs.png", "skeleton.mp4", "skeleton.png"]
    for n in ("dofs.png", "skeleton.png"):
        assert cv2.imread(str(out / "plots" / n)) is not None
    assert main([str(out), "--format", "plots", "--truth", str(tmp_path / "nope")]) == 2
    assert load_run(out).fps == 25.0


def _walker(T=20):
    """A stick figure (the 11 key points' names) walking 600 mm towards the camera, left arm swinging."""
    names = ["pelvis", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "left_hand", "right_shoulder",
             "right_elbow", "right_wrist", "right_hand"]
    base = np.array([[0, 0, 0], [0, -500, 0], [0, -700, 0], [180, -480, 0], [200, -200, 0], [210, 50, 0],
                     [215, 120, 0], [-180, -480, 0], [-200, -200, 0], [-210, 50, 0], [-215, 120, 0]], float)
    P = np.repeat(base[None], T, 0)
    P[..., 2] += np.linspace(3000, 2400, T)[:, None]
    P[:, 4:7, 2] -= 250 * np.sin(np.linspace(0, np.pi, T))[:, None] * np.array([0.5, 1.0, 1.1])
    return P, names


def test_skeleton_still_fills_its_box_with_labelled_equal_axes(tmp_path):
    P, names = _walker()
    path = skeleton_still(P, names, tmp_path / "s.png", title="walk")
    img = np.asarray(Image.open(path).convert("L"))
    assert img.shape[0] == 320 + 34 and 0.7 * 4 * 320 <= img.shape[1] <= 1.5 * 4 * 320
    dark = img < 200
    cols, rows = np.nonzero(dark.any(0))[0], np.nonzero(dark.any(1))[0]
    assert cols.max() - cols.min() > 0.9 * img.shape[1] and rows.max() - rows.min() > 0.85 * img.shape[0]
    rgb = np.asarray(Image.open(path).convert("RGB")).astype(int)
    bones = (rgb.max(-1) - rgb.min(-1)) > 80  # the red, green and blue bone lines
    w = img.shape[1] // 4
    for k in range(4):  # the 820 mm tall figure spans > 42 % of the picture's height (before: 34-37 %)
        r = np.nonzero(bones[:, k * w:(k + 1) * w].any(1))[0]
        assert r.max() - r.min() > 0.42 * img.shape[0]
        c = np.nonzero(dark[34:, k * w:(k + 1) * w].any(0))[0]
        assert c.max() - c.min() > 0.75 * w  # axes and labels across the panel
    # the axes: every point inside the limits, one mm as long on each axis, labels in mm, few ticks
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    lo, hi = _limits(_to_plot(P))
    _style_axes(ax, lo, hi)
    Q = _to_plot(P).reshape(-1, 3)
    for (a, b), q in zip((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()), Q.T):
        assert a < q.min() and q.max() < b
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    box = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(box / box[0], spans / spans[0], rtol=1e-6)  # equal aspect
    assert [ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()] == ["x (mm)", "z depth (mm)", "-y up (mm)"]
    fig.canvas.draw()
    for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim()), (ax.zaxis, ax.get_zlim())):
        ticks = [t for t in axis.get_majorticklocs() if lim[0] <= t <= lim[1]]
        assert 2 <= len(ticks) <= 5
    plt.close(fig)
