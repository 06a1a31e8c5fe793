"""Pictures of a run: the DOF plot (with truth), the stick-figure animation (MP4 and GIF)."""
import csv
import sys
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from torchmocap.export import main
from torchmocap.outputs import load_run
from torchmocap.viz.bones import bones_for
from torchmocap.viz.plots import animate_skeleton, plot_dofs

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
    mp4 = animate_skeleton(P, names, tmp_path / "s.mp4", fps=10, size_px=160)
    assert mp4.suffix == ".mp4"  # OpenCV writes MP4 here (no ffmpeg needed)
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    cap.release()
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
