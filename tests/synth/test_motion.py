"""Motions: BVH family mappings, stage -> camera placement, retargeting IK, procedural motions."""
import math

import numpy as np
import pytest
import torch

from conftest import mocap_dir
from torchmocap.body import BodyModel, SubjectMeasurements
from torchmocap.synth import procedural as proc
from torchmocap.synth.bvh import load_bvh, parse_bvh
from torchmocap.synth.mocap_data import PACKAGED_MOCAP, find_clip
from torchmocap.synth.motion import (FAMILIES, JOINT_NAMES, Motion, RetargetError, detect_family,
                                     fit_body_model, horizontal_travel_mm, initial_guess, list_procedural,
                                     load_motion, map_bvh, procedural_motion, remove_travel,
                                     resample_keypoints, stage_to_camera, subject_from_keypoints)


@pytest.fixture(scope="module")
def mocap():
    return mocap_dir()


@pytest.fixture(scope="module")
def mapped(mocap):
    return {p.name: map_bvh(load_bvh(p)) for p in sorted(mocap.glob("*.bvh"))}


def _expected_family(name: str) -> str:
    if "native31" in name:
        return "cmu31_native"
    if "salsa" in name:
        return "daz"
    return "iclone_cc"


def _median_len(s, a, b):
    return float(np.median(np.linalg.norm(s.keypoints_mm[:, s.index(a)] - s.keypoints_mm[:, s.index(b)], axis=-1)))


# ------------------------------------------------------------------------------------ mapping
def test_every_bvh_maps_with_plausible_bones(mapped):
    assert mapped, "no BVH files"
    for name, s in mapped.items():
        assert s.family == _expected_family(name), name
        assert s.keypoints_mm.shape[1:] == (17, 3) and np.isfinite(s.keypoints_mm).all()
        assert 1300 <= s.stature_mm <= 2100, (name, s.stature_mm)
        for side in ("left", "right"):
            assert 200 <= _median_len(s, f"{side}_shoulder", f"{side}_elbow") <= 400, name
            assert 170 <= _median_len(s, f"{side}_elbow", f"{side}_wrist") <= 350, name
            assert 20 <= _median_len(s, f"{side}_wrist", f"{side}_hand") <= 120, name
            assert 300 <= _median_len(s, f"{side}_hip", f"{side}_knee") <= 550, name
        assert 220 <= _median_len(s, "left_shoulder", "right_shoulder") <= 450, name
        assert 350 <= _median_len(s, "pelvis", "neck") <= 600, name
        assert 120 <= _median_len(s, "neck", "head") <= 300, name
        z = np.median(s.keypoints_mm[..., 2], axis=0)
        assert z[s.index("head")] > z[s.index("neck")] > z[s.index("pelvis")] > z[s.index("left_knee")] > 0, name
        # stage axes: the subject starts facing +x; the face direction (eyes / head joint axis,
        # not used to define the stage) agrees, and the left shoulder is on +y
        n0 = max(1, int(0.5 * s.fps))
        assert s.face_forward[:n0, 0].mean() > 0.3, name
        assert (s.keypoints_mm[:n0, s.index("left_shoulder"), 1] > s.keypoints_mm[:n0, s.index("right_shoulder"), 1]).all()


def test_daz_lead_in_is_dropped(mapped):
    for name, s in mapped.items():
        if "salsa" in name:
            assert s.start_frame == 3


def _classic_cmu_bvh() -> str:
    """A T-pose in the classic CMU 31-joint naming (ASF units, Y up, facing +z)."""
    def j(name, off, kids="", ch="CHANNELS 3 Zrotation Yrotation Xrotation", end=None):
        e = f"End Site {{ OFFSET {end[0]} {end[1]} {end[2]} }}" if end else ""
        return f"JOINT {name} {{ OFFSET {off[0]} {off[1]} {off[2]} {ch} {kids} {e} }}\n"

    def leg(s, x):
        return j(f"{s[0]}HipJoint", (0, 0, 0), j(f"{s}UpLeg", (x, -1, 0), j(f"{s}Leg", (0, -7.5, 0),
                 j(f"{s}Foot", (0, -7.3, 0), j(f"{s}ToeBase", (0, -0.5, 2), end=(0, 0, 1))))))

    def arm(s, x):
        return j(f"{s}Shoulder", (0.5 * x, 1.6, 0), j(f"{s}Arm", (3.0 * x, 0, 0), j(f"{s}ForeArm", (5.3 * x, 0, 0),
                 j(f"{s}Hand", (4.5 * x, 0, 0), j(f"{s}FingerBase", (0.7 * x, 0, 0),
                   j(f"{s}HandIndex1", (0.6 * x, 0, 0), end=(0.5 * x, 0, 0)))))))

    spine = j("LowerBack", (0, 0, 0), j("Spine", (0, 2.2, 0), j("Spine1", (0, 2.2, 0),
              j("Neck", (0, 1.8, 0), j("Neck1", (0, 1.0, 0), j("Head", (0, 1.0, 0), end=(0, 3.0, 0))))
              + arm("Left", 1) + arm("Right", -1))))
    hier = ("HIERARCHY\nROOT Hips {\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Yrotation Xrotation\n" + leg("Left", 1.7) + leg("Right", -1.7) + spine + "}\n")
    n_ch = 6 + 3 * (hier.count("JOINT"))
    row = ["0"] * n_ch
    row[1] = "17.5"
    rows = "\n".join([" ".join(row)] * 40)
    return hier + f"MOTION\nFrames: 40\nFrame Time: 0.0333333\n{rows}\n"


def test_classic_cmu31_family_maps_a_t_pose():
    m = parse_bvh(_classic_cmu_bvh(), source="classic.bvh")
    assert detect_family(m).name == "cmu31"
    s = map_bvh(m)
    u = 25.4 / 0.45
    assert _median_len(s, "left_shoulder", "left_elbow") == pytest.approx(5.3 * u, rel=1e-9)
    assert _median_len(s, "left_shoulder", "right_shoulder") == pytest.approx(6.0 * u + 1.0 * u, rel=1e-9)
    # T-pose: left arm along +y (the subject's left), head straight above the neck
    k = s.keypoints_mm[0]
    assert k[s.index("left_wrist"), 1] > k[s.index("left_elbow"), 1] > k[s.index("left_shoulder"), 1] > 0
    np.testing.assert_allclose(k[s.index("head"), :2], k[s.index("neck"), :2], atol=1e-9)
    assert s.face_forward[0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)


def test_stature_is_measured_against_the_feet_not_the_floor():
    """A clip that leaves the floor (a jump in its last 15 of 40 frames) keeps the standing
    stature: the head top is measured above the feet of the same frame."""
    standing = parse_bvh(_classic_cmu_bvh(), source="standing.bvh")
    jumping = parse_bvh(_classic_cmu_bvh(), source="jump.bvh")
    jumping.frames[25:, 1] += 8.0  # root 8 units (450 mm) higher: in the air
    s, j = map_bvh(standing), map_bvh(jumping)
    u = 25.4 / 0.45
    assert s.stature_mm == pytest.approx((0.5 + 7.5 + 7.3 + 1 + 2.2 + 2.2 + 1.8 + 1 + 1 + 3) * u, rel=1e-9)
    assert j.stature_mm == pytest.approx(s.stature_mm, rel=1e-12)
    assert j.keypoints_mm[30, j.index("head"), 2] - s.keypoints_mm[30, s.index("head"), 2] == pytest.approx(8 * u)


def test_unknown_skeleton_raises_naming_the_file():
    text = ("HIERARCHY\nROOT Body {\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n"
            "End Site { OFFSET 0 1 0 }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n")
    with pytest.raises(RetargetError, match="weird.bvh.*no known skeleton family"):
        map_bvh(parse_bvh(text, source="weird.bvh"))
    assert set(FAMILIES) == {"iclone_cc", "daz", "cmu31", "cmu31_native"}


def test_stage_to_camera_faces_the_camera():
    kp = np.zeros((1, 3, 3))
    kp[0, 0] = [0, 0, 1000]     # pelvis
    kp[0, 1] = [100, 200, 1000]  # forward 100, left 200
    kp[0, 2] = [0, 0, 1700]     # head
    cam, T = stage_to_camera(kp, distance_mm=2500, camera_height_mm=1300)
    np.testing.assert_allclose(cam[0, 0], [0, 300, 2500])
    np.testing.assert_allclose(cam[0, 1], [200, 300, 2400])  # left -> image right, forward -> closer
    np.testing.assert_allclose(cam[0, 2], [0, -400, 2500])
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    cam2, _ = stage_to_camera(kp, facing_rad=math.pi / 2, camera_height_mm=1300)
    # turned to its left: its forward (100 mm) now points to image right, its left (200 mm) away
    np.testing.assert_allclose(cam2[0, 1], [100, 300, 2700], atol=1e-9)


def test_long_walks_are_pushed_back_or_kept_on_the_spot():
    T = 100
    kp = np.zeros((T, 3, 3))
    kp[:, 0, 0] = np.linspace(-2000, 2000, T)  # pelvis walks 4 m toward the camera
    kp[:, 0, 2], kp[:, 2, 2] = 1000, 1700
    kp[:, 1] = kp[:, 0] + [0, 150, 400]
    cam, _ = stage_to_camera(kp, distance_mm=2500, min_depth_mm=1500)
    assert cam[:, 0, 2].min() == pytest.approx(1500) and cam[-1, 0, 2] == pytest.approx(1500)
    assert horizontal_travel_mm(kp) == pytest.approx(4000)
    still = remove_travel(kp, fps=25)
    assert horizontal_travel_mm(still[15:-15]) < 1e-6  # the linear walk is removed (away from the ends)
    np.testing.assert_allclose(still[:, 1] - still[:, 0], kp[:, 1] - kp[:, 0])  # articulation kept


def test_resample_keypoints_is_linear():
    kp = np.arange(11, dtype=np.float64)[:, None, None] * np.array([1.0, 2.0, 3.0])  # 10 fps ramp
    out = resample_keypoints(kp, 10.0, 25.0)
    assert out.shape[0] == 26
    np.testing.assert_allclose(out[:, 0, 0], np.arange(26) * 10.0 / 25.0)
    assert resample_keypoints(kp, 10.0, 25.0, seconds=2.0).shape[0] == 50


# ------------------------------------------------------------------------------------ IK
@pytest.fixture(scope="module")
def model():
    return BodyModel(SubjectMeasurements())


def test_subject_from_keypoints_recovers_measurements(model):
    q = procedural_motion("arm_circles", 1.0, 10)
    kp = model.keypoints(q)
    s = subject_from_keypoints(kp, model.keypoint_names)
    d = model.subject
    for k in ("shoulder_width", "torso_length", "neck_to_head", "upper_arm_length", "forearm_length", "hand_length"):
        assert getattr(s, k) == pytest.approx(getattr(d, k), abs=0.05), k
    assert s.head_radius == pytest.approx(d.head_radius, rel=1e-3)


def test_analytic_initial_guess_is_exact_for_root_and_arms(model):
    q = procedural_motion("reach", 2.0, 10, seed=1)
    q0 = initial_guess(model.keypoints(q).double().numpy(), model)
    cols = [i for i, n in enumerate(model.dof_names) if not n.startswith("neck")]
    bent = q[:, model.dof_names.index("left_elbow")] > 0.15
    err = np.abs(q0[:, cols] - q[:, cols].double().numpy())
    assert err[bent.numpy()].max() < 2e-3


def _arm_cols(model):
    return [i for i, n in enumerate(model.dof_names) if n.startswith(("left_", "right_"))]


def test_ik_recovers_known_poses_exactly(model):
    q = procedural_motion("wave", 1.6, 20, seed=2)  # 32 frames
    kp = model.keypoints(q).double().numpy()
    # start away from the answer: analytic guess plus 0.15 rad / 30 mm of noise
    g = np.random.default_rng(0)
    init = initial_guess(kp, model) + g.normal(0, 1, (q.shape[0], model.D)) * np.r_[[30.0] * 3, [0.15] * 14]
    fit = fit_body_model(kp, model, fps=20, init=init)
    assert fit.q.shape == q.shape
    assert max(fit.per_joint_mm.values()) < 1.0, fit.per_joint_mm
    assert set(fit.per_joint_mm) == set(JOINT_NAMES)
    assert ((fit.q >= model.lower) & (fit.q <= model.upper)).all()
    # arm and root angles are observable from the key points: recovered
    err = (fit.q - q).abs()
    assert err[:, :6].max() < 0.02 * 100 and err[:, 3:6].max() < 0.01
    assert err[:, _arm_cols(model)].median() < 0.01


def test_ik_handles_yaw_across_pi(model):
    T = 24
    q = model.rest_pose.repeat(T, 1)
    yaw = torch.linspace(2.6, 3.8, T)  # turns through +-pi (subject's back to the camera)
    q[:, model.dof_names.index("root_yaw")] = torch.remainder(yaw + math.pi, 2 * math.pi) - math.pi
    q[:, model.dof_names.index("left_shoulder_flex")] = torch.linspace(0.2, 1.2, T)
    kp = model.keypoints(q).double().numpy()
    fit = fit_body_model(kp, model, fps=30)
    assert max(fit.per_joint_mm.values()) < 1.0
    y = fit.q[:, model.dof_names.index("root_yaw")]
    assert (y >= -math.pi).all() and (y < math.pi).all()
    d = torch.remainder(y - q[:, 3] + math.pi, 2 * math.pi) - math.pi
    assert d.abs().max() < 1e-3


def test_bvh_retarget_residual_and_motion_fields(mocap):
    path = mocap / "cmu_002_05.bvh"
    if not path.is_file():
        path = find_clip("cmu_002_05", PACKAGED_MOCAP)  # the packaged clip (4 s of the punches)
    m = load_motion(str(path), fps=15, seconds=2.0, start_s=2.0)
    assert isinstance(m, Motion) and m.source == str(path)
    assert m.q.shape == (30, 17) and m.fps == 15 and m.n_frames == 30
    assert m.keypoints_mm.shape == (30, 11, 3) and m.head_axes.shape == (30, 3, 3)
    arms = [n for n in m.fit_residual_mm if n.startswith(("left_", "right_"))]
    assert max(m.fit_residual_mm[n] for n in arms) < 30.0, m.fit_residual_mm
    assert max(m.fit_residual_mm.values()) < 40.0
    # placed in front of the camera, about 2.5 m away, upright (head above pelvis: smaller y)
    k = m.keypoints_mm
    assert (k[..., 2] > 1500).all() and abs(float(k[:, 0, 2].mean()) - 2500) < 400
    assert (k[:, 2, 1] < k[:, 0, 1]).all()
    R = m.head_axes
    assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3).expand(30, 3, 3), atol=1e-4)
    assert 200 <= m.subject.upper_arm_length <= 400
    assert m.info["family"] == "iclone_cc"


# ------------------------------------------------------------------------------------ procedural
def test_procedural_motions_within_limits_smooth_and_reproducible(model):
    assert set(list_procedural()) == {"wave", "punch", "reach", "arm_circles", "turn"}
    lo, hi = model.lower.double().numpy(), model.upper.double().numpy()
    proc._debug_unclipped = []
    try:
        for name in list_procedural():
            for seed in (None, 7):
                q = procedural_motion(name, 3.0, 30, seed=seed)
                raw = proc._debug_unclipped[-1]
                assert q.shape == (90, model.D) and q.dtype == torch.float32
                assert ((raw >= lo - 1e-9) & (raw <= hi + 1e-9)).all(), (name, seed)
                assert torch.equal(q, procedural_motion(name, 3.0, 30, seed=seed))
                dq = np.abs(np.diff(raw, axis=0))
                fast = 0.6 if name == "punch" else 0.3  # rad per frame at 30 fps (punches are fast)
                assert dq[:, 3:].max() < fast and dq[:, :3].max() < 20, name  # rad, mm per frame
                k = model.keypoints(q)
                assert (k[..., 2] > 1800).all() and (k[..., 2] < 3200).all()
                assert abs(float(q[:, 2].mean()) - 2500) < 50
                assert float(np.ptp(raw[:, 0])) > 1.0  # root sway
            assert not torch.equal(procedural_motion(name, 3.0, 30, seed=1), procedural_motion(name, 3.0, 30, seed=2))
    finally:
        proc._debug_unclipped = None


def test_procedural_semantics(model):
    n = model.keypoint_names
    k = model.keypoints(procedural_motion("wave", 3.0, 30))
    mid = slice(30, 60)
    assert (k[mid, n.index("right_hand"), 1] < k[mid, n.index("head"), 1] + 100).all()  # hand up by the head
    k = model.keypoints(procedural_motion("punch", 3.0, 30))
    assert float((k[:, n.index("right_hand"), 2] - k[:, 0, 2]).min()) < -500  # fist toward the camera
    q = procedural_motion("turn", 6.0, 30)
    assert float(q[:, 3].abs().max()) > 1.2
    q25 = procedural_motion("reach", 1.0, 30, kind="full25")
    assert q25.shape == (30, 25)


def test_load_motion_procedural_and_errors():
    m = load_motion("procedural:arm_circles", fps=25, seconds=1.0, seed=3)
    assert m.q.shape == (25, 17) and m.fit_residual_mm is None and m.source == "procedural:arm_circles"
    assert m.keypoints_mm.shape == (25, 11, 3) and m.subject == SubjectMeasurements()
    with pytest.raises(ValueError, match="unknown procedural motion"):
        load_motion("procedural:moonwalk")
    with pytest.raises(ValueError, match="procedural:NAME"):
        load_motion("walk.txt")
    with pytest.raises(FileNotFoundError):
        load_motion("/nonexistent/walk.bvh")
