"""``python -m torchmocap.export`` options: ``--smooth`` in every format, the subject's fallback
order, and the errors of options and of ``--truth``."""
import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from torchmocap.body import SubjectMeasurements, save_subject
from torchmocap.export import main
from torchmocap.outputs import W_OUT_CAMERA, load_run, read_trc
from torchmocap.synth.bvh import load_bvh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_export import make_run  # noqa: E402

N, FPS, WOBBLE_HZ, WOBBLE_MM, CUTOFF = 100, 25.0, 11.0, 5.0, 4.0


def wobble(folder: Path):
    """Add a WOBBLE_MM sine at WOBBLE_HZ to every x of joints.csv (tracker jitter); returns it [T]."""
    with open(folder / "joints.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["x_mm"] = f"{float(r['x_mm']) + WOBBLE_MM * np.sin(2 * np.pi * WOBBLE_HZ * int(r['frame']) / FPS):.3f}"
    with open(folder / "joints.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return WOBBLE_MM * np.sin(2 * np.pi * WOBBLE_HZ * np.arange(N) / FPS)


@pytest.mark.filterwarnings("ignore:.*the body model with the subject")  # the wobble is not in the DOFs
def test_smoothing_in_every_format(tmp_path, monkeypatch):
    out = tmp_path / "run"
    _, kp, model = make_run(out, n_frames=N)
    noise = wobble(out)
    smooth = ["--smooth", "butterworth", "--cutoff", str(CUTOFF)]
    for fmt in ("csv", "json", "trc", "c3d", "bvh"):
        assert main([str(out), "--format", fmt, *smooth]) == 0
    # analytic gain of the zero-phase order-4 filter at 11 Hz: 1 / (1 + (tan(pi 11/25) / tan(pi 4/25))^4)
    gain = 1 / (1 + (np.tan(np.pi * WOBBLE_HZ / FPS) / np.tan(np.pi * CUTOFF / FPS)) ** 4)
    assert gain < 1e-3
    with open(out / "joints_wide.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    names = model.keypoint_names
    got = np.array([[[float(r[f"{n}_{a}_mm"]) for a in "xyz"] for n in names] for r in rows])
    mid = slice(10, -10)
    t = np.arange(N)[mid] / FPS
    A = np.stack([np.sin(2 * np.pi * WOBBLE_HZ * t), np.cos(2 * np.pi * WOBBLE_HZ * t)], 1)
    coef, *_ = np.linalg.lstsq(A, (got - kp)[mid, :, 0], rcond=None)  # the 11 Hz part of every x
    assert np.hypot(*coef).max() < 0.05  # 5 mm -> < 0.05 mm: the wobble is gone
    assert np.abs(got[mid] - kp[mid]).max() < 3.0  # the motion kept (its kinks at the limits rounded)
    raw = load_run(out).joints_mm
    np.testing.assert_allclose(raw[..., 0] - kp[..., 0], noise[:, None].repeat(len(kp[0]), 1), atol=2e-3)
    doc = json.loads((out / "joints.json").read_text())
    np.testing.assert_allclose(np.array([f["positions_mm"] for f in doc["frames"]]), got, atol=2e-3)
    _, _, pos, _, _ = read_trc(out / "joints.trc")
    np.testing.assert_allclose(pos * 1000 @ W_OUT_CAMERA.T, got, atol=2e-3)
    import ezc3d

    pts = ezc3d.c3d(str(out / "joints.c3d"))["data"]["points"][:3]  # [3, K, T]
    np.testing.assert_allclose(np.transpose(pts, (2, 1, 0)) @ W_OUT_CAMERA.T, got, atol=2e-3)
    # BVH: the joint angles smoothed (they carry no wobble here): positions stay on the motion
    bvh = load_bvh(out / "motion.bvh")
    P = bvh.global_positions() @ W_OUT_CAMERA.T
    j = bvh.joint_index("left_elbow")
    assert np.abs(P[mid, j] - kp[mid, names.index("left_elbow")]).max() < 3.0
    assert main([str(out), "--format", "bvh", "--output", str(tmp_path / "raw.bvh")]) == 0
    raw_P = load_bvh(tmp_path / "raw.bvh").global_positions() @ W_OUT_CAMERA.T
    assert np.abs(P - raw_P).max() > 0.5  # the smoothed angles differ (the kinks rounded)
    # plots get the smoothed run
    import torchmocap.viz.plots as plots

    seen = {}
    monkeypatch.setattr(plots, "write_plots", lambda run, folder, **kw: seen.setdefault("run", run) and [])
    assert main([str(out), "--format", "plots", *smooth]) == 0
    np.testing.assert_allclose(seen["run"].joints_mm, got, atol=2e-3)


def test_smoothing_leaves_frames_without_estimate(tmp_path, capsys):
    out = tmp_path / "run"
    make_run(out, n_frames=N)
    with open(out / "poses.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    for r in rows[41:51]:  # frames 40..49
        r[-1] = "missing"
    with open(out / "poses.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    assert main([str(out), "--format", "csv", "--smooth", "butterworth", "--cutoff", "3"]) == 0
    assert "10 frames without an estimate left as they are" in capsys.readouterr().out
    raw = load_run(out).joints_mm
    with open(out / "joints_wide.csv", newline="") as fh:
        got = np.array([[float(v) for v in list(r.values())[4:]] for r in csv.DictReader(fh)])
    np.testing.assert_allclose(got[40:50], raw[40:50].reshape(10, -1), atol=1e-3)
    assert np.abs(got[:40] - raw[:40].reshape(40, -1)).max() > 0.01  # the rest is filtered


def test_subject_fallback_order(tmp_path, capsys):
    out = tmp_path / "run"
    make_run(out, subject=SubjectMeasurements().scaled(1.08))  # writes OUT/subject.yaml
    seq = tmp_path / "seq"
    seq.mkdir()
    save_subject(SubjectMeasurements().scaled(0.9), seq / "subject.yaml")
    (out / "summary.json").write_text(json.dumps({"sequence": str(seq)}))
    given = tmp_path / "given.yaml"
    save_subject(SubjectMeasurements().scaled(1.2), given)
    arm = SubjectMeasurements().upper_arm_length

    run = load_run(out, given)
    assert run.subject.upper_arm_length == pytest.approx(1.2 * arm) and "(--subject)" in run.subject_source
    run = load_run(out)
    assert run.subject.upper_arm_length == pytest.approx(1.08 * arm) and "(the run's own)" in run.subject_source
    (out / "subject.yaml").unlink()
    run = load_run(out)
    assert run.subject.upper_arm_length == pytest.approx(0.9 * arm)
    assert str(seq / "subject.yaml") in run.subject_source and "summary.json" in run.subject_source
    (seq / "subject.yaml").unlink()
    run = load_run(out)
    assert run.subject.upper_arm_length == pytest.approx(1.08 * arm, abs=0.01)  # measured from joints.csv
    assert run.subject_source.startswith("bone lengths measured from joints.csv")
    assert main([str(out), "--format", "csv"]) == 0
    assert "subject: bone lengths measured from joints.csv" in capsys.readouterr().out
    assert main([str(out), "--format", "csv", "--subject", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: subject file not found (--subject)" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["--format", "csv", "--units", "m"], "--units applies to bvh, trc, c3d; csv is always mm"),
    (["--format", "csv", "--smooth", "butterworth"], "--smooth butterworth needs --cutoff"),
    (["--format", "csv", "--cutoff", "5"], "--cutoff needs --smooth butterworth"),
    (["--format", "csv", "--smooth", "butterworth", "--cutoff", "12.5"], "below half the frame rate (12.5 Hz"),
    (["--format", "csv", "--smooth", "butterworth", "--cutoff", "5", "--order", "3"], "--order 3: must be an even"),
    (["--format", "trc", "--truth", "x"], "--truth applies to --format plots only"),
])
def test_option_errors(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    make_run(out)
    assert main([str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]


def test_argparse_number_types(tmp_path, capsys):
    for bad in (["--cutoff", "-3"], ["--fps", "0"], ["--order", "0"]):
        with pytest.raises(SystemExit) as exc:
            main([str(tmp_path), "--format", "csv", *bad])
        assert exc.value.code == 2 and "expected" in capsys.readouterr().err


def test_plots_truth_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    make_run(out)
    seq = tmp_path / "seq"
    seq.mkdir()  # a sequence without truth/
    assert main([str(out), "--format", "plots", "--truth", str(seq)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {seq / 'truth' / 'poses.csv'}: no truth poses (SEQ/truth/poses.csv)"
    (seq / "truth").mkdir()
    (seq / "truth" / "poses.csv").write_text("")
    assert main([str(out), "--format", "plots", "--truth", str(seq)]) == 2
    assert "poses.csv: expected the header frame,[time_s,]<dof names>" in capsys.readouterr().err
    (seq / "truth" / "poses.csv").write_text("frame,root_tx\n0,abc\n")
    assert main([str(out), "--format", "plots", "--truth", str(seq)]) == 2
    assert "poses.csv: line 2 is not a number" in capsys.readouterr().err
    assert not (out / "plots").exists()  # nothing written before the check


@pytest.mark.parametrize("fps,n", [(30.0, 5), (25.0, 8), (30000 / 1001, 300), (59.94, 40)])
def test_frame_rate_from_the_times(tmp_path, fps, n):
    out = tmp_path / "run"
    make_run(out, n_frames=n)
    with open(out / "poses.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:]:
        r[1] = f"{int(r[0]) / fps:.6f}"  # as the tracker writes time_s: 1 us
    with open(out / "poses.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    got = load_run(out).fps
    assert got == pytest.approx(fps, rel=1e-6)
    if fps in (30.0, 25.0, 59.94):
        assert got == fps  # the round number, not 30.00007
