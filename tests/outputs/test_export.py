"""Exports of a run folder, each re-read and compared with the run's joints and poses."""
import csv
import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from torchmocap.body import BodyModel, SubjectMeasurements, save_subject
from torchmocap.config import BodyConfig, TrackConfig, save_config
from torchmocap.export import main
from torchmocap.geometry.rotations import continuous_euler, euler_from_matrix, euler_to_matrix
from torchmocap.outputs import W_OUT_CAMERA, ExportError, RunWriter, bvh_joint_map, load_run, read_trc
from torchmocap.synth.bvh import load_bvh

T = 8


@dataclasses.dataclass
class _Result:  # what RunWriter.write reads of a FrameResult
    index: int
    time_s: float
    q: torch.Tensor
    keypoints_mm: torch.Tensor
    confidence: float
    state: str


def make_run(folder, kind="upper17", subject=None, write_subject=True, seed=0, n_frames=T):
    """A run folder as the tracker writes it (``n_frames`` at 25 fps), from a smooth random motion
    within the limits (shoulders swinging past 90 degrees of abduction, the root turning past 180
    degrees)."""
    subject = subject or SubjectMeasurements().scaled(1.08)
    model = BodyModel(subject, kind).to(torch.float64)
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.lower, model.upper
    centre = lo + (hi - lo) * torch.rand(model.D, generator=g, dtype=torch.float64)
    phase = torch.linspace(0, 1, n_frames, dtype=torch.float64)[:, None]
    q = centre + 0.25 * (hi - lo).clamp(max=4.0) * torch.sin(2 * np.pi * phase + torch.rand(model.D, generator=g))
    q[:, :3] = torch.tensor([100.0, 200.0, 2500.0]) + 50 * phase
    q[:, model.dof_names.index("left_shoulder_abd")] = 1.2 + 0.8 * phase[:, 0]  # 69 -> 115 deg
    q = model.clamp(q)
    q[:, model.dof_names.index("root_yaw")] = 2.8 + 0.8 * phase[:, 0]  # crosses +-pi (past the limit)
    kp = model(q).keypoints_mm
    folder.mkdir(parents=True, exist_ok=True)
    save_config(TrackConfig(body=BodyConfig(kind=kind)), folder / "config.yaml")
    if write_subject:
        save_subject(subject, folder / "subject.yaml")
    with RunWriter(folder, model.dof_names, model.keypoint_names) as w:
        for i in range(n_frames):
            w.write(_Result(i, i / 25.0, q[i], kp[i], 0.9, "tracking" if i > 1 else "init"))
    return q.numpy(), kp.numpy(), model


@pytest.mark.parametrize("axes", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_round_trip(axes):
    rng = np.random.default_rng(0)
    ang = rng.uniform(-np.pi, np.pi, (200, 3))
    ang[:, 1] /= 2.05
    ang[:3, 1] = [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9]  # gimbal lock
    R = euler_to_matrix(ang, axes)
    back = euler_from_matrix(R, axes)
    np.testing.assert_allclose(euler_to_matrix(back, axes), R, atol=1e-9)
    np.testing.assert_allclose(back[3:], ang[3:], atol=1e-9)
    # a swing of the middle angle past 90 degrees stays continuous
    b = np.linspace(1.2, 2.0, 9)
    seq = np.stack((0.3 + 0 * b, b, -0.2 + 0 * b), 1)
    np.testing.assert_allclose(continuous_euler(euler_to_matrix(seq, axes), axes), seq, atol=1e-9)


@pytest.mark.parametrize("kind,subject_file", [("upper17", True), ("upper17", False), ("full25", True)])
def test_bvh_reproduces_the_joints(tmp_path, kind, subject_file):
    out = tmp_path / "run"
    q, kp, model = make_run(out, kind, write_subject=subject_file)
    assert main([str(out), "--format", "bvh"]) == 0
    bvh = load_bvh(out / "motion.bvh")
    assert bvh.n_frames == T and bvh.frame_time_s == pytest.approx(1 / 25.0, rel=1e-6)
    assert bvh.joint_names[0] == "pelvis" and bvh.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    P = bvh.global_positions() @ W_OUT_CAMERA.T  # back to the left camera frame (W is its own inverse)
    names = bvh_joint_map(model)
    assert set(names) == set(model.keypoint_names)
    joints = load_run(out).joints_mm
    for k, name in enumerate(model.keypoint_names):
        err = np.abs(P[:, bvh.joint_index(names[name])] - joints[:, k]).max()
        assert err < 1.0, (name, err)
    # the channels are the DOF angles themselves (up to sign), continuous through +-180 degrees
    yaw = bvh.frames[:, bvh.channel_start[0] + 3]
    np.testing.assert_allclose(np.radians(yaw), q[:, model.dof_names.index("root_yaw")], atol=1e-5)
    j = bvh.joint_index("left_shoulder")
    abd = bvh.frames[:, bvh.channel_start[j] + bvh.channels[j].index("Zrotation")]
    np.testing.assert_allclose(np.radians(abd), q[:, model.dof_names.index("left_shoulder_abd")], atol=1e-5)


def test_bvh_units_and_errors(tmp_path, capsys):
    out = tmp_path / "run"
    make_run(out)
    assert main([str(out), "--format", "bvh", "--units", "cm", "--output", str(tmp_path / "cm.bvh")]) == 0
    assert not (out / "motion.bvh").exists()  # --output went elsewhere
    cm = load_bvh(tmp_path / "cm.bvh")
    j = cm.joint_index("left_elbow")
    assert cm.offsets[j][1] == pytest.approx(-SubjectMeasurements().scaled(1.08).upper_arm_length / 10)
    shutil.copy(out / "poses.csv", tmp_path / "poses.bak")
    (out / "poses.csv").write_text("frame,time_s,a,b\n")
    assert main([str(out), "--format", "bvh"]) == 2
    assert "poses.csv: expected the header frame,time_s,<dof names>,confidence,state" in capsys.readouterr().err
    (out / "poses.csv").write_text("frame,time_s,root_tx,confidence,state\n0,0,1,0.5,init\n")
    with pytest.raises(ExportError, match="DOF columns root_tx do not match the body model 'upper17'"):
        load_run(out)
    assert main([str(tmp_path / "none"), "--format", "csv"]) == 2
    assert "none: no such run folder" in capsys.readouterr().err


def test_trc_csv_json_round_trip(tmp_path):
    out = tmp_path / "run"
    _, kp, model = make_run(out)
    for fmt in ("trc", "csv", "json"):
        assert main([str(out), "--format", fmt]) == 0
    names, times, pos, header, frames = read_trc(out / "joints.trc")
    assert names == model.keypoint_names
    assert header["NumFrames"] == str(T) and header["NumMarkers"] == "11" and header["Units"] == "m"
    assert float(header["DataRate"]) == pytest.approx(25.0)
    lines = (out / "joints.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"] and lines[6].split("\t")[0] == "0"
    np.testing.assert_array_equal(frames, np.arange(T))
    np.testing.assert_allclose(times, np.arange(T) / 25.0, atol=1e-6)
    np.testing.assert_allclose(pos * 1000.0 @ W_OUT_CAMERA.T, kp, atol=1e-3)  # metres, Y up in the file
    with open(out / "joints_wide.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == T and rows[2]["state"] == "tracking"
    assert float(rows[3]["right_hand_y_mm"]) == pytest.approx(kp[3, model.keypoint_names.index("right_hand"), 1], abs=2e-3)
    doc = json.loads((out / "joints.json").read_text())
    assert doc["joints"] == model.keypoint_names and doc["units"] == "mm" and len(doc["frames"]) == T
    np.testing.assert_allclose(np.array([f["positions_mm"] for f in doc["frames"]]), kp, atol=2e-3)
