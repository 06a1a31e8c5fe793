"""TRC, C3D and BVH exports read back by other readers than ours: a column-splitting TRC reader
written here (as Pose2Sim's tools read TRC), the trc-data-reader package, the c3d and ezc3d
packages, bvhio and pybvh; every value compared with the run's joints.csv read here with csv.
(ezc3d, bvhio and trc-data-reader are dev dependencies: missing, this module fails, never skips.)"""
import csv
import sys
from pathlib import Path

import bvhio
import c3d
import ezc3d
import numpy as np
import pybvh
import pytest
import trc  # the trc-data-reader package

from torchmocap.export import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_export import T, make_run  # noqa: E402

W = np.diag([1.0, -1.0, -1.0])  # the Y-up export frame: (x, -y, -z) of the left camera frame
FRAMES = [5, 6, 7, 8, 11, 12, 13, 14]  # starts at 5, frames 9 and 10 missing
FPS = 25.0


def renumber(folder: Path, frames=FRAMES, drop=()):
    """Give the run's rows the frame numbers ``frames`` (time_s = frame / 25) and remove the
    joints.csv rows ``drop`` [(row index, joint name)]: a run that starts late, with a gap and a
    missing key point."""
    new = dict(zip(range(T), frames))
    for name in ("poses.csv", "joints.csv"):
        with open(folder / name, newline="") as fh:
            rows = list(csv.DictReader(fh))
            fields = list(rows[0])
        out = []
        for r in rows:
            i = int(r["frame"])
            if name == "joints.csv" and (i, r["joint"]) in drop:
                continue
            r["frame"] = str(new[i])
            if "time_s" in r:
                r["time_s"] = f"{new[i] / FPS:.6f}"
            out.append(r)
        with open(folder / name, "w", newline="") as fh:
            w = csv.DictWriter(fh, fields)
            w.writeheader()
            w.writerows(out)


def joints_csv(folder: Path, names):
    """{frame: [K, 3]} of joints.csv (mm, left camera frame; NaN where a row is missing)."""
    out = {}
    with open(folder / "joints.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            p = out.setdefault(int(r["frame"]), np.full((len(names), 3), np.nan))
            p[names.index(r["joint"])] = [float(r["x_mm"]), float(r["y_mm"]), float(r["z_mm"])]
    return out


def exported(tmp_path: Path, fmt: str, kind="upper17", drop=(), frames=FRAMES):
    """A run (renumbered to ``frames``, key points ``drop`` removed) exported as ``fmt`` to its
    default file: (run folder, key point names, joints.csv as {frame: [K, 3]})."""
    out = tmp_path / "run"
    _, _, model = make_run(out, kind)
    renumber(out, frames, drop)
    assert main([str(out), "--format", fmt]) == 0
    return out, model.keypoint_names, joints_csv(out, model.keypoint_names)


def split_trc(path: Path):
    """Read a TRC as Pose2Sim's utilities do: split every line by tabs; the marker names at the
    columns 2, 5, 8, ... of line 4."""
    lines = path.read_text().splitlines()
    cols = [ln.split("\t") for ln in lines]
    header = dict(zip(cols[1], cols[2]))
    names = cols[3][2::3]
    data = [c for c in cols[6:] if any(c)]
    return cols, header, names, data


def test_trc_read_by_a_column_splitting_reader(tmp_path):
    out, names, truth = exported(tmp_path, "trc", drop=[(3, "left_hand")])
    cols, header, markers, data = split_trc(out / "joints.trc")
    assert cols[0][:3] == ["PathFileType", "4", "(X/Y/Z)"]
    assert markers[:len(names)] == names and len([m for m in markers if m]) == 11
    assert all(c == "" for k in range(11) for c in cols[3][3 + 3 * k:5 + 3 * k])  # two empty columns each
    assert len(cols[3]) == 2 + 3 * 11 + 1 and cols[4][2:5] == ["X1", "Y1", "Z1"] and cols[4][-2] == "Z11"
    assert header == {"DataRate": "25", "CameraRate": "25", "NumFrames": str(T), "NumMarkers": "11", "Units": "m",
                      "OrigDataRate": "25", "OrigDataStartFrame": "5", "OrigNumFrames": "10"}
    assert [int(r[0]) for r in data] == FRAMES  # Frame# = the frame numbers of joints.csv
    np.testing.assert_allclose([float(r[1]) for r in data], np.array(FRAMES) / FPS, atol=1e-6)
    for r in data:
        assert len(r) == 2 + 33  # a missing marker keeps its three (empty) columns
        got = np.array([float(v) if v else np.nan for v in r[2:]]).reshape(11, 3)
        np.testing.assert_allclose(got, truth[int(r[0])] @ W.T / 1000.0, atol=6e-7)  # metres, 6 decimals
    assert data[3][2 + 3 * names.index("left_hand"):5 + 3 * names.index("left_hand")] == ["", "", ""]


def test_trc_read_by_trc_data_reader_in_mm_and_m(tmp_path):
    out = tmp_path / "run"
    _, _, model = make_run(out)
    renumber(out)
    truth = joints_csv(out, model.keypoint_names)
    for units, scale in (("m", 1e-3), ("mm", 1.0)):
        path = tmp_path / f"{units}.trc"
        assert main([str(out), "--format", "trc", "--units", units, "--output", str(path)]) == 0
        data = trc.TRCData()
        data.load(str(path))
        assert data["Markers"] == model.keypoint_names and data["NumMarkers"] == 11 and data["Units"] == units
        assert data["NumFrames"] == T and data["DataRate"] == pytest.approx(FPS)
        assert data["Frame#"] == FRAMES
        for k, name in enumerate(model.keypoint_names):
            got = np.array(data[name])
            want = np.array([truth[f][k] for f in FRAMES]) @ W.T * scale
            np.testing.assert_allclose(got, want, atol=6e-7 if units == "m" else 6e-4)


@pytest.mark.filterwarnings("ignore:No analog data found")
def test_c3d_read_back_by_c3d_and_ezc3d(tmp_path):
    out, names, truth = exported(tmp_path, "c3d", drop=[(2, "head")])
    path = out / "joints.c3d"
    # ezc3d (C++): points [4, K, n] in the file's units, NaN where invalid
    e = ezc3d.c3d(str(path))
    point = e["parameters"]["POINT"]
    assert [s.strip() for s in point["LABELS"]["value"]] == names
    assert point["RATE"]["value"][0] == pytest.approx(FPS) and point["UNITS"]["value"] == ["mm"]
    assert point["SCALE"]["value"][0] < 0  # float32 storage
    assert e["header"]["points"]["first_frame"] == 5 and e["header"]["points"]["last_frame"] == 14
    pts = e["data"]["points"]
    assert pts.shape == (4, 11, 10)
    worst = 0.0
    for n in range(10):
        frame = 5 + n
        if frame not in truth:  # frames 9, 10: no estimate
            assert np.isnan(pts[:3, :, n]).all()
            continue
        want = truth[frame] @ W.T
        got = pts[:3, :, n].T
        assert np.array_equal(np.isnan(got), np.isnan(want))
        worst = max(worst, float(np.nanmax(np.abs(got - want))))
    assert worst < 0.01  # mm (float32 at 2.5 m: 2.4e-4)
    assert np.isnan(pts[:3, names.index("head"), 2]).all()
    # c3d (pure Python): the same frames, numbered from 1 in the file (frame 5 of the run is 6)
    with open(path, "rb") as fh:
        reader = c3d.Reader(fh)
        assert [s.strip() for s in reader.point_labels] == names
        assert reader.point_rate == pytest.approx(FPS) and reader.first_frame == 6 and reader.last_frame == 15
        seen = []
        for i, points, _ in reader.read_frames():
            frame = i - 1
            seen.append(frame)
            valid = points[:, 3] >= 0
            if frame not in truth:
                assert not valid.any()
                continue
            want = truth[frame] @ W.T
            assert np.array_equal(valid, np.isfinite(want).all(1))
            np.testing.assert_allclose(points[valid, :3], want[valid], atol=0.01)
    assert seen == list(range(5, 15))


def test_c3d_in_metres(tmp_path):
    out = tmp_path / "run"
    _, kp, _ = make_run(out)
    assert main([str(out), "--format", "c3d", "--units", "m", "--output", str(tmp_path / "m.c3d")]) == 0
    e = ezc3d.c3d(str(tmp_path / "m.c3d"))
    assert e["parameters"]["POINT"]["UNITS"]["value"] == ["m"]
    got = np.moveaxis(e["data"]["points"][:3], 0, -1).transpose(1, 0, 2)  # [T, K, 3]
    np.testing.assert_allclose(got, np.round(kp, 3) @ W.T / 1000.0, atol=1e-5 / 1000 + 5e-7)


@pytest.mark.parametrize("kind", ["upper17", "full25"])
def test_bvh_read_by_bvhio_and_pybvh(tmp_path, kind):
    out, names, truth = exported(tmp_path, "bvh", kind, frames=range(T))
    path = out / "motion.bvh"
    want = np.stack([truth[f] for f in range(T)]) @ W.T  # [T, K, 3] export frame
    # bvhio: its joint hierarchy (End Sites are not joints there): the joints at key points
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout()]
    at_keypoint = [j for j in joints if j.Name in names]
    assert len(joints) == (8 if kind == "upper17" else 12) and len(at_keypoint) == len(joints)
    for f in range(T):
        root.loadPose(f)
        for j in at_keypoint:
            got = np.array(j.PositionWorld.to_list())
            np.testing.assert_allclose(got, want[f, names.index(j.Name)], atol=0.01)  # float32 inside bvhio
    # pybvh: every node, End Sites included (head, hands, ankles)
    b = pybvh.read_bvh_file(path)
    P = b.node_positions()  # [T, nodes, 3]
    node_of = {n.name: i for i, n in enumerate(b.nodes)}
    for n in b.nodes:
        if n.is_end_site():
            assert n.name.startswith("EndSite")
    for k, name in enumerate(names):
        node = node_of.get(name)
        if node is None:  # an End Site: the key point at the tip of its parent joint
            parent = {"head": "neck", "left_hand": "left_wrist", "right_hand": "right_wrist",
                      "left_ankle": "left_knee", "right_ankle": "right_knee"}[name]
            node = node_of["EndSite" + parent]
        np.testing.assert_allclose(P[:, node], want[:, k], atol=0.01)
    assert b.frame_time == pytest.approx(1 / FPS)
