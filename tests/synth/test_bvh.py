"""BVH parser and vectorised FK against hand-computed float64 references."""
import math

import numpy as np
import pytest

from conftest import mocap_dir
from torchmocap.synth.bvh import BvhError, load_bvh, parse_bvh
from torchmocap.synth.mocap_data import PACKAGED_MOCAP

REF_BVH = """HIERARCHY
ROOT root
{
  OFFSET 1.0 2.0 3.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT arm
  {
    OFFSET 10.0 0.0 0.0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT slider
    {
      OFFSET 0.0 5.0 0.0
      CHANNELS 6 Yrotation Xposition Zrotation Yposition Zposition Xrotation
      End Site
      {
        OFFSET 0.0 0.0 2.0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
5 -1 2 30 -20 45 10 80 -35 15 1 25 -2 3 60
-3 4 0.5 170 60 -120 -90 10 100 -45 0.5 -80 7 -1 -10
"""


def Rx(a):
    a = math.radians(a)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def Ry(a):
    a = math.radians(a)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def Rz(a):
    a = math.radians(a)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def reference_positions(row, replace=False):
    """Hand-written FK of REF_BVH for one frame row (float64), channel by channel."""
    px, py, pz, rz0, rx0, ry0, ax, ay, az, sy, sx, sz, spy, spz, sxr = row
    R0 = Rz(rz0) @ Rx(rx0) @ Ry(ry0)
    p0 = np.array([1.0, 2.0, 3.0]) + np.array([px, py, pz])
    R1 = R0 @ (Rx(ax) @ Ry(ay) @ Rz(az))
    p1 = p0 + R0 @ np.array([10.0, 0.0, 0.0])
    # slider: rotation channels in listed order Y, Z, X; position channels X, Y, Z
    t2 = np.array([sx, spy, spz]) + (0 if replace else np.array([0.0, 5.0, 0.0]))
    R2 = R1 @ (Ry(sy) @ Rz(sz) @ Rx(sxr))
    p2 = p1 + R1 @ t2
    p3 = p2 + R2 @ np.array([0.0, 0.0, 2.0])
    return np.stack([p0, p1, p2, p3])


def test_reference_fk_matches_hand_computation():
    m = parse_bvh(REF_BVH)
    assert m.joint_names == ["root", "arm", "slider", "slider_EndSite"]
    assert m.parents == [-1, 0, 1, 2]
    assert m.is_end_site == [False, False, False, True]
    assert m.channels[2] == ("Yrotation", "Xposition", "Zrotation", "Yposition", "Zposition", "Xrotation")
    assert m.frames.shape == (3, 15) and m.frame_time_s == pytest.approx(0.04) and m.fps == pytest.approx(25)
    P = m.global_positions()
    assert P.shape == (3, 4, 3) and P.dtype == np.float64
    for t in range(3):
        np.testing.assert_allclose(P[t], reference_positions(m.frames[t]), atol=1e-10)
    # rest pose: offsets summed
    np.testing.assert_allclose(P[0], [[1, 2, 3], [11, 2, 3], [11, 7, 3], [11, 7, 5]], atol=1e-12)


def test_position_mode_replace_for_non_root_translations():
    m = parse_bvh(REF_BVH, position_mode="replace")
    P = m.global_positions()
    for t in range(3):
        ref = reference_positions(m.frames[t], replace=True)
        # the root has all three position channels, so "replace" drops its offset too
        ref = ref - np.array([1.0, 2.0, 3.0])
        np.testing.assert_allclose(P[t], ref, atol=1e-10)


def test_quarter_turn_by_hand():
    text = ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n"
            "End Site\n{\nOFFSET 1 0 0\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n90 0 0\n0 90 0\n")
    P = parse_bvh(text).global_positions()
    np.testing.assert_allclose(P[0, 1], [0, 1, 0], atol=1e-12)  # z turn: x -> y
    np.testing.assert_allclose(P[1, 1], [0, 0, -1], atol=1e-12)  # y turn: x -> -z


def test_formatting_variants_crlf_tabs_braces_inline():
    text = ("HIERARCHY\r\nROOT Hips {\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 6 Xposition Yposition Zposition "
            "Zrotation Yrotation Xrotation\r\n\tJOINT Chest {\r\n\t\tOFFSET 0 1.5e1 0\r\n"
            "\t\tCHANNELS 3 zrotation xrotation yrotation\r\n\t\tEnd Site { OFFSET 0 10 0 }\r\n\t}\r\n}\r\n"
            "MOTION\r\nFrames:\t2\r\nFrame Time:\t.0083333\r\n1 2 3 0 0 0 0 0 0\r\n"
            "1 2 3 0 0 0 90 0 0\r\n")
    m = parse_bvh(text, source="crlf.bvh")
    assert m.joint_names == ["Hips", "Chest", "Chest_EndSite"]
    assert m.fps == pytest.approx(120.0, rel=1e-4)
    P = m.global_positions()
    np.testing.assert_allclose(P[0, 2], [1, 27, 3], atol=1e-9)
    np.testing.assert_allclose(P[1, 2], [-9, 17, 3], atol=1e-9)  # chest turned 90 deg about z


def test_truncated_motion_keeps_complete_frames():
    text = REF_BVH.replace("Frames: 3", "Frames: 5").rstrip() + "\n1 2 3\n"
    m = parse_bvh(text)
    assert m.n_frames == 3


@pytest.mark.parametrize("bad, msg", [
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\n", "MOTION"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n", "OFFSET"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Wrotation\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n", "channel"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nMOTION\nFrames: 1\nFrame Time: 1\n0\n", "brace"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n",
     "complete frame"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0\n0\n", "frame time"),
])
def test_malformed_files_raise_naming_the_source(bad, msg):
    with pytest.raises(BvhError, match=rf"(?i)bad\.bvh.*{msg}"):
        parse_bvh(bad, source="bad.bvh")


def test_load_bvh_names_missing_file(tmp_path):
    with pytest.raises(BvhError, match="nope.bvh"):
        load_bvh(tmp_path / "nope.bvh")


def naive_fk_frame(m, row):
    """Recursive per-frame FK with plain 4x4 matrices (independent of the vectorised code)."""
    out = {}
    starts = np.cumsum([0] + [len(c) for c in m.channels])
    for j in range(m.n_joints):
        M = np.eye(4)
        M[:3, 3] = m.offsets[j]
        vals = row[starts[j]:starts[j + 1]]
        rot = np.eye(3)
        for c, v in zip(m.channels[j], vals):
            if c.endswith("position"):
                M[:3, 3][["X", "Y", "Z"].index(c[0])] += v
            else:
                rot = rot @ {"X": Rx, "Y": Ry, "Z": Rz}[c[0]](v)
        M[:3, :3] = rot
        out[j] = M if m.parents[j] < 0 else out[m.parents[j]] @ M
    return np.stack([out[j][:3, 3] for j in range(m.n_joints)])


def test_vectorised_fk_equals_naive_fk_on_a_real_file():
    d = mocap_dir()
    for name in ("cmu_002_03.bvh", "cmu_131_01_native31.bvh", "cmu_61_01_salsa_follow.bvh"):
        path = d / name if (d / name).is_file() else PACKAGED_MOCAP / name  # one file of each family
        m = load_bvh(path)
        idx = np.linspace(0, m.n_frames - 1, 4).astype(int)
        P = m.select_frames(idx).global_positions()
        for k, t in enumerate(idx):
            np.testing.assert_allclose(P[k], naive_fk_frame(m, m.frames[t]), atol=1e-8)
