"""Accuracy measures (DESIGN.md §7) against values computed by hand on tiny arrays."""

import math

import numpy as np
import pytest

from torchmocap.metrics import (angle_error_deg, frames_to_initialise, jitter_mm, lost_frames, mpjpe_mm,
                                per_frame_error_mm, per_joint_error_mm, pck, summarise)


def _truth(T=4, K=2):
    """Joint k at (10 t, 100 k, 2000) mm: a constant velocity of 10 mm per frame along x."""
    t = np.arange(T, dtype=float)[:, None]
    k = np.arange(K, dtype=float)[None, :]
    return np.stack(np.broadcast_arrays(10.0 * t, 100.0 * k, np.full((T, K), 2000.0)), axis=-1)


def test_mpjpe_and_per_joint_by_hand():
    truth = _truth()
    est = truth.copy()
    est[:, 0, 0] += 3.0  # joint 0: 3 mm off along x in every frame
    est[:, 1, 1] += 4.0  # joint 1: 4 mm along y ...
    est[2, 1] += (0.0, 0.0, 3.0)  # ... and in frame 2 also 3 mm along z: |(0, 4, 3)| = 5
    np.testing.assert_allclose(per_frame_error_mm(est, truth), [3.5, 3.5, 4.0, 3.5])
    assert mpjpe_mm(est, truth) == pytest.approx((3.5 * 3 + 4.0) / 4)
    assert mpjpe_mm(est, truth, start=2) == pytest.approx((4.0 + 3.5) / 2)
    np.testing.assert_allclose(per_joint_error_mm(est, truth), [3.0, (4 + 4 + 5 + 4) / 4])
    np.testing.assert_allclose(per_joint_error_mm(est, truth, start=3), [3.0, 4.0])


def test_mpjpe_ignores_frames_without_estimate():
    truth = _truth()
    est = truth + np.array([6.0, 0.0, 8.0])  # 10 mm everywhere
    est[1] = np.nan  # no estimate in frame 1
    assert mpjpe_mm(est, truth) == pytest.approx(10.0)
    assert math.isnan(per_frame_error_mm(est, truth)[1])


def test_pck_boundary_cases():
    truth = np.zeros((1, 4, 3))
    est = np.zeros((1, 4, 3))
    est[0, :, 0] = [0.0, 99.999, 100.0, 100.001]
    # "within 100 mm" is strict: a joint exactly 100 mm away is a miss
    assert pck(est, truth) == pytest.approx(2 / 4)
    assert pck(est, truth, threshold_mm=100.0001) == pytest.approx(3 / 4)
    est[0, 3] = np.nan  # a joint without estimate is left out, not counted as a miss
    assert pck(est, truth) == pytest.approx(2 / 3)
    assert math.isnan(pck(np.full((2, 4, 3), np.nan), np.zeros((2, 4, 3))))  # nothing to count


def test_jitter_of_constant_velocity_is_zero():
    truth = _truth(T=6)
    assert jitter_mm(truth + 25.0, truth) == pytest.approx(0.0, abs=1e-9)  # a constant offset
    est = truth.copy()
    est[:, :, 0] *= 3.0  # 30 mm per frame: another constant velocity, still no jitter
    assert jitter_mm(est, truth) == pytest.approx(0.0, abs=1e-9)


def test_jitter_by_hand():
    truth = _truth(T=5, K=1)
    est = truth.copy()
    est[2, 0, 1] += 2.0  # a 2 mm bump in frame 2: second differences (along y) 2, -4, 2
    assert jitter_mm(est, truth) == pytest.approx((2 + 4 + 2) / 3)
    assert jitter_mm(est, truth, start=2) == pytest.approx(2.0)  # frames 2..4: one difference, 2
    assert math.isnan(jitter_mm(est, truth, start=3))  # two frames have no second difference
    # the truth's own jitter is subtracted
    wobbly = truth.copy()
    wobbly[2, 0, 1] += 1.0
    assert jitter_mm(est, wobbly) == pytest.approx((2 + 4 + 2) / 3 - (1 + 2 + 1) / 3)


def test_frames_to_initialise_edge_cases():
    good, bad = 10.0, 100.0
    assert frames_to_initialise(np.full(10, good)) == 0  # exactly one run, from the first frame
    assert frames_to_initialise(np.full(9, good)) == 9  # too short to ever initialise: T
    assert frames_to_initialise(np.array([])) == 0
    e = np.array([bad] * 3 + [good] * 9 + [bad] + [good] * 10 + [bad])
    assert frames_to_initialise(e) == 13  # the 9-frame run does not count
    e = np.array([bad, 80.0] + [good] * 10)
    assert frames_to_initialise(e) == 2  # 80 mm is not under 80 mm
    e = np.array([good] * 5 + [np.nan] + [good] * 10)
    assert frames_to_initialise(e) == 6  # a frame without estimate breaks the run
    assert frames_to_initialise(np.full(5, good), run=5) == 0
    assert frames_to_initialise(np.array([bad, 50.0, 50.0]), threshold_mm=60.0, run=2) == 1


def test_lost_frames_edge_cases():
    e = np.array([10.0, 150.0, 150.001, np.nan, 400.0])
    assert lost_frames(e) == 3  # 150 exactly is not lost; no estimate counts as lost
    assert lost_frames(e, start=2) == 3
    assert lost_frames(e, start=5) == 0  # never initialised: nothing after it
    assert lost_frames(e, threshold_mm=500.0) == 1  # only the frame without estimate


def test_angle_error_wraps_around():
    # estimates just below +pi and truths just above -pi are 0.2 rad apart, not 2 pi - 0.2
    est = np.array([[math.pi - 0.1, 0.5], [0.3, 0.0]])
    truth = np.array([[-math.pi + 0.1, 0.5], [0.3 + 2 * math.pi, 0.1]])
    assert angle_error_deg(est, truth, [0]) == pytest.approx(math.degrees(0.2 / 2))  # frames: 0.2, 0
    assert angle_error_deg(est, truth, [0, 1]) == pytest.approx(math.degrees((0.2 + 0 + 0 + 0.1) / 4))
    assert math.isnan(angle_error_deg(est, truth, []))
    assert math.isnan(angle_error_deg(est[:0], truth[:0], [0]))


def test_summarise_by_hand():
    T = 14
    truth = _truth(T=T, K=2)
    est = truth.copy()
    est[:2, :, 2] += 200.0  # frames 0, 1: 200 mm off -> initialised at frame 2
    est[2:, 0, 2] += 30.0  # then joint 0 30 mm off, joint 1 exact: frame error 15 mm
    est[13, 1, 2] += 400.0  # the last frame: (30 + 400) / 2 = 215 mm, lost
    dofs = ["left_elbow", "left_shoulder_yaw", "root_x"]
    q_t = np.zeros((T, 3))
    q_e = q_t + np.array([0.1, 0.2, 500.0])  # the root's 500 mm does not count as an angle
    out = summarise(est, truth, ["a", "b"], q_e, q_t, dofs)
    assert out["frames"] == T and out["frames_to_init"] == 2
    assert out["mpjpe_mm"] == pytest.approx((2 * 200 + 11 * 15 + 215) / T)
    assert out["mpjpe_after_init_mm"] == pytest.approx((11 * 15 + 215) / 12)
    assert out["per_joint_mm"] == pytest.approx({"a": (2 * 200 + 12 * 30) / T, "b": (2 * 200 + 400) / T})
    assert out["pck100"] == pytest.approx((12 + 11) / (2 * T))  # 4 joints at 200, 1 at 400
    assert out["lost_frames_after_init"] == 1
    assert out["max_error_after_init_mm"] == pytest.approx(215.0)
    assert out["elbow_angle_error_deg"] == pytest.approx(math.degrees(0.1))
    assert out["shoulder_angle_error_deg"] == pytest.approx(math.degrees(0.2))
    # second differences after init: joint 1 jumps 400 mm in the last frame only
    assert out["jitter_mm"] == pytest.approx(400.0 / (2 * 10))


def test_summarise_never_initialised():
    truth = _truth(T=5)
    out = summarise(truth + 500.0, truth, ["a", "b"])
    assert out["frames_to_init"] == 5 and out["lost_frames_after_init"] == 0
    assert math.isnan(out["mpjpe_after_init_mm"]) and math.isnan(out["jitter_mm"])
    assert "elbow_angle_error_deg" not in out


def test_summarise_counts_the_frames_with_an_estimate():
    truth = _truth(T=6, K=2)
    est = truth.copy()
    est[:3] = np.nan  # searching: no estimate
    est[4, 1] = np.nan  # one joint without an estimate: the frame is not fully estimated
    out = summarise(est, truth, ["a", "b"])
    assert out["frames"] == 6 and out["frames_with_estimate"] == 2
    assert out["mpjpe_mm"] == pytest.approx(0.0)  # over the frames with an estimate, as documented
